"""Evaluate finished DTWIL runs and print the results row (see acil/dtwil_results.py).

    python scripts/dtwil_results.py --label M+B --runs runs/mb_quick_50k_s0 runs/mb_quick_50k_s1 \
        --experts acil/maze2d-expert-v0 --episodes 50 --out mb_quick_50k_results.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

import acgym.datasets as datasets
from acgym.io_utils import atomic_path
from acil.dtwil_results import TABLE_HEADER, evaluate_run, format_table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--label", required=True)
    parser.add_argument("--runs", nargs="+", required=True)
    parser.add_argument("--experts", required=True)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--bc-batches", type=int, default=10_000)
    parser.add_argument("--out", default=None, help="JSON file for the per-run numbers")
    args = parser.parse_args()
    torch.set_num_threads(1)
    source = datasets.load(args.experts)
    experts = list(source.trajectories)
    returns = np.array([t.episode_return for t in experts], dtype=float)
    expert_score = float(np.mean(returns > 0)) if args.label.startswith("M+") else \
        float(np.mean(returns))
    rows = []
    for run in args.runs:
        row = evaluate_run(run, experts, n_batches=args.bc_batches, episodes=args.episodes)
        print(json.dumps(row), flush=True)
        rows.append(row)
    print(TABLE_HEADER)
    print(format_table(rows, expert_score, args.label))
    if args.out:
        with atomic_path(Path(args.out)) as tmp:
            Path(tmp).write_text(json.dumps({"expert_score": expert_score, "runs": rows},
                                            indent=1))


if __name__ == "__main__":
    main()
