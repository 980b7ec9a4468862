"""Per-coordinate bound: ``|a_i| <= b_i`` (intersected with ``[-1, 1]``)."""

from __future__ import annotations

import numpy as np

from acgym.constraints import _backend as B
from acgym.constraints.base import Constraint
from acgym.errors import InfeasibleConstraintError, InvalidConstraintError


class Box(Constraint):
    """``|a_i| <= bound_i`` for every coordinate; the projection is a clip.

    Args:
        act_dim: action size.
        bound: a positive scalar for every coordinate, or one positive value per coordinate.
            Values above 1 are harmless (the action box caps them).

    Example:
        >>> Box(2, 0.1).project(None, np.array([0.5, -0.05]))
        array([ 0.1 , -0.05])
    """

    name = "box"

    def __init__(self, act_dim: int, bound):
        super().__init__(act_dim)
        bound = np.asarray(bound, dtype=np.float64)
        if bound.ndim == 0:
            bound = np.full(self.act_dim, float(bound))
        if bound.shape != (self.act_dim,):
            raise InvalidConstraintError(
                f"Box: bound must be a scalar or have shape ({self.act_dim},), got {bound.shape}"
            )
        if not np.isfinite(bound).all():
            raise InvalidConstraintError(f"Box: bound must be finite, got {bound.tolist()}")
        if (bound <= 0).any():
            raise InfeasibleConstraintError(
                f"Box: every bound must be > 0 (0 forbids all motion, < 0 is empty), "
                f"got {bound.tolist()}"
            )
        self.bound = bound
        self._limit = np.minimum(bound, 1.0)

    def _params(self):
        uniform = bool(np.all(self.bound == self.bound[0]))
        return {"bound": float(self.bound[0]) if uniform else self.bound.tolist()}

    def _excess(self, w, actions):
        limit = B.as_like(self._limit, actions)
        return B.amax(abs(actions) - limit, axis=-1)

    def _project_fast(self, w, actions):
        limit = B.as_like(self._limit, actions)
        return B.clip(actions, -limit, limit)

    def _qp_rows(self, w_row):
        eye = np.eye(self.act_dim)
        return 0, np.vstack([eye, -eye]), np.concatenate([self._limit, self._limit]), None
