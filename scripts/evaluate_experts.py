"""Deterministic returns of SB3 expert policies, unconstrained and behind each task's projection.

    python scripts/evaluate_experts.py --env hopper --policies acgym/data/experts/hopper.zip \
        experts_training/hopper_robust/snapshots/step_*.zip --episodes 5 --out FILE.json

For every policy: the mean return and episode length on the unconstrained base env, and the
same behind the projection wrapper of each task on that env (``--tasks``, default all of them),
over ``--episodes`` episodes with reset seeds 20000, 20001, ... . This is how an expert's gait
is judged before its demos are shipped: a gait that collapses once projected makes the
constrained task much harder than the paper's (docs/experts.md).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

import acgym  # noqa: F401  (registers the ids)
from acgym.experts.collect import load_sb3_expert
from acgym.experts.sb3_training import evaluate_policy
from acgym.io_utils import atomic_path
from acgym.tasks import TASKS, get_task

BASE_IDS = {"hopper": "ACIL/Hopper-v0", "halfcheetah": "ACIL/HalfCheetah-v0"}


def rollouts(policy, env_id: str, episodes: int, seed: int) -> dict:
    returns, lengths = evaluate_policy(policy, env_id, episodes, seed)
    return {"return_mean": float(returns.mean()), "return_std": float(returns.std()),
            "length_mean": float(lengths.mean()), "returns": [round(r, 1) for r in returns]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", choices=sorted(BASE_IDS), default="hopper")
    parser.add_argument("--policies", nargs="+", required=True, help="SB3 model zips")
    parser.add_argument("--tasks", nargs="*", default=None,
                        help="task labels (default every task on this env)")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=20_000)
    parser.add_argument("--out", default=None, help="write the results as JSON here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    base_id = BASE_IDS[args.env]
    tasks = args.tasks or [s.label for s in TASKS.values() if s.base_id == base_id]
    results = []
    for path in args.policies:
        policy = load_sb3_expert(args.env, path)
        row = {"policy": str(path), "unconstrained": rollouts(policy, base_id, args.episodes,
                                                              args.seed)}
        for label in tasks:
            row[label] = rollouts(policy, get_task(label).id, args.episodes, args.seed)
        results.append(row)
        cells = "  ".join(f"{k} {v['return_mean']:7.0f} ({v['length_mean']:4.0f} steps)"
                          for k, v in row.items() if k != "policy")
        print(f"{Path(path).name:24s} {cells}", flush=True)
    if args.out:
        payload = {"command": vars(args), "results": results}
        with atomic_path(args.out) as tmp:
            Path(tmp).write_text(json.dumps(payload, indent=2))


if __name__ == "__main__":
    main()
