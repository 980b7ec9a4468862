"""Fast exact projection vs the per-sample reference, for every task.

    python benchmarks/projection.py [--n 10000] [--repeats 7]

For each task: ``n`` actions drawn far outside the set (N(0, 3^2) per coordinate) at
observations from random rollouts of the base env. The fast path is timed (median of
``repeats``) against the per-sample reference loop in the same process: one ProxQP solve per
action through qpsolvers for the polyhedral families, one scipy SLSQP solve per action for the
(non-polyhedral) L2 groups, timed on a subset of ``--slsqp-n`` and scaled. Prints the speed-up
and the largest distance between the two answers.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import acgym
from acgym.rollouts import random_rollout_observations


def _slsqp_loop(constraint, actions):
    from scipy.optimize import minimize

    out = []
    for y in actions:
        cons = [{"type": "ineq", "fun": lambda z, g=g, b=b: b - (z[list(g)] ** 2).sum()}
                for g, b in zip(constraint.groups, constraint.bounds)]
        res = minimize(lambda z, y=y: ((z - y) ** 2).sum(), np.zeros(len(y)), method="SLSQP",
                       bounds=[(-1, 1)] * len(y), constraints=cons,
                       options={"ftol": 1e-14, "maxiter": 500})
        out.append(res.x)
    return np.array(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--slsqp-n", type=int, default=500)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    obs_cache: dict[str, np.ndarray] = {}
    print(f"{'task':6s} {'fast (ms)':>10s} {'reference (s)':>14s} {'speed-up':>9s} "
          f"{'max |diff|':>11s}  reference")
    for spec in acgym.TASKS.values():
        c = spec.make_constraint()
        obs = None
        if c.needs_obs:
            if spec.base_id not in obs_cache:
                obs_cache[spec.base_id] = random_rollout_observations(spec.base_id, args.n)
            obs = obs_cache[spec.base_id]
        actions = rng.normal(0, 3, size=(args.n, c.act_dim))
        c.project(None if obs is None else obs[:10], actions[:10])  # compile numba first
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            fast = c.project(obs, actions)
            times.append(time.perf_counter() - t0)
        t_fast = float(np.median(times))
        if spec.constraint_name == "l2_groups":
            m = min(args.slsqp_n, args.n)
            t0 = time.perf_counter()
            ref = _slsqp_loop(c, actions[:m])
            t_ref = (time.perf_counter() - t0) * args.n / m
            diff, name = np.abs(ref - fast[:m]).max(), f"scipy SLSQP per sample ({m}, scaled)"
        else:
            t0 = time.perf_counter()
            ref = c.project(obs, actions, method="qp")
            t_ref = time.perf_counter() - t0
            diff, name = np.abs(ref - fast).max(), "qpsolvers/ProxQP per sample"
        print(f"{spec.label:6s} {t_fast * 1e3:10.3f} {t_ref:14.2f} {t_ref / t_fast:9.0f} "
              f"{diff:11.2e}  {name}", flush=True)


if __name__ == "__main__":
    main()
