"""Pool the BC scores of several result JSONs into the two columns of the DTWIL table.

The DTWIL table's main rows are means over DTWIL seeds times BC seeds, gathered from the
outputs of ``scripts/dtwil_results.py`` (one BC per run, at the run's seed, on both the
expert demos and the run's surrogates) and ``scripts/bc_seeds.py`` (more BC seeds). This
prints, per column, every score (``--metric d_dtw``: every d_DTW), their mean ± std
(population std, ``ddof=0``) and count:

    python -m acil.pooling hm_s0_results.json hm_s0_bc_seeds.json ...

Every file must come from one BC setting (``bc_seeds.py``'s ``--bc`` / ``--bc-ensemble``,
recorded in its rows; none recorded means the defaults): pooling two settings is refused.
``bc_top_rollouts.py`` rows (BC on the ``k`` lowest-DTW rollouts per demo) are DTWIL+BC rows
whose setting includes ``k``; compare them with projected BC by ``--projected-setting-from``.

A projected-BC score is a BC on an expert dataset (``acil/...-expert-v0``); it depends only on
the BC seed, so one seed found in several files counts once (the files must agree on it).
Every other dataset is DTWIL's surrogate data, counted once per (dataset, BC seed).

With both columns present it also prints the difference of their means (DTWIL+BC minus
projected BC) with a 95 % bootstrap interval: projected BC's scores are resampled over BC
seeds; DTWIL+BC's hierarchically, over DTWIL runs and then over BC seeds within each drawn run
(the policies of one run share its surrogates, so they are not independent draws).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from acgym.errors import DatasetError


def _run_name(data: str) -> str:
    """A run folder and its ``surrogate.hdf5`` name the same data."""
    return data[: -len("/surrogate.hdf5")] if data.endswith("/surrogate.hdf5") else data


def _setting(row: dict) -> str:
    """The BC setting a result row was made with (``"default"`` when it records none)."""
    bc, ensemble = row.get("bc") or {}, row.get("bc_ensemble", 1)
    if not bc and ensemble == 1:
        return "default"
    parts = [f"{k}={v}" for k, v in sorted(bc.items())]
    return ", ".join(parts + ([f"ensemble={ensemble}"] if ensemble != 1 else []))


def _setting_of(paths: list[Path], top_k: int | None = None) -> str:
    """The BC setting of ``paths``' rows (of ``k`` ``top_k`` where given; see :func:`pool`)."""
    settings = {r["setting"] for path in paths for r in _rows(path)
                if top_k is None or r.get("k", top_k) == top_k}
    return ", ".join(sorted(settings))


def _rows(path: Path) -> list[dict]:
    """``(column, data, bc_seed, score)`` rows of one JSON file of either script."""
    try:
        content = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise DatasetError(f"{path}: not a readable results JSON ({err})") from err
    rows = []
    if isinstance(content, list):  # scripts/bc_seeds.py or scripts/bc_top_rollouts.py
        for r in content:
            if "data" not in r and {"run", "k"} <= r.keys():  # bc_top_rollouts.py
                setting = _setting(r)
                rows.append({"column": "DTWIL+BC", "data": _run_name(str(r["run"])),
                             "bc_seed": r["bc_seed"], "score": r["score"],
                             "d_dtw": r.get("d_dtw"), "k": int(r["k"]),
                             "setting": f"top {r['k']} rollouts per demo"
                                        + ("" if setting == "default" else f", {setting}")})
                continue
            expert = str(r["data"]).startswith("acil/")
            rows.append({"column": "projected BC" if expert else "DTWIL+BC",
                         "data": "expert" if expert else _run_name(r["data"]),
                         "bc_seed": r["bc_seed"],
                         "score": r["score"], "d_dtw": r.get("d_dtw"),
                         "setting": _setting(r)})
    elif isinstance(content, dict) and "runs" in content:  # scripts/dtwil_results.py
        for run in content["runs"]:
            rows.append({"column": "projected BC", "data": "expert", "bc_seed": run["seed"],
                         "score": run["projected_bc_score"],
                         "d_dtw": run.get("projected_bc_d_dtw"), "setting": "default"})
            rows.append({"column": "DTWIL+BC", "data": _run_name(run["run"]),
                         "bc_seed": run["seed"],
                         "score": run["dtwil_bc_score"], "d_dtw": run.get("dtwil_bc_d_dtw"),
                         "setting": "default"})
    else:
        raise DatasetError(f"{path}: neither a bc_seeds.py list nor a dtwil_results.py "
                           f"object with 'runs'")
    return rows


def pool(paths: list[Path], projected_only: list[Path] = (), metric: str = "score",
         dtwil_bc_seeds: list[int] | None = None,
         top_k: int | None = None) -> dict[str, list[tuple[str, int, float]]]:
    """Column -> ``(data, bc_seed, score)`` entries, each (data, BC seed) once; of the files
    in ``projected_only`` only the projected-BC scores are taken (e.g. a shorter budget's run
    whose projected BC is the same). ``metric``: ``"score"`` or ``"d_dtw"``.
    ``dtwil_bc_seeds``: keep only these BC seeds in the DTWIL+BC column (e.g. the table's
    protocol, BC seeds 0-2 per run, from files that also hold others); projected BC keeps all.
    ``top_k``: of ``bc_top_rollouts.py`` rows keep only those of this ``k``."""
    seen: dict[tuple[str, str, int], float] = {}
    settings: dict[str, Path] = {}
    tagged = [(p, False) for p in paths] + [(p, True) for p in projected_only]
    for path, only_projected in tagged:
        for r in _rows(path):
            if only_projected and r["column"] != "projected BC":
                continue
            if top_k is not None and r.get("k", top_k) != top_k:
                continue
            if (dtwil_bc_seeds is not None and r["column"] == "DTWIL+BC"
                    and int(r["bc_seed"]) not in dtwil_bc_seeds):
                continue
            settings.setdefault(r["setting"], path)
            if len(settings) > 1:
                (first, first_path), (other, _) = list(settings.items())[:2]
                raise DatasetError(f"{path}: BC setting '{other}' but {first_path} has "
                                   f"'{first}'; pool the files of one BC setting at a time")
            key = (r["column"], r["data"], int(r["bc_seed"]))
            value = r[metric]
            if value is None:
                raise DatasetError(f"{path}: no {metric} for {key[0]} of {key[1]} at BC seed "
                                   f"{key[2]}")
            if key in seen and abs(seen[key] - value) > 1e-6 * max(1.0, abs(value)):
                raise DatasetError(f"{path}: {metric} of {key[0]} of {key[1]} at BC seed "
                                   f"{key[2]} is {value}, another file has {seen[key]}")
            seen[key] = float(value)
    out: dict[str, list[tuple[str, int, float]]] = {}
    for (column, data, seed), score in sorted(seen.items()):
        out.setdefault(column, []).append((data, seed, score))
    return out


def bootstrap_difference(dtwil: list[tuple[str, int, float]], projected: list[float],
                         n: int = 10_000, seed: int = 0) -> tuple[float, float, float]:
    """Difference of means (DTWIL+BC - projected BC) and its 95 % bootstrap interval; DTWIL's
    entries ``(run, bc_seed, score)`` are resampled by run, then by BC seed within a run."""
    rng = np.random.default_rng(seed)
    runs: dict[str, list[float]] = {}
    for run, _, score in dtwil:
        runs.setdefault(run, []).append(score)
    groups = [np.asarray(v) for v in runs.values()]
    proj = np.asarray(projected)
    diffs = np.empty(n)
    for k in range(n):
        drawn = [groups[i] for i in rng.integers(len(groups), size=len(groups))]
        d_mean = np.mean(np.concatenate([g[rng.integers(len(g), size=len(g))] for g in drawn]))
        diffs[k] = d_mean - proj[rng.integers(len(proj), size=len(proj))].mean()
    point = np.mean([s for _, _, s in dtwil]) - proj.mean()
    low, high = np.percentile(diffs, [2.5, 97.5])
    return float(point), float(low), float(high)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", type=Path)
    parser.add_argument("--projected-from", nargs="+", type=Path, default=[],
                        help="files to take only the projected-BC scores from")
    parser.add_argument("--metric", default="score", choices=["score", "d_dtw"])
    parser.add_argument("--dtwil-bc-seeds", nargs="+", type=int, default=None,
                        help="keep only these BC seeds in the DTWIL+BC column (default: all)")
    parser.add_argument("--top-k", type=int, default=None,
                        help="of bc_top_rollouts.py rows keep only those of this k")
    parser.add_argument("--projected-setting-from", nargs="+", type=Path, default=None,
                        help="take the projected-BC column from these files instead, pooled "
                             "apart (they may hold another BC setting than FILES: e.g. "
                             "DTWIL+BC with input noise against projected BC without)")
    args = parser.parse_args()
    pooled = pool(args.files, args.projected_from, args.metric, args.dtwil_bc_seeds,
                  args.top_k)
    if args.projected_setting_from is not None:
        other = pool(args.projected_setting_from, metric=args.metric)
        if "projected BC" not in other:
            raise DatasetError(f"no projected-BC score in {args.projected_setting_from}")
        pooled["projected BC"] = other["projected BC"]
        setting = _setting_of(args.projected_setting_from)
        print(f"projected BC from {len(args.projected_setting_from)} other files, "
              f"BC setting '{setting}'; DTWIL+BC's: '{_setting_of(args.files, args.top_k)}'")
    for column, entries in pooled.items():
        scores = np.array([s for _, _, s in entries])
        fmt = "{:.2f}" if np.all(np.abs(scores) <= 1.0) else "{:.0f}"
        listed = " / ".join(fmt.format(s) for s in scores)
        print(f"{column}: {fmt.format(scores.mean())} ± {fmt.format(scores.std())} "
              f"over {len(scores)} policies: {listed}")
        for data, seed, score in entries:
            print(f"  {data}  BC seed {seed}: {fmt.format(score)}")
    if {"DTWIL+BC", "projected BC"} <= pooled.keys():
        projected = [s for _, _, s in pooled["projected BC"]]
        point, low, high = bootstrap_difference(pooled["DTWIL+BC"], projected)
        fmt = "{:.2f}" if abs(point) <= 1.0 and abs(high) <= 1.0 else "{:.0f}"
        print(f"DTWIL+BC - projected BC: {fmt.format(point)}, 95 % bootstrap interval "
              f"[{fmt.format(low)}, {fmt.format(high)}]")


if __name__ == "__main__":
    main()
