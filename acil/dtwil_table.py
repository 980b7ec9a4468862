"""Print the DTWIL results table (markdown) from the committed result JSONs.

One row per task, from a spec that names, per task, the result files to pool (outputs of
``scripts/dtwil_results.py`` and ``scripts/bc_seeds.py``) exactly as ``python -m acil.pooling``
takes them::

    python -m acil.dtwil_table docs/results/dtwil_table.json
    python -m acil.dtwil_table docs/results/dtwil_table.json --per-run H+M

The spec is a JSON object ``{"tasks": [{"label": "H+B", "setting": "...", "files": [...],
"projected_from": [...], "dtwil_bc_seeds": [0, 1, 2], "info_from": [...]}, ...]}``; paths are
relative to the repository root. ``info_from`` (optional): ``dtwil_results.py`` files read
only for the demos' score, not pooled (for a row of ``bc_seeds.py`` files made with another
BC setting, which ``pool_scores`` would refuse to pool with them); a DTWIL run named by its
surrogate file (``results/surrogates/*.hdf5``) and in no ``dtwil_results.py`` file gets its
surrogate score from that file (mean return; success-rate tasks, whose demos score <= 1:
the share of trajectories with a positive return, as ``dtwil_results.py``).

Per row: the demos' return (``expert_score`` of the ``dtwil_results.py`` files), projected
BC and DTWIL+BC as mean ± std over their policies, the difference of the means with its 95 %
bootstrap interval (``pool_scores.bootstrap_difference``), the surrogate data's score as
mean ± std over DTWIL runs, and the same for ``d_DTW``. ``--per-run LABEL`` prints instead,
for that task, each DTWIL run's surrogate score next to the mean of its DTWIL+BC policies,
and the Pearson correlation of the two over the runs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from acgym.errors import DatasetError
from acil import pooling as pool_scores

#: The checkout the table's file paths are relative to (the repository root).
REPO = Path.cwd()


def _fmt(value: float, small: bool, signed: bool = False) -> str:
    sign = "+" if signed else ""
    return f"{value:{sign}.2f}" if small else f"{value:{sign}.0f}"


def _mean_std(values: list[float], small: bool) -> str:
    v = np.asarray(values, dtype=float)
    return f"{_fmt(v.mean(), small)} ± {_fmt(v.std(), small)}"


def _runs_info(paths: list[Path]) -> tuple[float, dict[str, float]]:
    """The demos' score and the surrogate score per DTWIL run, from ``dtwil_results.py`` files."""
    expert, surrogate = [], {}
    for path in paths:
        try:
            content = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise DatasetError(f"{path}: not a readable results JSON ({err})") from err
        if isinstance(content, dict) and "runs" in content:
            expert.append(float(content["expert_score"]))
            for run in content["runs"]:
                surrogate[pool_scores._run_name(run["run"])] = float(run["surrogate_score"])
    if not expert:
        raise DatasetError(f"none of {[str(p) for p in paths]} is a dtwil_results.py file, "
                           f"so the row has no expert or surrogate score")
    if max(expert) - min(expert) > 1e-6 * max(1.0, abs(max(expert))):
        raise DatasetError(f"the files disagree on the expert score: {sorted(set(expert))}")
    return expert[0], surrogate


def _surrogate_file_score(path: Path, success_rate: bool) -> float:
    """The score of a surrogate dataset file as ``dtwil_results.py`` gives it."""
    import acgym.datasets as datasets
    from acil.dtwil_results import surrogate_score

    return surrogate_score(datasets.load(path).returns(), success_rate)


def _row_info(task: dict, root: Path) -> tuple[float, dict[str, float]]:
    """The demos' score and the surrogate score per DTWIL run, from the row's
    ``dtwil_results.py`` files (``files`` and ``info_from``)."""
    files = [root / f for f in task["files"]] + [root / f for f in task.get("info_from", [])]
    return _runs_info(files)


def _surrogates_of(task: dict, root: Path, known: dict[str, float], runs: set[str],
                   success_rate: bool) -> dict[str, float]:
    """``known`` plus, for each of ``runs`` not in it, the score of its surrogate file (the run
    itself, or a run folder's ``surrogate.hdf5``)."""
    out = dict(known)
    for run in sorted(runs - out.keys()):
        if run.endswith(".hdf5") and (root / run).is_file():
            out[run] = _surrogate_file_score(root / run, success_rate)
        elif (root / run / "surrogate.hdf5").is_file():  # a committed run folder
            out[run] = _surrogate_file_score(root / run / "surrogate.hdf5", success_rate)
    missing = runs - out.keys()
    if missing:
        raise DatasetError(f"{task['label']}: no dtwil_results.py file or surrogate file for "
                           f"{sorted(missing)}")
    return out


def table_row(task: dict, root: Path = REPO) -> dict[str, str]:
    """One task's cells, from its spec entry (paths relative to ``root``)."""
    files = [root / f for f in task["files"]]
    projected_only = [root / f for f in task.get("projected_from", [])]
    seeds = task.get("dtwil_bc_seeds")
    expert, surrogate = _row_info(task, root)
    small = abs(expert) <= 1.0
    cells = {"task": task["label"], "expert": _fmt(expert, small)}
    for metric in ("score", "d_dtw"):
        pooled = pool_scores.pool(files, projected_only, metric, seeds)
        dtwil, projected = pooled["DTWIL+BC"], [s for _, _, s in pooled["projected BC"]]
        point, low, high = pool_scores.bootstrap_difference(dtwil, projected)
        tight = small and metric == "score"
        cells[f"projected {metric}"] = _mean_std(projected, tight)
        cells[f"dtwil {metric}"] = _mean_std([s for *_, s in dtwil], tight)
        cells[f"difference {metric}"] = (f"{_fmt(point, tight, True)} [{_fmt(low, tight, True)}, "
                                         f"{_fmt(high, tight, True)}]")
    runs = {r for r, _, _ in dtwil}
    cells["policies"] = f"{len(runs)} runs, {len(dtwil)} policies"
    surrogate = _surrogates_of(task, root, surrogate, runs, small)
    cells["surrogate"] = _mean_std([surrogate[r] for r in sorted(runs)], small)
    cells["setting"] = task.get("setting", "")
    return cells


def per_run(task: dict, root: Path = REPO) -> tuple[list[tuple[str, float, float]], float]:
    """``(run, surrogate score, mean DTWIL+BC score)`` per DTWIL run of one task, and the
    Pearson correlation of the two columns over the runs (NaN with fewer than 3 runs)."""
    files = [root / f for f in task["files"]]
    pooled = pool_scores.pool(files, [root / f for f in task.get("projected_from", [])],
                              "score", task.get("dtwil_bc_seeds"))
    expert, known = _row_info(task, root)
    surrogate = _surrogates_of(task, root, known, {r for r, _, _ in pooled["DTWIL+BC"]},
                               abs(expert) <= 1.0)
    by_run: dict[str, list[float]] = {}
    for run, _, score in pooled["DTWIL+BC"]:
        by_run.setdefault(run, []).append(score)
    rows = [(run, surrogate[run], float(np.mean(v))) for run, v in sorted(by_run.items())]
    r = (float(np.corrcoef([a for _, a, _ in rows], [b for *_, b in rows])[0, 1])
         if len(rows) >= 3 else float("nan"))
    return rows, r


COLUMNS = [("task", "task"), ("expert", "expert"), ("projected score", "projected BC"),
           ("surrogate", "surrogate data"), ("dtwil score", "DTWIL+BC"),
           ("difference score", "difference, 95 % interval"),
           ("projected d_dtw", "d_DTW projected BC"), ("dtwil d_dtw", "d_DTW DTWIL+BC"),
           ("difference d_dtw", "d_DTW difference"), ("policies", "DTWIL runs, policies"),
           ("setting", "setting")]


def markdown(rows: list[dict[str, str]]) -> str:
    lines = ["| " + " | ".join(title for _, title in COLUMNS) + " |",
             "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(row[key] for key, _ in COLUMNS) + " |" for row in rows]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("spec", type=Path)
    parser.add_argument("--per-run", metavar="LABEL", default=None,
                        help="per DTWIL run of this task: surrogate score and DTWIL+BC mean")
    args = parser.parse_args()
    try:
        spec = json.loads(args.spec.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise DatasetError(f"{args.spec}: not a readable table spec ({err})") from err
    if args.per_run is None:
        print(markdown([table_row(task) for task in spec["tasks"]]))
        return
    tasks = [t for t in spec["tasks"] if t["label"] == args.per_run]
    if not tasks:
        raise DatasetError(f"no task {args.per_run!r} in {args.spec}; it has "
                           f"{[t['label'] for t in spec['tasks']]}")
    rows, r = per_run(tasks[0])
    print("| DTWIL run | surrogate data | DTWIL+BC, mean over its policies |\n|---|---|---|")
    for run, surrogate, mean in rows:
        print(f"| {run} | {surrogate:.2f} | {mean:.2f} |")
    print(f"Pearson correlation over {len(rows)} runs: {r:.2f}")


if __name__ == "__main__":
    main()
