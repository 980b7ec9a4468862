"""How close the Wipe arm's joints come to their limits: in datasets, and in a policy's episodes.

A Wipe episode ends when any arm joint is within robosuite's tolerance (0.1 rad) of its range
(``info["joint_limit"]``, ``docs/wipe.md``). This measures, per joint of the Panda arm:

* for each ``--data`` dataset (demos, DTWIL surrogates): the joint's range over all states, its
  smallest margin to a limit and the share of states within the tolerance;
* for each ``--policy`` (a learner's saved policy, loaded by ``--method``'s learner): the
  episodes on the constrained env from ``--seed`` on (the protocol's test starts by default,
  run by :func:`baselines.evaluation.evaluate_policy` as a ``table1`` cell's report is), each
  with its length, how it ended, its smallest margin per joint, the joint nearest its limit
  when it ended, and per joint the step from which it stayed outside the range of the first
  ``--data`` dataset to the end (the states the policy was trained on, when that is what is
  passed first).

The joint angles are the first seven observation entries (``robot0_joint_pos``); the limits are
the model's ``jnt_range``. Nothing is chosen from these episodes.

Example:
    python scripts/wipe_joint_margins.py --task W+B \\
        --data results/table1/dtwil/W-B/seed2/surrogate.hdf5 acil/wipe-expert-v0 \\
        --policy OUT/runs/W-B/bc/surrogate/seed2/best_model.zip --episodes 20 --out FILE.json
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

import acgym
from acgym.errors import ACILError
from acgym.io_utils import atomic_path
from acil.episode_starts import add_test_start_arguments, first_seed
from acil.protocol import load_protocol

#: robosuite's ``Robot.check_q_limits`` tolerance (rad).
TOLERANCE = 0.1
#: Observation entries holding the arm's joint angles (``robot0_joint_pos``).
JOINTS = slice(0, 7)


def joint_ranges(env) -> np.ndarray:
    """The arm's joint limits, ``(7, 2)`` (rad), from the robosuite model behind ``env``."""
    rs = env.unwrapped.rs_env
    robot = rs.robots[0]
    return np.asarray(rs.sim.model.jnt_range[robot._ref_joint_indexes], dtype=np.float64)


def margins(q: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Distance of each joint angle to its nearer limit: ``(T, 7)`` from ``q`` ``(T, 7)``."""
    return np.minimum(q - limits[:, 0], limits[:, 1] - q)


def dataset_row(name: str, states: list[np.ndarray], limits: np.ndarray) -> dict:
    """Per-joint range, smallest margin and share within the tolerance over all ``states``."""
    q = np.concatenate([s[:, JOINTS] for s in states])
    m = margins(q, limits)
    return {"data": name, "episodes": len(states), "states": len(q),
            "q_min": q.min(0).round(3).tolist(), "q_max": q.max(0).round(3).tolist(),
            "min_margin": m.min(0).round(3).tolist(),
            "share_within_tolerance": (m < TOLERANCE).mean(0).round(4).tolist()}


def first_outside(q: np.ndarray, low: np.ndarray, high: np.ndarray) -> list[int | None]:
    """Per joint, the first step at which ``q`` ``(T, 7)`` is outside ``[low, high]`` (each
    ``(7,)``) and stays outside to the end, or None when its last step is inside."""
    outside = (q < low) | (q > high)
    steps: list[int | None] = []
    for j in range(q.shape[1]):
        inside = np.flatnonzero(~outside[:, j])
        if len(inside) == len(q) or (len(inside) and inside[-1] == len(q) - 1):
            steps.append(None)
        else:
            steps.append(int(inside[-1]) + 1 if len(inside) else 0)
    return steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", required=True, help="a Wipe task label or id (W+B, W+L2)")
    parser.add_argument("--data", nargs="*", default=[],
                        help="datasets (ids or paths); the first gives the range a policy's "
                             "episodes are checked against")
    parser.add_argument("--policy", nargs="*", default=[], help="saved policies (.zip)")
    parser.add_argument("--method", default="bc", help="the learner that saved --policy")
    add_test_start_arguments(parser)
    args = parser.parse_args(argv)
    try:
        spec = acgym.get_task(args.task)
        if spec.base_id != acgym.get_task("W+B").base_id:
            raise ACILError(f"--task {args.task!r} is not a Wipe task; pass W+B or W+L2")
        protocol = load_protocol(args.protocol)
        if args.policy and not args.data:
            raise ACILError("--policy needs --data: the first dataset is the range its "
                            "episodes are checked against")
    except ACILError as exc:
        parser.exit(2, f"error: {exc}\n")
    if args.episodes < 1:
        parser.exit(2, "error: --episodes must be >= 1\n")

    import gymnasium as gym
    import torch

    import acgym.datasets as datasets
    from baselines.evaluation import evaluate_policy
    from baselines.registry import get_learner

    torch.set_num_threads(1)
    seed = first_seed(args, protocol, spec.label)
    env = gym.make(spec.id)
    env.reset(seed=seed)
    limits = joint_ranges(env)
    out = {"task": spec.label, "tolerance": TOLERANCE, "limits": limits.tolist(),
           "data": [], "policies": []}
    print(f"{spec.label}: joint limits (rad) {np.round(limits, 3).tolist()}")
    for source in args.data:
        states = [np.asarray(t.obs, dtype=np.float64) for t in datasets.load(source)]
        row = dataset_row(source, states, limits)
        out["data"].append(row)
        print(f"data {source}: {row['episodes']} episodes, {row['states']} states; smallest "
              f"margin per joint {row['min_margin']}; share within {TOLERANCE} rad "
              f"{row['share_within_tolerance']}", flush=True)
    if out["data"]:
        low, high = (np.asarray(out["data"][0][k]) for k in ("q_min", "q_max"))
    for path in args.policy:
        policy = get_learner(args.method).cls.load_policy(path, device="cpu")
        result = evaluate_policy(policy, env, n_episodes=args.episodes, seed=seed)
        episodes = []
        for k, (traj, end) in enumerate(zip(result.rollouts, result.ends)):
            m = margins(traj[:, JOINTS], limits)
            leaves = first_outside(traj[:, JOINTS], low, high)
            nearest = int(m[-1].argmin())
            episode = {"seed": seed + k, "length": len(traj) - 1, "end": end,
                       "min_margin": m.min(0).round(3).tolist(),
                       "nearest_joint_at_end": nearest,
                       "margin_at_end": round(float(m[-1].min()), 3),
                       "outside_data_from_step": leaves}
            episodes.append(episode)
            print(f"  {path} episode {k}: {episode['length']} steps, {end}; nearest joint at "
                  f"the end {nearest} ({episode['margin_at_end']} rad), outside the data's "
                  f"range from step {leaves[nearest]} on", flush=True)
        row = dataset_row(path, result.rollouts, limits)
        row["rollouts"] = episodes
        out["policies"].append(row)
        print(f"policy {path}: smallest margin per joint {row['min_margin']}", flush=True)
    env.close()
    if args.out:
        with atomic_path(args.out) as tmp, open(tmp, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
