"""A user's own polyhedral constraint ``G(s) a <= h(s)``, projected by the reference QP."""

from __future__ import annotations

import numpy as np

from acgym.constraints.base import Constraint
from acgym.errors import InvalidConstraintError


class Polyhedral(Constraint):
    """``G a <= h`` (intersected with the action box), constant or a function of the state.

    Args:
        act_dim: action size.
        G: ``(m, act_dim)`` matrix, or a callable ``obs (obs_dim,) -> (m, act_dim)``.
        h: ``(m,)`` vector, or a callable ``obs (obs_dim,) -> (m,)``.
        obs_dim: required when ``G`` or ``h`` is a callable (the whole observation is passed).

    Projection uses one QP per sample (``method="fast"`` falls back to it): fine for evaluation
    and for wrapping an env, too slow for a planner's inner loop.
    """

    name = "polyhedral"

    def __init__(self, act_dim: int, G, h, obs_dim: int | None = None):
        dynamic = callable(G) or callable(h)
        if dynamic and obs_dim is None:
            raise InvalidConstraintError("Polyhedral: pass obs_dim when G or h is a callable")
        super().__init__(act_dim, tuple(range(obs_dim)) if dynamic else ())
        self._G = G if callable(G) else np.atleast_2d(np.asarray(G, dtype=np.float64))
        self._h = h if callable(h) else np.atleast_1d(np.asarray(h, dtype=np.float64))
        if not dynamic:
            if self._G.shape[1] != act_dim or self._G.shape[0] != self._h.shape[0]:
                raise InvalidConstraintError(
                    f"Polyhedral: G must be (m, {act_dim}) and h (m,), got {self._G.shape} "
                    f"and {self._h.shape}"
                )
            self._check_nonempty(self._G, self._h)

    @staticmethod
    def _check_nonempty(G, h):
        import scipy.optimize

        n = G.shape[1]
        res = scipy.optimize.linprog(np.zeros(n), A_ub=G, b_ub=h, bounds=[(-1, 1)] * n)
        if res.status == 2:
            from acgym.errors import InfeasibleConstraintError

            raise InfeasibleConstraintError("Polyhedral: G a <= h has no solution in [-1, 1]^n")

    def _matrices(self, obs_row):
        G = self._G(obs_row) if callable(self._G) else self._G
        h = self._h(obs_row) if callable(self._h) else self._h
        return np.atleast_2d(np.asarray(G, float)), np.atleast_1d(np.asarray(h, float))

    def _params(self):
        if callable(self._G) or callable(self._h):
            return {"G": "<callable>", "h": "<callable>"}
        return {"G": self._G.tolist(), "h": self._h.tolist()}

    def _excess(self, w, actions):
        actions = np.asarray(actions)
        rows = [w[i] if w is not None else None for i in range(len(actions))]
        return np.array([np.max(G @ a - h) for a, (G, h) in
                         zip(actions, (self._matrices(r) for r in rows))])

    def _project_fast(self, w, actions):
        from acgym.constraints.qp import project_qp

        return project_qp(self, w, np.asarray(actions))

    def _qp_rows(self, w_row):
        return (0, *self._matrices(w_row), None)
