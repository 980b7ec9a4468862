"""The constraint wrapper's per-step check and projection: the constraint's row path against
its checked API.

Every env step of every learner, evaluation and DTWIL run passes the action through
``ActionConstraintWrapper.feasible_action``: is it feasible at the observation it was chosen on,
and if not, its projection. This times that call as the wrapper makes it (``Constraint.gather``,
``violation_rows``, ``project_rows`` on one row) against the same call on ``violation`` and
``project`` (the wrapper with its row path switched off), interleaved, in the same process, on
every task's constraint, with the same random observations and actions (the share it
projects is printed); it checks that both apply the same actions, bit for bit, and prints CPU
microseconds per call and the ratio, one JSON line per task.

    OMP_NUM_THREADS=1 python benchmarks/wrapper_step.py [--calls 3000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

from acgym.tasks import TASKS
from acgym.wrappers import ActionConstraintWrapper


class _NoSim(gym.Env):
    """Only the spaces: the timed call never reaches a simulator."""

    def __init__(self, act_dim: int):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float64)
        self.action_space = gym.spaces.Box(-1, 1, (act_dim,), np.float32)


def timed(wrapper, observations, actions):
    out = []
    t0 = time.process_time()
    for obs, action in zip(observations, actions):
        wrapper._last_obs = obs
        out.append(wrapper.feasible_action(action))
    return time.process_time() - t0, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    for spec in TASKS.values():
        c = spec.make_constraint()
        rows, checked = (ActionConstraintWrapper(_NoSim(c.act_dim), c) for _ in range(2))
        checked._rows = False
        obs_dim = max(c.obs_indices, default=0) + 1
        observations = list(3.0 * rng.normal(size=(args.calls, obs_dim)))
        actions = list(rng.uniform(-1, 1, size=(args.calls, c.act_dim)))
        row_s, checked_s, same = [], [], True
        for _ in range(args.repeats):
            t_rows, got = timed(rows, observations, actions)
            t_checked, want = timed(checked, observations, actions)
            row_s.append(t_rows)
            checked_s.append(t_checked)
            same = same and all(np.array_equal(a[0], b[0]) and a[1:] == b[1:]
                                for a, b in zip(got, want))
        projected = float(np.mean([w[1] for w in want]))
        fast, slow = min(row_s), min(checked_s)
        print(json.dumps({"task": spec.label, "constraint": type(c).__name__,
                          "projected": round(projected, 2), "identical": same,
                          "us_per_call_checked": round(1e6 * slow / args.calls, 1),
                          "us_per_call_rows": round(1e6 * fast / args.calls, 1),
                          "speedup": round(slow / fast, 2)}), flush=True)


if __name__ == "__main__":
    main()
