"""``acil reproduce --report``: the tables of a protocol's grid from its stored cells.

Writes ``table1.md`` (the paper's layout: per task the score and ``d_DTW`` of every method,
ours mean ± std over seeds beside the paper's; projected BC against DTWIL+BC with a 95 %
bootstrap interval of the difference; each learner with and without DTWIL's surrogates; the
surrogate data themselves; wall clock per task; the cells done and missing), ``table1.csv``
(one row per cell and seed) and learning curves (``figures/<protocol>_<task>.png``).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from acil.protocol import Protocol, describe
from acil.reproduce.cells import Cell, load_stored, plan
from acil.reproduce.paper import BC_VS_DTWIL, TABLE1
from acil.stats import bootstrap_mean_difference

MIN_SEEDS_FOR_INTERVAL = 3  # per side, for the projected-BC-against-DTWIL+BC interval
CSV_COLUMNS = ("task", "method", "data", "seed", "score", "d_dtw", "env_steps", "wall_s",
               "best_step", "protocol", "commit")


def _metric(task: str) -> str:
    return "success" if task.startswith("M+") else "return"


def _digits(task: str, dtw: bool = False) -> int:
    return 1 if dtw else (2 if _metric(task) == "success" else 0)


def _fmt(values: Sequence[float], task: str, dtw: bool = False) -> str:
    values = [v for v in values if v is not None and not math.isnan(v)]
    if not values:
        return "-"
    mean, std = float(np.mean(values)), float(np.std(values))
    digits = _digits(task, dtw)
    n = f" ({len(values)})" if len(values) != 3 else ""
    return f"{mean:.{digits}f} ± {std:.{digits}f}{n}"


def _fmt_paper(mean_std: Sequence[float] | None, task: str, dtw: bool = False) -> str:
    """A paper number ``(mean, std)`` with the digits of ours beside it."""
    if mean_std is None:
        return "-"
    digits = _digits(task, dtw)
    return f"{mean_std[0]:.{digits}f} ± {mean_std[1]:.{digits}f}"


def difference_text(dtwil: Sequence[float], projected: Sequence[float], task: str) -> str:
    """The tab:bcp difference cell: ``mean(dtwil) - mean(projected)`` over seeds.

    With at least ``MIN_SEEDS_FOR_INTERVAL`` seeds on each side it carries the 95 % percentile
    bootstrap interval; with two it is the difference alone, since resampling two values per
    side only spans the few differences they can form and would read as far too certain.
    """
    if len(dtwil) < 2 or len(projected) < 2:
        return "-"
    digits = _digits(task)
    n = min(len(dtwil), len(projected))
    if n < MIN_SEEDS_FOR_INTERVAL:
        d = float(np.mean(dtwil) - np.mean(projected))
        return f"{d:+.{digits}f} ({n} seeds; the interval needs {MIN_SEEDS_FOR_INTERVAL})"
    d, lo, hi = bootstrap_mean_difference(dtwil, projected, seed=0)
    return f"{d:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]"


def _paper(task: str, method: str, dtw: bool = False) -> str:
    entry = TABLE1.get(task, {}).get(method)
    return "-" if entry is None else _fmt_paper(entry[1] if dtw else entry[0], task, dtw)


def collect(protocol: Protocol, out: str | os.PathLike) -> tuple[list[Cell], dict[Cell, dict]]:
    """Every cell of the protocol and the stored results of the finished ones (only those of
    this protocol version)."""
    cells = plan(protocol)
    stored = {}
    for cell in cells:
        result = load_stored(out, cell)
        if result is not None and result.get("provenance", {}).get("protocol") == \
                protocol.version:
            stored[cell] = result
    return cells, stored


def csv_rows(stored: dict[Cell, dict]) -> list[dict[str, Any]]:
    """One row per finished learner cell (and one per DTWIL cell, method ``dtwil-data``)."""
    rows = []
    for cell, r in stored.items():
        prov = r.get("provenance", {})
        commit = (prov.get("git") or {}).get("commit")
        if cell.kind == "dtwil":
            rows.append({"task": cell.task, "method": "dtwil-data", "data": "surrogate",
                         "seed": cell.seed, "score": r.get("surrogate_score"),
                         "d_dtw": r.get("best_dtw_mean"), "env_steps": r.get("env_steps"),
                         "wall_s": round(r.get("wall_time_s", 0.0), 1), "best_step": "",
                         "protocol": prov.get("protocol"), "commit": commit})
            continue
        final = r["final"]
        rows.append({"task": cell.task, "method": cell.method, "data": cell.data,
                     "seed": cell.seed, "score": final["score"],
                     "d_dtw": final.get("d_dtw_mean"), "env_steps": r.get("env_steps"),
                     "wall_s": round(r.get("wall_time_s", 0.0), 1),
                     "best_step": r.get("best_step"), "protocol": prov.get("protocol"),
                     "commit": commit})
    return rows


def _values(stored: dict[Cell, dict], task: str, method: str, data: str,
            key: str = "score") -> list[float]:
    out = []
    for cell, r in sorted(stored.items(), key=lambda kv: kv[0].seed):
        if cell.kind == "learner" and (cell.task, cell.method, cell.data) == (task, method, data):
            value = r["final"]["score"] if key == "score" else r["final"].get("d_dtw_mean")
            out.append(float("nan") if value is None else float(value))
    return out


def render(protocol: Protocol, out: str | os.PathLike, figures: dict[str, str] | None = None,
           collected: tuple[list[Cell], dict[Cell, dict]] | None = None,
           notes: str | None = None) -> str:
    """The markdown of ``table1.md`` (see the module docstring); ``collected`` is
    :func:`collect`'s answer when the caller already has it; ``notes`` a hand-written page
    beside it (its relative link), e.g. the diagnoses of failed cells."""
    from baselines.registry import LEARNERS

    cells, stored = collected if collected is not None else collect(protocol, out)
    tasks = list(protocol.tasks)
    lines = [f"# Results of protocol `{protocol.version}`", "",
             "Generated by `acil reproduce " + f"{protocol.path.name} --out OUT --report` from "
             "the stored cells; do not edit by hand.", "", describe(protocol)]
    if notes:
        lines += ["", f"What the cells' own records show where a method fails or lands far "
                  f"from the paper: [{notes}]({notes})."]
    done = len(stored)
    missing = [c for c in cells if c not in stored]
    lines += [f"**Cells: {done} of {len(cells)} finished, {len(missing)} missing.** "
              "A number is mean ± std over the seeds finished (the population std, dividing by "
              "the number of seeds; their count in parentheses when not 3); the paper's numbers "
              "(mean ± std over 3 seeds) beside.", ""]

    # --- Table 1: every method on the original data, DTWIL+BC
    rows = [m for m in protocol.methods if "original" in protocol.data]
    header = "| method | " + " | ".join(f"{t} {_metric(t)} | paper" for t in tasks) + " |"
    lines += ["## Table 1: score", "", header, "|---|" + "---|---|" * len(tasks)]
    for m in rows:
        name = "BC (projected)" if m == "bc" else LEARNERS[m].display
        cells_md = [f"{_fmt(_values(stored, t, m, 'original'), t)} | {_paper(t, m)}"
                    for t in tasks]
        lines.append(f"| {name} | " + " | ".join(cells_md) + " |")
    if "bc" in protocol.methods and "surrogate" in protocol.data:
        cells_md = [f"{_fmt(_values(stored, t, 'bc', 'surrogate'), t)} | {_paper(t, 'dtwil')}"
                    for t in tasks]
        lines.append("| **DTWIL+BC** | " + " | ".join(cells_md) + " |")
    lines += ["", "## Table 1: d_DTW (docs/metrics.md; lower is closer to the experts)", "",
              "| method | " + " | ".join(f"{t} | paper" for t in tasks) + " |",
              "|---|" + "---|---|" * len(tasks)]
    for m in rows:
        name = "BC (projected)" if m == "bc" else LEARNERS[m].display
        cells_md = [f"{_fmt(_values(stored, t, m, 'original', 'd_dtw'), t, dtw=True)} | "
                    f"{_paper(t, m, dtw=True)}" for t in tasks]
        lines.append(f"| {name} | " + " | ".join(cells_md) + " |")
    if "bc" in protocol.methods and "surrogate" in protocol.data:
        cells_md = [f"{_fmt(_values(stored, t, 'bc', 'surrogate', 'd_dtw'), t, dtw=True)} | "
                    f"{_paper(t, 'dtwil', dtw=True)}" for t in tasks]
        lines.append("| **DTWIL+BC** | " + " | ".join(cells_md) + " |")

    # --- projected BC vs DTWIL+BC
    if "bc" in protocol.methods and {"original", "surrogate"} <= set(protocol.data):
        lines += ["", "## Projected BC against DTWIL+BC (the paper's tab:bcp)", "",
                  "| task | projected BC | DTWIL+BC | difference, 95 % bootstrap interval | "
                  "paper: BC | paper: DTWIL |", "|---|---|---|---|---|---|"]
        for t in tasks:
            bc, dt = _values(stored, t, "bc", "original"), _values(stored, t, "bc", "surrogate")
            diff = difference_text(dt, bc, t)
            paper = BC_VS_DTWIL.get(t)
            pb = _fmt_paper(None if paper is None else paper[0], t)
            pd = _fmt_paper(None if paper is None else paper[1], t)
            lines.append(f"| {t} | {_fmt(bc, t)} | {_fmt(dt, t)} | {diff} | {pb} | {pd} |")

    # --- surrogate-data table
    if "surrogate" in protocol.data:
        lines += ["", "## Each learner with and without DTWIL's surrogate data", "",
                  "| method | " + " | ".join(f"{t} original | {t} surrogate" for t in tasks)
                  + " |", "|---|" + "---|---|" * len(tasks)]
        for m in protocol.methods:
            name = "BC" if m == "bc" else LEARNERS[m].display
            cells_md = [f"{_fmt(_values(stored, t, m, 'original'), t)} | "
                        f"{_fmt(_values(stored, t, m, 'surrogate'), t)}" for t in tasks]
            lines.append(f"| {name} | " + " | ".join(cells_md) + " |")
        lines += ["", "## The surrogate demonstrations (DTWIL cells)", "",
                  "| task | surrogate score | best DTW to their demo (mean) | env steps | "
                  "wall clock per seed | seeds |", "|---|---|---|---|---|---|"]
        for t in tasks:
            runs = [r for c, r in stored.items() if c.kind == "dtwil" and c.task == t]
            if not runs:
                lines.append(f"| {t} | - | - | - | - | 0 |")
                continue
            score = _fmt([r.get("surrogate_score") for r in runs], t)
            dtw = _fmt([r.get("best_dtw_mean") for r in runs], t, dtw=True)
            steps = int(np.mean([r.get("env_steps", 0) for r in runs]))
            wall = np.mean([r.get("wall_time_s", 0.0) for r in runs]) / 60
            lines.append(f"| {t} | {score} | {dtw} | {steps} | {wall:.0f} min | {len(runs)} |")

    # --- cost
    lines += ["", "## Wall clock (one core, minutes, summed over the finished cells)", "",
              "| task | DTWIL | BC | other learners | cells |", "|---|---|---|---|---|"]
    for t in tasks:
        parts = {"dtwil": 0.0, "bc": 0.0, "learners": 0.0}
        n = 0
        for c, r in stored.items():
            if c.task == t:
                parts[c.stage] += r.get("wall_time_s", 0.0) / 60
                n += 1
        lines.append(f"| {t} | {parts['dtwil']:.0f} | {parts['bc']:.1f} | "
                     f"{parts['learners']:.0f} | {n} |")
    lines += _cost_per_cell(protocol, stored, tasks)
    lines += _throughput(protocol, stored, tasks)
    if figures:
        lines += ["", "## Learning curves (validation score against env steps)", ""]
        lines += [f"![{t}]({path})" for t, path in figures.items()]
    if missing:
        lines += ["", "## Missing cells", ""]
        lines += [f"- {c.name}" for c in missing[:40]]
        if len(missing) > 40:
            lines.append(f"- ... and {len(missing) - 40} more")
    return "\n".join(lines) + "\n"


def _evaluation_share(run: dict[str, Any]) -> float | None:
    """The fraction of a cell's wall clock spent evaluating (validation and test), or None
    where the cell did not record it."""
    spent = run.get("eval_time_s") or {}
    if spent.get("validation") is None or spent.get("test") is None \
            or not run.get("wall_time_s"):
        return None
    return (spent["validation"] + spent["test"]) / run["wall_time_s"]


def _per_learner_cell(protocol: Protocol, stored: dict, tasks: list[str], title: str,
                      cell_text: Callable[[list[dict]], str]) -> list[str]:
    """Markdown lines: a table with a row per method and data, a column per task, each entry
    ``cell_text(the finished learner cells' results)`` (``-`` where none)."""
    from baselines.registry import LEARNERS

    lines = ["", f"## {title}", "", "| method | data | " + " | ".join(tasks) + " |",
             "|---|---|" + "---|" * len(tasks)]
    for m in protocol.methods:
        name = "BC" if m == "bc" else LEARNERS[m].display
        for data in protocol.data:
            row = []
            for t in tasks:
                runs = [r for c, r in stored.items() if c.kind != "dtwil"
                        and (c.task, c.method, c.data) == (t, m, data)]
                row.append(cell_text(runs) if runs else "-")
            lines.append(f"| {name} | {data} | " + " | ".join(row) + " |")
    return lines


def _cost_text(runs: list[dict]) -> str:
    """Mean minutes of one core, with the share spent evaluating where recorded."""
    minutes = np.mean([r.get("wall_time_s", 0.0) for r in runs]) / 60
    shares = [x for x in map(_evaluation_share, runs) if x is not None]
    return f"{minutes:.1f}" + (f" ({100 * np.mean(shares):.0f} %)" if shares else "")


def training_seconds(run: dict[str, Any]) -> float | None:
    """A cell's wall clock less its evaluations (validation and test), or None where the cell
    did not record them."""
    share = _evaluation_share(run)
    return None if share is None else run["wall_time_s"] * (1.0 - share)


def _throughput_text(runs: list[dict]) -> str:
    """Env steps / optimizer steps per second of training, mean over the cells that recorded
    them (``-`` for no env steps, ``?`` for uncounted optimizer steps)."""
    timed = [(r, s) for r in runs if (s := training_seconds(r))]
    if not timed:
        return "-"
    env = float(np.mean([r.get("env_steps", 0) / s for r, s in timed]))
    opt = [r["optimizer_steps"] / s for r, s in timed if r.get("optimizer_steps") is not None]
    return (f"{env:.0f}" if env > 0 else "-") + " / " + (f"{np.mean(opt):.0f}" if opt else "?")


def _cost_per_cell(protocol: Protocol, stored: dict, tasks: list[str]) -> list[str]:
    return _per_learner_cell(protocol, stored, tasks, "Cost per cell (minutes of one core, "
                             "mean over the finished seeds; share spent evaluating where "
                             "recorded)", _cost_text)


def _throughput(protocol: Protocol, stored: dict, tasks: list[str]) -> list[str]:
    return _per_learner_cell(protocol, stored, tasks, "Training throughput (per second of one "
                             "core, evaluation excluded: env steps / optimizer steps of every "
                             "network, where recorded)", _throughput_text)


def write_report(protocol: Protocol, out: str | os.PathLike,
                 docs: str | os.PathLike = "docs/results", plots: bool = True) -> dict[str, Any]:
    """Write ``<docs>/<name>.md``, ``<docs>/<name>.csv`` and the learning curves
    (``<docs>/figures/<name>_<task>.png``), ``name`` the protocol file's stem (``table1``).

    Returns:
        ``{"markdown", "md", "csv", "figures", "done", "cells"}``.
    """
    from acgym.io_utils import atomic_path
    from acil.compare.report import plot_learning_curves

    docs = Path(docs)
    name = protocol.path.stem
    cells, stored = collect(protocol, out)
    figures: dict[str, str] = {}
    if plots:
        learner_results = []
        for c, r in stored.items():
            if c.kind == "learner":
                learner_results.append({**r, "folder": str(Path(out) / c.folder)})
        if learner_results:
            fig_dir = docs / "figures"
            fig_dir.mkdir(parents=True, exist_ok=True)
            for path in plot_learning_curves(Path(out), learner_results):
                task_slug = Path(path).stem
                target = fig_dir / f"{name}_{task_slug}.png"
                Path(path).replace(target)
                figures[task_slug.replace("-", "+")] = f"figures/{target.name}"
    notes = f"{name}_notes.md"
    md = render(protocol, out, figures, collected=(cells, stored),
                notes=notes if (docs / notes).exists() else None)
    docs.mkdir(parents=True, exist_ok=True)
    with atomic_path(docs / f"{name}.md") as tmp:
        Path(tmp).write_text(md)
    with atomic_path(docs / f"{name}.csv") as tmp:
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS)
            writer.writeheader()
            for row in sorted(csv_rows(stored), key=lambda r: (r["task"], r["method"],
                                                               r["data"], r["seed"])):
                writer.writerow(row)
    return {"markdown": md, "md": str(docs / f"{name}.md"), "csv": str(docs / f"{name}.csv"),
            "figures": figures, "done": len(stored), "cells": len(cells)}
