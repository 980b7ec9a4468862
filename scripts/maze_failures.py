"""How BC policies fail on Maze2d: success, steps to the goal, and where the failed episodes end.

For each dataset and BC seed: BC (the table's settings, 10,000 steps) evaluated behind the task's
projection on the table's reset seeds; prints the success rate, the mean and median steps of the
successful episodes, and for each failed episode (all of them end at the env's 600-step limit)
the final distance to the goal and the distance moved in its last 100 steps.

    python scripts/maze_failures.py --data acil/maze2d-expert-v0 \
        results/surrogates/mb_h50_fullseg_s0.hdf5 --bc-seeds 0 1
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch

import acgym  # noqa: F401  (registers the tasks)
import acgym.datasets as datasets
from acil.dtwil_results import DEFAULT_BC_BATCHES, EVAL_SEED, _bc_policy
from baselines.evaluation import evaluate_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="ACIL/Maze2d-MB-v0",
                        choices=["ACIL/Maze2d-MB-v0", "ACIL/Maze2d-MO-v0"])
    parser.add_argument("--data", nargs="+", required=True, help="dataset ids or .hdf5 paths")
    parser.add_argument("--bc-seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--bc-batches", type=int, default=DEFAULT_BC_BATCHES)
    parser.add_argument("--episodes", type=int, default=50)
    args = parser.parse_args()
    torch.set_num_threads(1)
    env = gym.make(args.task)
    experts = datasets.load("acil/maze2d-expert-v0").trajectories
    for source in args.data:
        demos = datasets.load(source).trajectories
        for seed in args.bc_seeds:
            policy = _bc_policy(env, demos, seed, args.bc_batches)
            result = evaluate_policy(policy, args.task, n_episodes=args.episodes, seed=EVAL_SEED,
                                     expert_trajectories=experts)
            ok = result.successes.astype(bool)
            failed = [obs for obs, good in zip(result.rollouts, ok) if not good]
            # observation [x, y, vx, vy, goal_x, goal_y]
            to_goal = [float(np.linalg.norm(o[-1, :2] - o[-1, 4:6])) for o in failed]
            moved = [float(np.linalg.norm(o[-1, :2] - o[max(0, len(o) - 101), :2])) for o in failed]
            steps = result.lengths[ok]
            print(f"{source} BC seed {seed}: success {ok.mean():.2f}; steps to the goal "
                  f"{steps.mean():.0f} (median {np.median(steps):.0f}); {len(failed)} failed, "
                  f"distance to the goal at the end {np.round(to_goal, 1).tolist()}, moved in "
                  f"the last 100 steps {np.round(moved, 2).tolist()}", flush=True)
    env.close()


if __name__ == "__main__":
    main()
