"""Reference projections by per-sample optimisation: slow, general, for tests and custom sets.

Polyhedral constraints go through qpsolvers with the proxsuite (ProxQP) backend. ``L2Groups``
is not polyhedral; its reference is an independent per-group bisection on the KKT multiplier,
run to machine precision (and cross-checked against scipy's SLSQP in the tests).
"""

from __future__ import annotations

import numpy as np

from acgym.errors import ACILError

QP_TOLERANCE = 1e-12


def _feasible(x: np.ndarray, G, h, atol: float = 1e-7) -> bool:
    """Whether ``x (n,)`` satisfies ``G x <= h`` (when there are rows) and the box."""
    if np.max(np.abs(x)) > 1.0 + atol:
        return False
    return G is None or len(G) == 0 or bool(np.all(np.asarray(G) @ x <= np.asarray(h) + atol))


def _solve_one(constraint, w_row, y):
    import qpsolvers

    n = constraint.act_dim
    _, G, h, _ = constraint._qp_rows(w_row)
    box = dict(lb=-np.ones(n), ub=np.ones(n))
    # ProxQP first, accurate to ~1e-12 with its duality-gap check; it occasionally reports no
    # convergence on badly scaled rows (a weight near 0), where it succeeds without its
    # preconditioner; quadprog (exact active set) is the last resort.
    attempts = [
        ("proxqp", dict(eps_abs=QP_TOLERANCE, eps_rel=0.0, check_duality_gap=True,
                        eps_duality_gap_abs=QP_TOLERANCE, eps_duality_gap_rel=0.0)),
        ("proxqp", dict(eps_abs=1e-10, eps_rel=0.0, compute_preconditioner=False)),
        ("quadprog", {}),
    ]
    # The first attempt's answer is taken when it is feasible. When it fails, both fallbacks
    # run and the nearer feasible answer wins: ProxQP without its preconditioner can stop at a
    # feasible point farther than the optimum.
    first, *fallbacks = attempts
    x = qpsolvers.solve_qp(np.eye(n), -y, G, h, solver=first[0], **box, **first[1])
    if x is not None and _feasible(x, G, h):
        return x
    answers = []
    for solver, settings in fallbacks:
        x = qpsolvers.solve_qp(np.eye(n), -y, G, h, solver=solver, **box, **settings)
        if x is not None and _feasible(x, G, h):
            answers.append(x)
    if answers:
        return min(answers, key=lambda a: float(np.sum((a - y) ** 2)))
    raise ACILError(f"reference QP failed for {constraint!r} at action {y}")


def bisect_ball_box(y: np.ndarray, sq_bound: float, iters: int = 200) -> np.ndarray:
    """Projection of each row of ``y (N, k)`` onto ``{||x||^2 <= R, |x| <= 1}`` by bisection
    on the scale ``t`` in ``x = clip(t y, -1, 1)`` (vectorised over rows)."""
    lo, hi = np.zeros(len(y)), np.ones(len(y))
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        over = (np.clip(mid[:, None] * y, -1, 1) ** 2).sum(-1) > sq_bound
        hi = np.where(over, mid, hi)
        lo = np.where(over, lo, mid)
    feasible = (np.clip(y, -1, 1) ** 2).sum(-1) <= sq_bound
    t = np.where(feasible, 1.0, lo)
    return np.clip(t[:, None] * y, -1, 1)


def project_qp(constraint, w, actions: np.ndarray) -> np.ndarray:
    """Per-sample reference projection of ``actions (N, act_dim)``; ``w (N, k)`` or ``None``."""
    from acgym.constraints.l2_groups import L2Groups

    actions = np.asarray(actions, dtype=np.float64)
    if isinstance(constraint, L2Groups):
        out = np.clip(actions, -1, 1)
        for g, b in zip(constraint.groups, constraint.bounds):
            out[:, list(g)] = bisect_ball_box(actions[:, list(g)], b)
        return out
    out = np.empty_like(actions)
    for i, y in enumerate(actions):
        out[i] = _solve_one(constraint, None if w is None else w[i], y)
    return out
