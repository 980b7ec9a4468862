"""What a policy that holds still, or acts at random, scores on a task: the floor to read
a learner's number against.

Each policy runs on the task's constrained env (every action projected, as every learner's
is) through :func:`baselines.evaluation.evaluate_policy`, so its score, return, episode length
and ``d_DTW`` to the task's expert demos are computed exactly as a ``table1`` cell's are.

* ``zero``: the all-zero action (no force on Maze2d, no torque on MuJoCo, no motion of the
  Wipe arm's end effector under its delta-pose controller);
* ``random``: uniform over the action space (seeded), projected like any other action.

Nothing is chosen from these episodes, so they may run on a protocol's test starts (the
default: each task's ``test_seed`` in ``--protocol``, ``table1`` unless named).

Example:
    python scripts/reference_policies.py --task W+B W+L2 --episodes 20 --out FILE.json
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

import acgym
from acgym.errors import ACILError
from acgym.io_utils import atomic_path
from acil.compare.data import expert_source
from acil.episode_starts import add_test_start_arguments, first_seed
from acil.protocol import load_protocol
from baselines.evaluation import evaluate_policy


class ZeroPolicy:
    """``predict`` returns the all-zero ``(act_dim,)`` action."""

    def __init__(self, act_dim: int) -> None:
        self.action = np.zeros(act_dim, dtype=np.float32)

    def predict(self, obs: np.ndarray, deterministic: bool = True):
        return self.action.copy(), None


class RandomPolicy:
    """``predict`` returns a uniform draw over ``[low, high]`` (``(act_dim,)``), seeded."""

    def __init__(self, low: np.ndarray, high: np.ndarray, seed: int) -> None:
        self.low, self.high = np.asarray(low), np.asarray(high)
        self.rng = np.random.default_rng(seed)

    def predict(self, obs: np.ndarray, deterministic: bool = True):
        return self.rng.uniform(self.low, self.high).astype(np.float32), None


def make_policy(name: str, env, seed: int):
    space = env.action_space
    if name == "zero":
        return ZeroPolicy(space.shape[0])
    return RandomPolicy(space.low, space.high, seed)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", nargs="+", required=True, help="task labels or ids (W+B ...)")
    parser.add_argument("--policy", nargs="+", default=["zero", "random"],
                        choices=["zero", "random"])
    add_test_start_arguments(parser)
    args = parser.parse_args(argv)
    try:
        specs = [acgym.get_task(t) for t in args.task]
        protocol = load_protocol(args.protocol)
    except ACILError as exc:
        parser.exit(2, f"error: {exc}\n")
    if args.episodes < 1:
        parser.exit(2, "error: --episodes must be >= 1\n")

    import gymnasium as gym

    rows = []
    print("| task | policy | score | return | length | projected | d_DTW |")
    print("|---|---|---|---|---|---|---|")
    for spec in specs:
        demos = expert_source(spec.label)
        seed = first_seed(args, protocol, spec.label)
        for name in args.policy:
            env = gym.make(spec.id)
            try:
                policy = make_policy(name, env, seed)
                result = evaluate_policy(policy, env, n_episodes=args.episodes, seed=seed,
                                         expert_trajectories=demos)
            finally:
                env.close()
            s = result.summary()
            row = {"task": spec.label, "policy": name, "episodes": args.episodes,
                   "seed": seed, **s}
            rows.append(row)
            print(f"| {spec.label} | {name} | {s['score']:.3g} | {s['return_mean']:.1f} ± "
                  f"{s['return_std']:.1f} | {s['length_mean']:.0f} | "
                  f"{s['projection_rate']:.0%} | {s['d_dtw_mean']:.1f} |", flush=True)
    if args.out:
        with atomic_path(args.out) as tmp, open(tmp, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
