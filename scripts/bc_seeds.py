"""BC on several datasets of one task over several BC seeds, evaluated behind the projection.

BC on five 1000-step demos varies a lot between seeds, so the DTWIL table trains several BC
seeds per dataset (projected BC on the expert demos, DTWIL+BC on each run's surrogates):

    python scripts/bc_seeds.py --task HC+B --data acil/halfcheetah-expert-v0 \\
        results/table1/dtwil/HC-B/seed0/surrogate.hdf5 --bc-seeds 0 1 2 --episodes 10 \\
        --out hcb_bc_seeds.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import acgym.datasets as datasets
from acgym.dtw import metric_normalizer
from acgym.io_utils import atomic_path
from acgym.tasks import get_task
from acil.compare import EXPERT_DATASETS
from acil.dtwil_results import add_bc_arguments, bc_settings, bc_summary, settings_record


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--data", nargs="+", required=True)
    add_bc_arguments(parser)
    args = parser.parse_args()
    torch.set_num_threads(1)
    settings = bc_settings(args)
    record = settings_record(settings, args.bc_batches)
    spec = get_task(args.task)
    experts = list(datasets.load(EXPERT_DATASETS[spec.base_id]).trajectories)
    normalizer = metric_normalizer([t.obs for t in experts])
    env = gym.make(spec.id)
    rows = []
    for data in args.data:
        demos = list(datasets.load(data).trajectories)
        for seed in args.bc_seeds:
            s = bc_summary(env, demos, seed, args.bc_batches, args.episodes, experts, normalizer,
                           **settings)
            row = {"data": data, "bc_seed": seed, "score": s["score"],
                   "d_dtw": s["d_dtw_mean"], "projection_rate": s["projection_rate"]}
            row.update(record)
            print(json.dumps(row), flush=True)
            rows.append(row)
    print(f"| data ({spec.label}) | score, mean ± std over BC seeds | d_DTW |")
    print("|---|---|---|")
    for data in args.data:
        sc = np.array([r["score"] for r in rows if r["data"] == data])
        dd = np.array([r["d_dtw"] for r in rows if r["data"] == data])
        d = 2 if np.all(np.abs(sc) <= 1.0) else 0  # success rates (Maze2d) keep two decimals
        print(f"| {data} | {sc.mean():.{d}f} ± {sc.std():.{d}f} | {dd.mean():.0f} ± "
              f"{dd.std():.0f} |")
    if args.out:
        with atomic_path(Path(args.out)) as tmp:
            Path(tmp).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
