"""What a DTWIL run's alignment episodes did, from its checkpoint (``episodes.csv``): count,
length, return, why they ended, the lengths of the kept surrogates, and, for them, the success
rate by the length of their expert demo (Maze2d).

    python scripts/dtwil_episodes.py --run runs/hm_medium_pop100_15k_s0
    python scripts/dtwil_episodes.py --run runs/mb_quick_50k_s0 --experts acil/maze2d-expert-v0
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import Counter
from pathlib import Path

import numpy as np

import acgym.datasets as datasets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True)
    parser.add_argument("--experts", default=None,
                        help="the run's expert dataset: adds success by expert length")
    parser.add_argument("--length-bins", type=int, nargs="+", default=[150, 220])
    args = parser.parse_args()
    run = Path(args.run)
    with open(run / "dtwil" / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    steps = np.array([int(r["steps"]) for r in rows])
    returns = np.array([float(r["return"]) for r in rows])
    summary = {"run": args.run, "episodes": len(rows), "env_steps": int(steps.sum()),
               "steps_min": int(steps.min()), "steps_mean": float(steps.mean()),
               "steps_max": int(steps.max()), "return_mean": float(returns.mean()),
               "return_max": float(returns.max()), "ends": dict(Counter(r["end"] for r in rows)),
               "first_five_steps": steps[:5].tolist(), "last_five_steps": steps[-5:].tolist()}
    cut = [int(r["t_pg"]) / int(r["expert_len"]) for r in rows if r["end"] == "truncated"]
    if cut:  # how far along its expert an episode cut by the env's time limit had come
        summary["truncated_progress_median"] = float(np.median(cut))
    if (run / "surrogate.hdf5").exists():  # lengths of the kept surrogates, shortest first
        summary["kept_steps"] = sorted(len(t.acts) for t in
                                       datasets.load(run / "surrogate.hdf5").trajectories)
    if args.experts is not None:
        surrogates = datasets.load(run / "surrogate.hdf5")
        if "Maze2d" not in surrogates.metadata.env_id:
            raise SystemExit(f"--experts: success by expert length is defined for Maze2d "
                             f"(reaching the goal); this run is {surrogates.metadata.env_id}")
        experts = list(datasets.load(args.experts).trajectories)
        kept = list(surrogates.trajectories)
        expert_len = np.array([len(experts[int(t.infos["expert_index"][0])].acts) for t in kept])
        success = np.array([t.episode_return > 0 for t in kept])
        edges = [0, *args.length_bins, np.inf]
        summary["kept_success"] = float(success.mean())
        summary["kept_failures_cut_at_steps"] = sorted({len(t.acts) for t, s in
                                                        zip(kept, success) if not s})
        summary["kept_success_by_expert_length"] = {
            f"[{lo}, {hi})": {"demos": int(m.sum()), "success": float(success[m].mean())}
            for lo, hi in zip(edges[:-1], edges[1:])
            if (m := (expert_len >= lo) & (expert_len < hi)).any()}
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
