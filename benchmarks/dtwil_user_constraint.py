"""DTWIL with a user's Polyhedral constraint against the same set as a built-in family.

    python benchmarks/dtwil_user_constraint.py [--steps 600] [--repeats 2]

The car of ``examples/your_own_robot.py`` with its power limit ``|v a| <= c`` written two
ways: as a state-dependent ``Polyhedral`` (two rows ``+-v a <= c``, projected by the batched
dual active-set) and as the built-in ``Orthoplex`` with weight ``v`` (projected in closed
form). The same quick DTWIL run (same seed, same budget) is timed with each, in this process,
alternating, and the ratio of the medians is printed; the two runs' surrogates are compared
too (the two projections agree to about 1e-9, so the runs may part only by rounding).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from your_own_robot import ENV_ID, expert_demos, make_constraint  # noqa: E402

from acgym.constraints import Orthoplex  # noqa: E402
from acgym.wrappers import ActionConstraintWrapper  # noqa: E402
from surrogate import DTWIL, DTWILConfig  # noqa: E402


def run(constraint, demos, steps: int) -> tuple[float, object]:
    env = ActionConstraintWrapper(gym.make(ENV_ID), constraint)
    config = DTWILConfig.preset("quick", env, budget=steps, planner={"horizon": 30})
    t0 = time.perf_counter()
    result = DTWIL(env, demos, config=config, seed=0).run()
    return time.perf_counter() - t0, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--power", type=float, default=0.01)
    args = parser.parse_args()
    torch.set_num_threads(1)
    demos = expert_demos(3)
    constraints = {"Polyhedral (user)": make_constraint(args.power),
                   "Orthoplex (built-in)": Orthoplex(1, obs_indices=(1,), bound=args.power)}
    times = {name: [] for name in constraints}
    results = {}
    for _ in range(args.repeats):
        for name, c in constraints.items():
            seconds, results[name] = run(c, demos, args.steps)
            times[name].append(seconds)
    med = {name: statistics.median(t) for name, t in times.items()}
    for name, t in times.items():
        print(f"{name:22s} {med[name]:7.1f} s  (runs: {', '.join(f'{x:.1f}' for x in t)})")
    user, builtin = med["Polyhedral (user)"], med["Orthoplex (built-in)"]
    print(f"ratio Polyhedral / Orthoplex: {user / builtin:.2f} (target <= 2)")
    a, b = results.values()
    same = [np.allclose(a.surrogates[k].acts, b.surrogates[k].acts, atol=1e-6)
            for k in a.surrogates if k in b.surrogates]
    print(f"surrogates equal to 1e-6: {sum(same)} of {len(same)}")


if __name__ == "__main__":
    main()
