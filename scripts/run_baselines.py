"""Projected BC on the original Maze2d demos: success rate and d_DTW against BC epochs.

How BC's training length moves projected BC on M+B (docs/results/baselines.md; the paper
reports 0.61 for projected BC on M+B). Reads top to bottom: arguments, seeding, data, then train
and evaluate per seed.

    python scripts/run_baselines.py --seeds 3 --epochs 10,30,60 --episodes 20
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch


@dataclass
class Args:
    task: str = "M+B"
    """constrained task (label or id)"""
    dataset: str = "acil/maze2d-expert-v0"
    """original expert demonstrations"""
    seeds: int = 3
    """BC seeds 0..N-1"""
    epochs: tuple[int, ...] = (10, 30, 60)
    """BC epochs at which to evaluate (cumulative)"""
    episodes: int = 20
    """evaluation episodes (reset seeds 1000 + k)"""
    threads: int = 1
    """torch CPU threads"""


def parse() -> Args:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default=Args.task)
    p.add_argument("--dataset", default=Args.dataset)
    p.add_argument("--seeds", type=int, default=Args.seeds)
    p.add_argument("--epochs", default="10,30,60")
    p.add_argument("--episodes", type=int, default=Args.episodes)
    p.add_argument("--threads", type=int, default=Args.threads)
    a = p.parse_args()
    return Args(a.task, a.dataset, a.seeds, tuple(int(e) for e in a.epochs.split(",")),
                a.episodes, a.threads)


def main() -> None:
    args = parse()
    torch.set_num_threads(args.threads)
    import acgym
    import acgym.datasets as d
    from baselines.bc import BC
    from baselines.evaluation import evaluate_policy

    spec = acgym.get_task(args.task)
    ds = d.load(args.dataset)
    rows = []
    for seed in range(args.seeds):
        bc = BC(spec.id, ds, seed=seed)
        done = 0
        for ep in args.epochs:
            bc.learn((ep - done) * bc.batches_per_epoch)  # gradient steps of ep - done epochs
            done = ep
            proj = evaluate_policy(bc.policy, spec.id, n_episodes=args.episodes, seed=1000,
                                   expert_trajectories=ds).summary()
            free = evaluate_policy(bc.policy, gym.make(spec.base_id), n_episodes=args.episodes,
                                   seed=1000).summary()
            rows.append((seed, ep, proj["score"], proj["d_dtw_mean"], proj["projection_rate"],
                         free["score"]))
            print(f"seed {seed} epochs {ep}: projected score {proj['score']:.2f} d_dtw "
                  f"{proj['d_dtw_mean']:.1f} projection rate {proj['projection_rate']:.2f} | "
                  f"unconstrained score {free['score']:.2f}", flush=True)
    table = np.array(rows)
    for ep in args.epochs:
        sel = table[table[:, 1] == ep]
        print(f"epochs {ep}: projected score {sel[:, 2].mean():.2f} ± {sel[:, 2].std():.2f}, "
              f"d_dtw {sel[:, 3].mean():.1f} ± {sel[:, 3].std():.1f} over {len(sel)} seeds")


if __name__ == "__main__":
    main()
