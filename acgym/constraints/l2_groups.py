"""Group-wise L2 balls: ``||a_G||^2 <= bound_G`` for each group ``G`` of coordinates.

Exact projection onto one group's ``{x : ||x||^2 <= R, |x_i| <= 1}``. The KKT conditions give
``x = clip(t * y, -1, 1)`` with ``t = 1 / (1 + mu)`` in ``(0, 1]``, and ``t`` the root of the
increasing ``f(t) = sum_i min(t^2 y_i^2, 1) = R``. Between consecutive breakpoints ``1 / |y_i|``,
``f(t) = K + t^2 S`` (``K`` saturated coordinates, ``S`` the sum of the others' ``y_i^2``), so
``t = sqrt((R - K) / S)`` on the interval that brackets ``R``. When ``R <= 1`` the ball lies in
the box and this is plain radial scaling. Groups are independent (the sets are a product), and
coordinates in no group are only clipped to the box.
"""

from __future__ import annotations

import numpy as np

from acgym.constraints import _backend as B
from acgym.constraints import _float32_rows as F32
from acgym.constraints.base import Constraint
from acgym.errors import InfeasibleConstraintError, InvalidConstraintError


def project_ball_box(y, sq_bound: float):
    """Project ``y (N, k)`` onto ``{x : ||x||^2 <= sq_bound, |x_i| <= 1}``; returns ``(N, k)``."""
    a = abs(y)
    sq = a * a
    f1 = B.clip(sq, 0.0, 1.0).sum(-1)
    need = f1 > sq_bound
    one = B.as_like(1.0, a)
    safe_a = B.where(a > 0, a, one)
    tb = B.where(a > 1.0, 1.0 / safe_a, one)  # breakpoints inside (0, 1]; others at 1
    f_tb = B.clip(tb[:, :, None] ** 2 * sq[:, None, :], 0.0, 1.0).sum(-1)  # (N, k)
    lo = B.amax(B.where(f_tb <= sq_bound, tb, B.as_like(0.0, a)), axis=-1)
    saturated = (tb <= lo[:, None]) & (a > 1.0)
    K = saturated.sum(-1)
    K = K.to(a.dtype) if B.is_torch(K) else K.astype(a.dtype)
    S = B.where(saturated, B.as_like(0.0, a), sq).sum(-1)
    safe_S = B.where(S > 0, S, one)
    t = B.sqrt(B.maximum((sq_bound - K) / safe_S, 0.0))
    # t lies at or above the last feasible breakpoint lo; when every nonzero entry saturates
    # there (S = 0, possible only at the rounding edge f(lo) = sq_bound) lo itself is the answer
    t = B.where((S > 0) & (t > lo), t, lo)
    t = B.where(need, B.clip(t, 0.0, 1.0), one)
    return B.clip(t[:, None] * y, -1.0, 1.0)


class L2Groups(Constraint):
    """``||a_G||^2 <= bound_G`` for each group (the W+L2 task: two groups of three).

    Args:
        act_dim: action size.
        groups: disjoint tuples of coordinate indices, e.g. ``((0, 1, 2), (3, 4, 5))``.
        bounds: one positive squared-norm bound per group (the right-hand sides of
            ``a1^2 + a2^2 + a3^2 <= 0.5``); the radii are their square roots.
    """

    name = "l2_groups"

    def __init__(self, act_dim: int, groups, bounds):
        super().__init__(act_dim)
        groups = tuple(tuple(int(i) for i in g) for g in groups)
        bounds = tuple(float(b) for b in np.atleast_1d(bounds))
        if not groups or len(groups) != len(bounds):
            raise InvalidConstraintError(
                f"L2Groups: need one bound per group, got {len(groups)} groups and "
                f"{len(bounds)} bounds"
            )
        flat = [i for g in groups for i in g]
        if any(len(g) == 0 for g in groups) or len(set(flat)) != len(flat):
            raise InvalidConstraintError(f"L2Groups: groups must be non-empty and disjoint, "
                                         f"got {groups}")
        if any(i < 0 or i >= act_dim for i in flat):
            raise InvalidConstraintError(
                f"L2Groups: group indices must lie in [0, {act_dim - 1}], got {groups}"
            )
        if not all(np.isfinite(bounds)):
            raise InvalidConstraintError(f"L2Groups: bounds must be finite, got {bounds}")
        if any(b <= 0 for b in bounds):
            raise InfeasibleConstraintError(
                f"L2Groups: every squared-norm bound must be > 0, got {bounds}"
            )
        self.groups, self.bounds = groups, bounds

    def _params(self):
        return {"groups": [list(g) for g in self.groups], "bounds": list(self.bounds)}

    def _excess(self, w, actions):
        parts = [(actions[:, list(g)] ** 2).sum(-1) - b for g, b in zip(self.groups, self.bounds)]
        out = parts[0]
        for p in parts[1:]:
            out = B.where(p > out, p, out)
        return out

    def _project_fast(self, w, actions):
        if not B.is_torch(actions):
            from acgym.constraints._kernels import ball_box_rows

            y = np.ascontiguousarray(actions, dtype=np.float64)
            out = np.clip(y, -1.0, 1.0)
            for g, b in zip(self.groups, self.bounds):
                ball_box_rows(y, np.asarray(g, dtype=np.int64), b, out)
            return out
        out = B.clip(actions, -1.0, 1.0)
        out = out.clone() if B.is_torch(out) else out.copy()
        for g, b in zip(self.groups, self.bounds):
            out[:, list(g)] = project_ball_box(actions[:, list(g)], b)
        return out

    @property
    def float32_rows(self) -> F32.RowKernels:
        return F32.RowKernels(self._float32_feasible, self._float32_project)

    def _float32_groups(self):
        """The groups as the kernels take them: flat columns, group starts, float32 bounds."""
        cols = np.array([i for g in self.groups for i in g], dtype=np.int64)
        starts = np.cumsum([0] + [len(g) for g in self.groups]).astype(np.int64)
        return cols, starts, np.array(self.bounds, dtype=np.float32)

    def _float32_feasible(self, w, actions):
        from acgym.constraints import _float32_kernels as K

        return K.l2_groups_feasible(actions, *self._float32_groups())

    def _float32_project(self, w, actions):
        from acgym.constraints import _float32_kernels as K

        out = np.clip(actions, np.float32(-1.0), np.float32(1.0))
        cols, starts, bounds = self._float32_groups()
        for g in range(len(bounds)):
            group = cols[starts[g]:starts[g + 1]]
            q, lo, s_pos, need = K.ball_box_radius(actions, group, bounds[g])
            root = F32.to_tensor(q).sqrt().numpy()  # torch's own float32 square root
            K.ball_box_apply(actions, group, root, lo, s_pos, need, out)
        return out

    def _qp_rows(self, w_row):
        raise NotImplementedError  # not polyhedral: see acgym.constraints.qp.project_qp
