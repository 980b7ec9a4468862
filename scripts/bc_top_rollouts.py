"""BC on the k lowest-DTW alignment rollouts per expert trajectory of a finished DTWIL run.

DTWIL keeps one surrogate per expert trajectory (the paper's Algorithm 1); this asks whether BC
gains from more of the run's rollouts. Every rollout of the run is in its checkpoint
(``dtwil/rollouts.npz``), so no rerun is needed (``acil surrogate --top-k K`` writes the same
data as a dataset, ``surrogate.export.top_rollouts`` picks it):

    python scripts/bc_top_rollouts.py --run runs/hm_medium_pop100_30k_s0 --k 2 3 \\
        --bc-seeds 0 1 2 --episodes 10 --out hm_top_rollouts.json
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
from surrogate.dtwil import load_result
from surrogate.export import top_rollouts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True)
    parser.add_argument("--k", type=int, nargs="+", default=[1, 3])
    add_bc_arguments(parser)
    args = parser.parse_args()
    torch.set_num_threads(1)
    settings = bc_settings(args)
    record = settings_record(settings, args.bc_batches)
    run = Path(args.run)
    result = load_result(run)
    spec = get_task(result.config.task)
    experts = list(datasets.load(EXPERT_DATASETS[spec.base_id]).trajectories)
    normalizer = metric_normalizer([t.obs for t in experts])
    env = gym.make(spec.id)
    rows = []
    for k in args.k:
        demos = [t for _, _, t in top_rollouts(result, k)]
        scores = []
        for seed in args.bc_seeds:
            s = bc_summary(env, demos, seed, args.bc_batches, args.episodes, experts, normalizer,
                           **settings)
            scores.append(s["score"])
            row = {"run": str(run), "k": k, "transitions": int(sum(len(t.acts) for t in demos)),
                   "data_return": float(np.mean([t.rews.sum() for t in demos])),
                   "bc_seed": seed, "score": s["score"], "d_dtw": s["d_dtw_mean"]}
            row.update(record)
            print(json.dumps(row), flush=True)
            rows.append(row)
        print(f"k={k}: {len(demos)} rollouts, BC {np.mean(scores):.0f} ± {np.std(scores):.0f}")
    if args.out:
        with atomic_path(args.out) as tmp:
            Path(tmp).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
