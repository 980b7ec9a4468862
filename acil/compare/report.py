"""The paper's table, the wall clock per cell and the learning curves from stored results."""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from acgym.errors import ACILError
from acil.compare.config import METHOD_NAMES, RESULT_FILE


def load_results(out: str | os.PathLike) -> list[dict[str, Any]]:
    """Every ``result.json`` under ``out/runs``."""
    root = Path(out) / "runs"
    results = []
    for path in sorted(root.glob(f"**/{RESULT_FILE}")):
        with open(path) as f:
            payload = json.load(f)
        payload["folder"] = str(path.parent)
        results.append(payload)
    return results


def _row_key(method: str, data: str) -> str:
    if method == "bc" and data == "surrogate":
        return "dtwil"
    return f"{method}:{data}"


def _row_label(key: str, kinds: set[str]) -> str:
    if key == "dtwil":
        return METHOD_NAMES["dtwil"]
    method, data = key.split(":")
    name = METHOD_NAMES[method]
    if method == "bc" and data == "original":
        return "BC (original, projected)"
    return f"{name} ({data})" if len(kinds) > 1 or data != "original" else name


def aggregate(results: Iterable[dict[str, Any]]) -> dict[tuple[str, str], dict[str, Any]]:
    """Mean and std over seeds: ``(row key, task) -> {score_mean, score_std, d_dtw_mean,
    d_dtw_std, n_seeds, metric}``; the per-seed values are the final-evaluation means."""
    cells: dict[tuple[str, str], dict[str, list[float]]] = {}
    metrics: dict[str, str] = {}
    for r in results:
        spec, final = r["spec"], r["final"]
        key = (_row_key(spec["method"], spec["data"]), spec["task"])
        c = cells.setdefault(key, {"score": [], "d_dtw": []})
        c["score"].append(float(final["score"]))
        c["d_dtw"].append(float(final.get("d_dtw_mean", math.nan)))
        metrics[spec["task"]] = "success" if not math.isnan(
            float(final.get("success_mean", math.nan))) else "return"
    out = {}
    for key, c in cells.items():
        s, dd = np.asarray(c["score"]), np.asarray(c["d_dtw"])
        out[key] = {"score_mean": float(np.mean(s)), "score_std": float(np.std(s)),
                    "d_dtw_mean": float(np.mean(dd)), "d_dtw_std": float(np.std(dd)),
                    "n_seeds": len(s), "metric": metrics[key[1]]}
    return out


def _fmt(mean: float, std: float, metric: str) -> str:
    if math.isnan(mean):
        return "-"
    digits = 2 if metric == "success" else 0 if abs(mean) >= 100 else 1
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def render_table(results: Sequence[dict[str, Any]], tasks: Sequence[str] | None = None
                 ) -> tuple[str, list[list[str]]]:
    """The paper's layout: a row per method (and data), per task a return (Maze2d: success
    rate) column and a ``d_DTW`` column, cells ``mean ± std`` over seeds.

    Returns:
        ``(markdown, csv_rows)``; ``csv_rows[0]`` is the header.
    """
    agg = aggregate(results)
    order = {"bc": 0, "bco": 1, "gail": 2, "gaifo": 3, "airl": 4, "opolo": 5, "cfil_s": 6,
             "cfil_sa": 7, "sail": 8, "difo": 9}
    task_order = ["M+B", "M+O", "H+B", "H+M", "HC+B", "HC+O", "W+B", "W+L2"]
    present = {t for _, t in agg}
    if tasks is None:
        tasks = sorted(present, key=lambda t: task_order.index(t) if t in task_order else 99)
    kinds = {k.split(":")[1] for k, _ in agg if k != "dtwil"}
    rows = sorted({k for k, _ in agg},
                  key=lambda k: (99, "") if k == "dtwil" else (order.get(k.split(":")[0], 50),
                                                              k.split(":")[1]))
    metric = {t: next((v["metric"] for (_, tt), v in agg.items() if tt == t), "return")
              for t in tasks}
    header = ["method"]
    for t in tasks:
        header += [f"{t} {'success' if metric[t] == 'success' else 'return'}", f"{t} d_DTW"]
    csv_rows = [header + ["seeds"]]
    md = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for key in rows:
        cells, seeds = [_row_label(key, kinds)], set()
        for t in tasks:
            v = agg.get((key, t))
            if v is None:
                cells += ["-", "-"]
                continue
            seeds.add(v["n_seeds"])
            cells += [_fmt(v["score_mean"], v["score_std"], v["metric"]),
                      _fmt(v["d_dtw_mean"], v["d_dtw_std"], "dtw")]
        md.append("| " + " | ".join(cells) + " |")
        csv_rows.append(cells + ["/".join(str(s) for s in sorted(seeds))])
    n = sorted({v["n_seeds"] for v in agg.values()})
    md.append("")
    md.append(f"mean ± std over seeds ({'/'.join(map(str, n))} per cell) of the best checkpoint "
              "re-evaluated from random initial states; Maze2d: success rate. DTWIL = BC "
              "trained on the DTWIL surrogate data; BC (original) is projected at execution.")
    return "\n".join(md) + "\n", csv_rows


def render_wall_clock(results: Sequence[dict[str, Any]]) -> str:
    """Markdown: per (task, method, data) the score beside the wall clock of its runs (mean
    over seeds, minutes) and where the best checkpoint was, so each learner's cost per 50K
    steps sits next to what it bought."""
    agg = aggregate(results)
    cells: dict[tuple[str, str, str], list[dict]] = {}
    for r in results:
        s = r["spec"]
        cells.setdefault((s["task"], s["method"], s["data"]), []).append(r)
    md = ["| task | method | data | score | wall clock (min) | env steps | best checkpoint at "
          "(steps; BC: epoch) | seeds |", "|---|---|---|---|---|---|---|---|"]
    for (task, method, data), runs in sorted(cells.items()):
        v = agg[(_row_key(method, data), task)]
        md.append(f"| {task} | {method} | {data} | "
                  f"{_fmt(v['score_mean'], v['score_std'], v['metric'])} | "
                  f"{np.mean([r['wall_time_s'] for r in runs]) / 60:.1f} | "
                  f"{int(np.mean([r['env_steps'] for r in runs]))} | "
                  f"{'/'.join(str(r['best_step']) for r in runs)} | {len(runs)} |")
    return "\n".join(md) + "\n"


def plot_learning_curves(out: str | os.PathLike, results: Sequence[dict[str, Any]]) -> list[str]:
    """One PNG per task under ``out/plots/``: periodic-evaluation score against env steps
    (mean ± std over seeds) for the online learners; BC rows as horizontal lines at their
    final score. Returns the written paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_task: dict[str, dict[str, list[dict]]] = {}
    for r in results:
        key = _row_key(r["spec"]["method"], r["spec"]["data"])
        by_task.setdefault(r["spec"]["task"], {}).setdefault(key, []).append(r)
    plot_dir = Path(out) / "plots"
    plot_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    kinds = {_row_key(r["spec"]["method"], r["spec"]["data"]).split(":")[-1] for r in results}
    for task, rows in sorted(by_task.items()):
        fig, ax = plt.subplots(figsize=(6, 4))
        for i, (key, runs) in enumerate(sorted(rows.items())):
            label, color = _row_label(key, kinds), f"C{i % 10}"
            if runs[0]["spec"]["method"] == "bc":
                ax.axhline(np.mean([r["final"]["score"] for r in runs]), linestyle="--",
                           label=label, color=color)
                continue
            curves = []
            for r in runs:
                path = Path(r["folder"]) / "evals.csv"
                if path.exists():
                    with open(path) as f:
                        rd = list(csv.DictReader(f))
                    curves.append(([float(x["step"]) for x in rd], [float(x["score"])
                                                                     for x in rd]))
            if not curves:
                continue
            n = min(len(c[0]) for c in curves)
            steps = np.asarray(curves[0][0][:n])
            ys = np.asarray([c[1][:n] for c in curves])
            mean, std = ys.mean(axis=0), ys.std(axis=0)
            ax.plot(steps, mean, marker="o", label=label, color=color)
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2, color=color)
        ax.set_xlabel("env steps")
        ax.set_ylabel("success rate" if task.startswith("M") else "return")
        ax.set_title(task)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = plot_dir / f"{task.replace('+', '-')}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(str(path))
    return paths


def write_report(out: str | os.PathLike, tasks: Sequence[str] | None = None,
                 plots: bool = True) -> dict[str, Any]:
    """Render ``table.md``, ``table.csv``, ``results.csv`` (one row per run),
    ``wall_clock.md`` (score and cost per cell) and the plots from the stored ``result.json``
    files.

    Raises:
        ACILError: no stored results under ``out``.
    """
    results = load_results(out)
    if not results:
        raise ACILError(f"no finished runs (result.json) under {Path(out) / 'runs'}; run the "
                        "grid first")
    md, rows = render_table(results, tasks)
    out = Path(out)
    (out / "table.md").write_text(md)
    (out / "wall_clock.md").write_text(render_wall_clock(results))
    with open(out / "table.csv", "w", newline="") as f:
        csv.writer(f).writerows(rows)
    with open(out / "results.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["task", "method", "data", "seed", "score", "return_mean", "success_mean",
                    "d_dtw_mean", "projection_rate", "best_step", "env_steps", "wall_time_s"])
        for r in results:
            s, fin = r["spec"], r["final"]
            w.writerow([s["task"], s["method"], s["data"], s["seed"], fin["score"],
                        fin["return_mean"], fin["success_mean"], fin["d_dtw_mean"],
                        fin["projection_rate"], r["best_step"], r["env_steps"],
                        round(r["wall_time_s"], 1)])
    paths = plot_learning_curves(out, results) if plots else []
    return {"markdown": md, "table_md": str(out / "table.md"), "plots": paths,
            "n_results": len(results)}
