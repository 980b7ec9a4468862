"""Weighted-L1 families: the orthoplex ``sum_i |w_i a_i| <= c`` and max-power
``sum_i max(w_i a_i, 0) <= c``, with weights ``w`` read from the observation.

Exact projection (derivation in ``docs/tasks.md``). For ``y`` outside the set, the KKT
conditions of ``min ||x - y||^2  s.t.  sum_i |w_i| |x_i| <= c, |x_i| <= 1`` give

    x_i(lam) = sign(y_i) * clip(|y_i| - lam * |w_i|, 0, 1)

with the multiplier ``lam >= 0`` the root of the piecewise-linear, non-increasing
``g(lam) = sum_i |w_i| |x_i(lam)| = c``. Its breakpoints are ``(|y_i| - 1) / |w_i|`` and
``|y_i| / |w_i|``; the root lies between the largest breakpoint with ``g >= c`` and the smallest
with ``g < c``, where ``g`` is linear, so one interpolation gives it exactly. Every row is solved
at once, with no sort and no iteration: ``O(n^2)`` work per action for ``n <= 17`` coordinates.

Max-power is the same problem on the coordinates with ``w_i y_i > 0``: the others contribute
nothing as long as they keep their sign, so they are only clipped to the box.
"""

from __future__ import annotations

import itertools

import numpy as np

from acgym.constraints import _backend as B
from acgym.constraints import _float32_rows as F32
from acgym.constraints.base import Constraint
from acgym.errors import InfeasibleConstraintError, InvalidConstraintError


def shrink_weighted_l1(y, w_abs, c):
    """Project ``y`` onto ``{x : sum_i w_abs_i |x_i| <= c, |x_i| <= 1}``.

    Args:
        y: ``(N, n)`` points.
        w_abs: ``(N, n)`` non-negative weights (0 leaves a coordinate free inside the box).
        c: positive scalar budget.

    Returns:
        ``(N, n)`` projections.
    """
    u = abs(y)
    base = B.clip(u, 0.0, 1.0)
    g0 = (w_abs * base).sum(-1)
    positive = w_abs > 0
    safe_w = B.where(positive, w_abs, B.as_like(1.0, w_abs))
    zero = B.as_like(0.0, u)
    # breakpoints of g, (N, 2n); coordinates with no weight give 0 (a harmless candidate)
    b_sat = B.where(positive, B.maximum((u - 1.0) / safe_w, 0.0), zero)
    b_zero = B.where(positive, u / safe_w, zero)
    bps = B.concat([b_sat, b_zero], axis=-1)

    def g(lam):  # lam (N, k) -> (N, k)
        shrunk = B.clip(u[:, None, :] - lam[..., None] * w_abs[:, None, :], 0.0, 1.0)
        return (w_abs[:, None, :] * shrunk).sum(-1)

    g_bps = g(bps)
    inf = B.as_like(np.inf, u)
    lo = B.amax(B.where(g_bps >= c, bps, zero), axis=-1)  # g(0) = g0 > c for rows that need it
    hi = B.amin(B.where(g_bps < c, bps, inf), axis=-1)
    g_lo = g(lo[:, None])[:, 0]
    need = g0 > c
    hi = B.where(need, hi, lo + 1.0)  # rows already feasible: any finite hi, lam = 0 below
    g_hi = g(hi[:, None])[:, 0]
    denom = B.where(need, g_lo - g_hi, B.as_like(1.0, u))
    lam = B.where(need, lo + (g_lo - c) * (hi - lo) / denom, zero)
    shrunk = B.clip(u - lam[:, None] * w_abs, 0.0, 1.0)
    sign = y.sign() if B.is_torch(y) else np.sign(y)
    return sign * shrunk


def _dispatch(y, w_abs, c):
    """numba kernel for numpy input, the vectorised form for torch tensors."""
    if B.is_torch(y):
        return shrink_weighted_l1(y, w_abs, c)
    from acgym.constraints._kernels import weighted_l1_rows

    y64 = np.ascontiguousarray(y, dtype=np.float64)
    return weighted_l1_rows(y64, np.ascontiguousarray(w_abs, dtype=np.float64), float(c))


class _WeightedL1(Constraint):
    def __init__(self, act_dim: int, obs_indices, bound: float):
        obs_indices = tuple(obs_indices)
        if len(obs_indices) != act_dim:
            raise InvalidConstraintError(
                f"{type(self).__name__}: need one observation index per action coordinate "
                f"({act_dim}), got {len(obs_indices)}: {obs_indices}"
            )
        super().__init__(act_dim, obs_indices)
        if not np.isfinite(bound):
            raise InvalidConstraintError(f"{type(self).__name__}: bound must be finite, "
                                         f"got {bound}")
        if bound <= 0:
            raise InfeasibleConstraintError(
                f"{type(self).__name__}: bound must be > 0 (with 0 the agent cannot move any "
                f"joint with non-zero velocity), got {bound}"
            )
        self.bound = float(bound)

    def _params(self):
        return {"obs_indices": list(self.obs_indices), "bound": self.bound}

    #: Whether only coordinates pushing along ``w`` count (max-power) or all of them (orthoplex).
    _pushing_only = False

    @property
    def float32_rows(self) -> F32.RowKernels:
        return F32.RowKernels(self._float32_feasible, self._float32_project)

    def _float32_feasible(self, w, actions):
        from acgym.constraints import _float32_kernels as K

        return K.weighted_l1_feasible(w, actions, np.float32(self.bound), self._pushing_only)

    def _float32_project(self, w, actions):
        from acgym.constraints import _float32_kernels as K

        weights = K.max_power_weights(w, actions) if self._pushing_only else np.abs(w)
        return K.shrink_weighted_l1(actions, weights, np.float32(self.bound))


class Orthoplex(_WeightedL1):
    """``sum_i |w_i a_i| <= bound`` with ``w = obs[obs_indices]`` (the "O" tasks).

    Args:
        act_dim: action size.
        obs_indices: one observation index per action coordinate (e.g. the joint velocities).
        bound: positive budget ``c``.
    """

    name = "orthoplex"

    def _excess(self, w, actions):
        return abs(w * actions).sum(-1) - self.bound

    def _project_fast(self, w, actions):
        return _dispatch(actions, abs(w), self.bound)

    def _qp_rows(self, w_row):
        # sum_i |w_i a_i| <= c  <=>  (s * w) . a <= c for every sign pattern s
        faces = _faces(self.act_dim, (-1.0, 1.0))
        return 0, faces * w_row, np.full(len(faces), self.bound), None


class MaxPower(_WeightedL1):
    """``sum_i max(w_i a_i, 0) <= bound`` with ``w = obs[obs_indices]`` (the "M" tasks):
    only power delivered in the direction of motion counts.

    Args:
        act_dim: action size.
        obs_indices: one observation index per action coordinate (the joint velocities).
        bound: positive power budget ``c``.
    """

    name = "max_power"
    _pushing_only = True

    def _excess(self, w, actions):
        return B.maximum(w * actions, 0.0).sum(-1) - self.bound

    def _project_fast(self, w, actions):
        pushing = (w * actions) > 0
        w_eff = B.where(pushing, abs(w), B.as_like(0.0, actions))
        return _dispatch(actions, w_eff, self.bound)

    def _qp_rows(self, w_row):
        # sum_i max(w_i a_i, 0) <= c  <=>  sum_{i in S} w_i a_i <= c for every subset S
        faces = _faces(self.act_dim, (0.0, 1.0))[1:]
        return 0, faces * w_row, np.full(len(faces), self.bound), None


def _faces(n: int, values) -> np.ndarray:
    """All ``len(values)**n`` rows over ``values``, ``(k, n)``; the reference QP's facets."""
    if n > 12:
        raise InvalidConstraintError(
            f"the reference QP enumerates 2^n facets; act_dim={n} is too large for it"
        )
    return np.array(list(itertools.product(values, repeat=n)), dtype=np.float64)
