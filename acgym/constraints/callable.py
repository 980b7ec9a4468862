"""A constraint given by the user's own projection and feasibility test, for sets that are not
polyhedral (a second-order cone, a learned set): ``Constraint.from_projection``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from acgym.constraints import _backend as B
from acgym.constraints.base import Constraint
from acgym.errors import InvalidConstraintError


class CallableConstraint(Constraint):
    """``C(s)`` known only through a projection and a membership test, used as they are.

    Args:
        project_fn: ``project_fn(obs, actions) -> (N, act_dim)``, the Euclidean projection of
            ``actions (N, act_dim)`` onto ``C(s)``, a set inside the box ``[-1, 1]^n``; ``obs``
            is ``(N, obs_dim)`` (``None`` without ``obs_dim``). Called on numpy arrays or torch
            tensors, whichever the constraint was called with; the result is converted back.
        is_feasible_fn: ``is_feasible_fn(obs, actions) -> (N,)`` booleans, whether each action
            lies in ``C(s)`` (the box is checked separately).
        act_dim: action size.
        obs_dim: observation size when the set depends on the observation (its first
            ``obs_dim`` entries are passed), ``None`` when it does not.
        name: short name used in ``to_dict`` and ``repr``.
        violation_fn: optional ``violation_fn(obs, actions) -> (N,)`` amounts by which the
            actions are outside ``C(s)``; by default the distance to ``project_fn``'s answer
            where ``is_feasible_fn`` says no, and 0 where it says yes.

    Nothing is added to the callables: ``project`` returns ``project_fn``'s answer (shape and
    finiteness checked), ``is_feasible`` is ``is_feasible_fn`` and the box, and there is no
    reference QP (``method="qp"`` raises).

    Example:
        >>> def disc(obs, a):  # ||a|| <= 0.5, a set inside the box
        ...     norm = np.linalg.norm(a, axis=-1, keepdims=True)
        ...     return a * np.minimum(1.0, 0.5 / np.maximum(norm, 1e-12))
        >>> c = Constraint.from_projection(
        ...     disc, lambda obs, a: np.linalg.norm(a, axis=-1) <= 0.5 + 1e-9, act_dim=2,
        ...     name="disc")
        >>> c.project(None, np.array([3.0, 4.0]))
        array([0.3, 0.4])
    """

    def __init__(self, project_fn: Callable, is_feasible_fn: Callable, act_dim: int,
                 obs_dim: int | None = None, name: str = "callable",
                 violation_fn: Callable | None = None):
        for label, fn in (("project_fn", project_fn), ("is_feasible_fn", is_feasible_fn)):
            if not callable(fn):
                raise InvalidConstraintError(
                    f"from_projection: {label} must be a callable (obs, actions) -> ..., got "
                    f"{type(fn).__name__}"
                )
        if violation_fn is not None and not callable(violation_fn):
            raise InvalidConstraintError(f"from_projection: violation_fn must be a callable "
                                         f"or None, got {type(violation_fn).__name__}")
        if obs_dim is not None and (not isinstance(obs_dim, (int, np.integer)) or obs_dim < 1):
            raise InvalidConstraintError(f"from_projection: obs_dim must be a positive int or "
                                         f"None, got {obs_dim!r}")
        if not isinstance(name, str) or not name:
            raise InvalidConstraintError(f"from_projection: name must be a non-empty str, "
                                         f"got {name!r}")
        super().__init__(act_dim, tuple(range(int(obs_dim))) if obs_dim else ())
        self.project_fn, self.is_feasible_fn, self.violation_fn = \
            project_fn, is_feasible_fn, violation_fn
        self.obs_dim = None if obs_dim is None else int(obs_dim)
        self.name = name

    def is_feasible(self, obs, actions, atol: float = 1e-6, validate: bool = True):
        """``is_feasible_fn``'s answer, and each action inside the box up to ``atol``.

        Returns:
            ``(...,)`` boolean array (or tensor).
        """
        w, flat, lead = self._prepare(obs, actions, validate)
        inside = B.amax(abs(flat), axis=-1) <= 1.0 + atol
        own = self._call(self.is_feasible_fn, "is_feasible_fn", w, flat, (len(flat),))
        own = own.to(device=flat.device).bool() if B.is_torch(own) else own.astype(bool)
        return (own & inside).reshape(lead)

    def feasible_rows(self, params, actions):
        """``is_feasible_fn``'s answer and the box, unvalidated, on flat rows ``(N,)``."""
        inside = B.amax(abs(actions), axis=-1) <= 1.0
        own = self._call(self.is_feasible_fn, "is_feasible_fn", params, actions,
                         (len(actions),))
        own = own.to(device=actions.device).bool() if B.is_torch(own) else own.astype(bool)
        return own & inside

    def _params(self):
        return {"obs_dim": self.obs_dim, "project_fn": "<callable>"}

    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        return (self.project_fn is other.project_fn
                and self.is_feasible_fn is other.is_feasible_fn
                and self.violation_fn is other.violation_fn
                and self.to_dict() == other.to_dict())

    __hash__ = Constraint.__hash__

    def _excess(self, w, actions):
        if self.violation_fn is not None:
            return self._call(self.violation_fn, "violation_fn", w, actions, (len(actions),))
        own = self._call(self.is_feasible_fn, "is_feasible_fn", w, actions, (len(actions),))
        own = own.bool() if B.is_torch(own) else own.astype(bool)
        gap = self._project_fast(w, actions) - actions
        dist = B.sqrt((gap * gap).sum(-1))
        return B.where(own, B.as_like(0.0, dist), dist)

    def _project_fast(self, w, actions):
        out = self._call(self.project_fn, "project_fn", w, actions, tuple(actions.shape))
        if not B.isfinite_all(out):
            raise InvalidConstraintError(f"{self.name}: project_fn returned a NaN or inf; "
                                         "it must return finite actions")
        return out.to(actions.dtype) if B.is_torch(out) else out

    def _call(self, fn, label: str, w, actions, shape):
        """``fn(obs, actions)`` converted to ``actions``' kind and checked to have ``shape``."""
        out = fn(w, actions)
        if B.is_torch(actions):
            import torch

            out = torch.as_tensor(out, device=actions.device)
        else:
            out = out.detach().cpu().numpy() if B.is_torch(out) else np.asarray(out)
        if tuple(out.shape) != tuple(shape):
            raise InvalidConstraintError(
                f"{self.name}: {label} must return shape {shape} for actions of shape "
                f"{tuple(actions.shape)}, got {tuple(out.shape)}; it is called on a flat batch"
            )
        return out

    def _qp_rows(self, w_row):
        raise InvalidConstraintError(
            f"{self.name}: a constraint from a projection callable has no reference QP; use "
            "method='fast'"
        )
