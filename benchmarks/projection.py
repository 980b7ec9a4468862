"""Fast exact projection vs the per-sample reference, for every task and a user polyhedron.

    python benchmarks/projection.py [--n 10000] [--repeats 7] [--cases tasks polyhedral]

For each task: ``n`` actions drawn far outside the set (N(0, 3^2) per coordinate) at
observations from random rollouts of the base env. The fast path is timed (median of
``repeats``) against the per-sample reference loop in the same process: one ProxQP solve per
action through qpsolvers for the polyhedral families, one scipy SLSQP solve per action for the
(non-polyhedral) L2 groups, timed on a subset of ``--slsqp-n`` and scaled. Prints the speed-up
and the largest distance between the two answers.

The ``polyhedral`` case is a user's own ``Polyhedral(6, G, h, obs_dim=8, batched=True)`` with 12
state-dependent rows, ``G(s) = G0 + 0.3 s U`` and ``h(s) = 0.2 + 0.3 (s V)^2`` (``a = 0`` is
always feasible), at ``n`` random states: the batched projection (the callables' time included)
against one ProxQP solve per pair, both through ``Polyhedral.project``, then the same batch as
float32 CPU tensors and as ``(P, H, act_dim)`` plans with ``(P, H, obs_dim)`` observations.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import acgym
from acgym.constraints import Polyhedral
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


def random_polyhedral(rng: np.random.Generator, act_dim: int = 6, rows: int = 12,
                      obs_dim: int = 8) -> Polyhedral:
    """``Polyhedral`` with ``rows`` state-dependent rows, ``G(s) = G0 + 0.3 s U`` and
    ``h(s) = 0.2 + 0.3 (s V)^2`` for ``obs (N, obs_dim)`` (numpy arrays or torch tensors), so
    that ``a = 0`` is always feasible."""
    G0 = rng.normal(size=(rows, act_dim))
    U = rng.normal(size=(obs_dim, rows * act_dim)) / np.sqrt(obs_dim)
    V = rng.normal(size=(obs_dim, rows)) / np.sqrt(obs_dim)

    def like(a, obs):  # the constant as the kind of obs (numpy array or torch tensor)
        return obs.new_tensor(a) if hasattr(obs, "new_tensor") else a

    def G(obs):  # (N, obs_dim) -> (N, rows, act_dim)
        return like(G0, obs) + 0.3 * (obs @ like(U, obs)).reshape(len(obs), rows, act_dim)

    def h(obs):  # (N, obs_dim) -> (N, rows)
        return 0.2 + 0.3 * (obs @ like(V, obs)) ** 2

    return Polyhedral(act_dim, G, h, obs_dim=obs_dim, batched=True)


def _time(fn, repeats: int, cpu: bool = False):
    """Median wall-clock seconds of ``fn()`` over ``repeats`` calls (and of this process's CPU
    seconds with ``cpu=True``, steadier on a shared machine)."""
    wall, used = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        used.append(time.process_time() - c0)
    return (float(np.median(wall)), float(np.median(used))) if cpu else float(np.median(wall))


def polyhedral_case(args, rng: np.random.Generator) -> None:
    """The batched polyhedral projection against the per-sample QP loop, in this process."""
    c = random_polyhedral(rng)
    obs = rng.normal(size=(args.n, c.obs_dim))
    actions = rng.normal(0, 3, size=(args.n, c.act_dim))
    c.project(obs[:10], actions[:10])  # compile numba first
    t_fast, cpu_fast = _time(lambda: c.project(obs, actions), args.repeats, cpu=True)
    fast = c.project(obs, actions)
    t0, c0 = time.perf_counter(), time.process_time()
    ref = c.project(obs, actions, method="qp")
    t_ref, cpu_ref = time.perf_counter() - t0, time.process_time() - c0
    d_fast = np.linalg.norm(fast - actions, axis=1)
    d_ref = np.linalg.norm(ref - actions, axis=1)
    print(f"{'poly':6s} {t_fast * 1e3:10.3f} {t_ref:14.2f} {t_ref / t_fast:9.0f} "
          f"{np.abs(ref - fast).max():11.2e}  qpsolvers/ProxQP per sample; 6-D action, 12 "
          f"state-dependent rows, {args.n} pairs; max |dist - dist_QP| "
          f"{np.abs(d_fast - d_ref).max():.1e}, max violation "
          f"{c.violation(obs, fast).max():.1e}", flush=True)
    print(f"{'':6s} CPU time: {cpu_fast * 1e3:.3f} ms against {cpu_ref:.2f} s, "
          f"{cpu_ref / cpu_fast:.0f}x")
    t_eval = _time(lambda: c.matrices(obs), args.repeats)
    print(f"{'':6s} of which {t_eval * 1e3:.3f} ms evaluate G(s) and h(s)")
    import torch

    torch.set_num_threads(1)  # one thread, as the numba kernel and the QP loop
    t_obs = torch.as_tensor(obs, dtype=torch.float32)
    t_act = torch.as_tensor(actions, dtype=torch.float32)
    t_torch = _time(lambda: c.project(t_obs, t_act, validate=False), args.repeats)
    print(f"{'':6s} {t_torch * 1e3:10.3f} ms as float32 CPU tensors "
          f"({t_ref / t_torch:.0f}x the QP loop)", flush=True)
    P, H = 500, 20  # a planner's plans: P samples of H steps
    p_obs = torch.as_tensor(rng.normal(size=(P, H, c.obs_dim)), dtype=torch.float32)
    p_act = torch.as_tensor(rng.normal(0, 3, size=(P, H, c.act_dim)), dtype=torch.float32)
    t_plan = _time(lambda: c.project(p_obs, p_act, validate=False), args.repeats)
    print(f"{'':6s} {t_plan * 1e3:10.3f} ms for ({P}, {H}, {c.act_dim}) float32 plans at "
          f"({P}, {H}, {c.obs_dim}) states", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--slsqp-n", type=int, default=500)
    parser.add_argument("--cases", nargs="+", choices=("tasks", "polyhedral"),
                        default=["tasks", "polyhedral"])
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    obs_cache: dict[str, np.ndarray] = {}
    print(f"{'task':6s} {'fast (ms)':>10s} {'reference (s)':>14s} {'speed-up':>9s} "
          f"{'max |diff|':>11s}  reference")
    for spec in acgym.TASKS.values() if "tasks" in args.cases else ():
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
    if "polyhedral" in args.cases:
        polyhedral_case(args, rng)


if __name__ == "__main__":
    main()
