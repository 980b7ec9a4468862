"""The constraint interface shared by every family.

A constraint is a set ``C(s)`` of feasible actions that may depend on the observation ``s`` on
which the action is chosen, always intersected with the action box ``[-1, 1]^n``. Every method
is batched: observations ``(..., obs_dim)`` and actions ``(..., act_dim)`` with leading shapes
that broadcast (a single observation may serve many actions), as numpy arrays or torch tensors.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from acgym.constraints import _backend as B
from acgym.constraints import _float32_rows as F32
from acgym.errors import InvalidActionError, InvalidConstraintError


class Constraint(ABC):
    """A state-dependent action set ``C(s) ∩ [-1, 1]^n``.

    Subclasses implement ``_excess`` (how far an action is outside the family's own set, ignoring
    the box), ``_project_fast`` (exact Euclidean projection onto the intersection) and
    ``_qp_rows`` (a polyhedral description for the reference QP), on flat batches.

    Attributes:
        act_dim: size of the action vector.
        obs_indices: observation entries the constraint reads (empty when it reads none).
        name: short family name used in ``to_dict`` (``"box"``, ``"orthoplex"``, ...).
    """

    name: str = "constraint"

    def __init__(self, act_dim: int, obs_indices: tuple[int, ...] = ()):
        if not isinstance(act_dim, (int, np.integer)) or act_dim < 1:
            raise InvalidConstraintError(
                f"{type(self).__name__}: act_dim must be a positive int, got {act_dim!r}"
            )
        self.act_dim = int(act_dim)
        self.obs_indices = tuple(int(i) for i in obs_indices)
        if any(i < 0 for i in self.obs_indices):
            raise InvalidConstraintError(
                f"{type(self).__name__}: observation indices must be >= 0, got {obs_indices}"
            )

    # ------------------------------------------------------------------ public API
    @property
    def needs_obs(self) -> bool:
        """Whether the feasible set depends on the observation."""
        return bool(self.obs_indices)

    def is_feasible(self, obs, actions, atol: float = 1e-6, validate: bool = True):
        """Whether each action lies in ``C(s)`` up to ``atol``.

        Args:
            obs: ``(..., obs_dim)`` observations, or ``None`` when the constraint reads none.
            actions: ``(..., act_dim)`` actions.
            atol: slack allowed on every inequality.

        Returns:
            ``(...,)`` boolean array (or tensor).
        """
        return self.violation(obs, actions, validate=validate) <= atol

    def violation(self, obs, actions, validate: bool = True):
        """Largest amount by which any inequality of ``C(s)`` (box included) is exceeded.

        Returns:
            ``(...,)`` non-negative array; 0 exactly when the action is feasible.
        """
        obs, actions, lead = self._prepare(obs, actions, validate)
        return self.violation_rows(obs, actions).reshape(lead)

    def project(self, obs, actions, method: str = "fast", validate: bool = True):
        """Euclidean projection of each action onto ``C(s)``.

        Args:
            obs: ``(..., obs_dim)`` observations (or ``None`` when not needed).
            actions: ``(..., act_dim)`` actions, any real values.
            method: ``"fast"`` (exact closed form / vectorised 1-D search, numpy or torch) or
                ``"qp"`` (reference: one proxsuite QP per sample through qpsolvers, numpy only).
            validate: check shapes and finiteness (the planner's hot path may switch it off).

        Returns:
            ``(..., act_dim)`` projected actions, same type, dtype and device as ``actions``.
            A feasible action comes back unchanged.
        """
        obs, flat, lead = self._prepare(obs, actions, validate)
        if method == "fast":
            out = self._project_fast(obs, flat)
        elif method == "qp":
            from acgym.constraints.qp import project_qp

            if B.is_torch(flat):
                raise InvalidActionError("method='qp' works on numpy arrays, got a torch tensor")
            out = project_qp(self, obs, flat)
        else:
            raise InvalidActionError(f"unknown projection method {method!r}; use 'fast' or 'qp'")
        return out.reshape(*lead, self.act_dim)

    # ------------------------------------------------------------------ unchecked hot path
    def gather(self, obs):
        """The observation entries the constraint reads, for :meth:`feasible_rows` and
        :meth:`project_rows`: ``obs (N, obs_dim) -> (N, len(obs_indices))``, or ``None`` when the
        constraint reads none. Gather once and reuse it for every check and projection at the
        same states (a planner's redraw rounds)."""
        if not self.needs_obs:
            return None
        return B.to_float(obs[..., list(self.obs_indices)]).reshape(-1, len(self.obs_indices))

    def feasible_rows(self, params, actions):
        """``is_feasible(obs, actions, atol=0.0, validate=False)`` on flat rows, without the
        input handling: ``params`` from :meth:`gather` (rows matching ``actions``) and
        ``actions (N, act_dim)`` of one floating kind. Returns ``(N,)`` booleans; the answer
        of each row depends on that row only, so a subset may be re-checked alone. A NaN
        action or parameter is infeasible. For planners' inner loops; anything else should
        call :meth:`is_feasible`."""
        rows = self.as_float32_rows(params, actions)
        if rows is not None:
            return F32.to_tensor(self.float32_rows.feasible(*rows))
        inside = B.amax(abs(actions), axis=-1) <= 1.0
        return inside & (self._excess(params, actions) <= 0.0)

    def violation_rows(self, params, actions):
        """:meth:`violation` on flat rows, without the input handling: ``params`` from
        :meth:`gather`, ``actions (N, act_dim)``; returns ``(N,)``."""
        box_excess = B.maximum(B.amax(abs(actions), axis=-1) - 1.0, 0.0)
        own = B.maximum(self._excess(params, actions), 0.0)
        return B.where(own > box_excess, own, box_excess)

    def project_rows(self, params, actions):
        """:meth:`project` (``method="fast"``, unvalidated) on flat rows: ``params`` from
        :meth:`gather`, ``actions (N, act_dim)``; returns ``(N, act_dim)``."""
        rows = self.as_float32_rows(params, actions)
        if rows is not None:
            return F32.to_tensor(self.float32_rows.project(*rows))
        return self._project_fast(params, actions)

    @property
    def float32_rows(self) -> F32.RowKernels | None:
        """The check and projection as numba kernels on float32 numpy rows that give the bits
        of the torch forms (:mod:`acgym.constraints._float32_rows`), or None when the family
        has none. :meth:`feasible_rows` and :meth:`project_rows` use them for CPU float32
        tensors of rows up to 7 long; a planner may call them on numpy rows directly."""
        return None

    def as_float32_rows(self, params, actions):
        """``(params, actions)`` as float32 numpy rows when :attr:`float32_rows` serves this
        call (CPU float32 tensors of short, finite rows), else None."""
        if self.float32_rows is None or not F32.use_kernels(params, actions):
            return None
        a = F32.as_rows(actions)
        w = None if params is None else F32.as_rows(params)
        if not F32.rows_finite(a) or (w is not None and not F32.rows_finite(w)):
            return None
        return w, a

    @classmethod
    def from_projection(cls, project_fn, is_feasible_fn, *, act_dim: int,
                        obs_dim: int | None = None, name: str = "callable",
                        violation_fn=None) -> Constraint:
        """A constraint from the user's own projection, for sets that are not polyhedral.

        Args:
            project_fn: ``project_fn(obs, actions) -> (N, act_dim)``: the Euclidean projection
                of ``actions (N, act_dim)`` onto the set at ``obs (N, obs_dim)`` (``None``
                without ``obs_dim``); the set must lie inside ``[-1, 1]^n``.
            is_feasible_fn: ``is_feasible_fn(obs, actions) -> (N,)`` booleans.
            act_dim: action size.
            obs_dim: observation size when the set depends on it, else ``None``.
            name: short name for ``to_dict`` and ``repr``.
            violation_fn: optional ``(obs, actions) -> (N,)`` excess; by default the distance to
                ``project_fn``'s answer where ``is_feasible_fn`` says no.

        Returns:
            A :class:`~acgym.constraints.callable.CallableConstraint` that uses the callables
            as they are.
        """
        from acgym.constraints.callable import CallableConstraint

        return CallableConstraint(project_fn, is_feasible_fn, act_dim, obs_dim=obs_dim,
                                  name=name, violation_fn=violation_fn)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable description (stored in dataset metadata); inverse of
        ``acgym.constraints.from_dict``."""
        return {"type": self.name, "act_dim": self.act_dim, **self._params()}

    def __eq__(self, other) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(repr(self))

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self._params().items())
        return f"{type(self).__name__}(act_dim={self.act_dim}, {params})"

    # ------------------------------------------------------------------ for subclasses
    @abstractmethod
    def _params(self) -> dict[str, Any]:
        """Constructor parameters other than ``act_dim``, JSON-serialisable."""

    @abstractmethod
    def _excess(self, obs, actions):
        """``(N,)`` amount by which the family's own inequality is exceeded (may be negative)."""

    @abstractmethod
    def _project_fast(self, obs, actions):
        """``(N, act_dim)`` exact projection of flat ``actions (N, act_dim)``."""

    @abstractmethod
    def _qp_rows(self, obs_row: np.ndarray | None):
        """Polyhedral description at one observation for the reference QP.

        Returns ``(n_aux, G, h, aux_ub)``: the problem's variables are
        ``z = [a (act_dim), t (n_aux)]`` with ``G z <= h`` plus ``-1 <= a <= 1`` and
        ``0 <= t <= aux_ub`` (finite valid bounds on the auxiliary variables).
        """

    # ------------------------------------------------------------------ validation
    def _prepare(self, obs, actions, validate: bool):
        """Check inputs and flatten to ``obs (N, obs_dim) | None`` and ``actions (N, act_dim)``."""
        cls = type(self).__name__
        if not B.is_torch(actions):
            actions = np.asarray(actions)
        if validate:
            if actions.ndim == 0 or actions.shape[-1] != self.act_dim:
                raise InvalidActionError(
                    f"{cls} expects actions of shape (..., {self.act_dim}), "
                    f"got shape {tuple(actions.shape)}"
                )
            if not B.isfinite_all(actions):
                raise InvalidActionError(
                    f"{cls} got a non-finite action (NaN or inf): {_preview(actions)}; "
                    "check the policy output"
                )
        actions = B.to_float(actions)
        lead = tuple(actions.shape[:-1])
        if not self.needs_obs:
            return None, actions.reshape(-1, self.act_dim), lead
        if obs is None:
            raise InvalidActionError(f"{cls} reads observation entries {self.obs_indices}: "
                                     "pass the observation on which the action was chosen")
        if not B.is_torch(obs):
            obs = np.asarray(obs)
            if B.is_torch(actions):
                import torch

                obs = torch.as_tensor(obs, dtype=actions.dtype, device=actions.device)
        elif not B.is_torch(actions):
            obs = obs.detach().cpu().numpy()
        if validate:
            need = max(self.obs_indices) + 1
            if obs.ndim == 0 or obs.shape[-1] < need:
                raise InvalidActionError(
                    f"{cls} reads observation index {need - 1}, got observations of shape "
                    f"{tuple(obs.shape)}"
                )
            if not B.isfinite_all(obs):
                raise InvalidActionError(f"{cls} got a non-finite observation: {_preview(obs)}")
        obs_lead = tuple(obs.shape[:-1])
        try:
            full = tuple(np.broadcast_shapes(obs_lead, lead))
        except ValueError:
            raise InvalidActionError(
                f"{cls}: observations of shape {tuple(obs.shape)} do not broadcast with actions "
                f"of shape {tuple(actions.shape)}"
            ) from None
        if full != lead:
            actions = actions.expand(*full, self.act_dim) if B.is_torch(actions) else \
                np.broadcast_to(actions, (*full, self.act_dim))
            lead = full
        weights = obs[..., list(self.obs_indices)]
        weights = weights.expand(*full, len(self.obs_indices)) if B.is_torch(weights) else \
            np.broadcast_to(weights, (*full, len(self.obs_indices)))
        return (B.to_float(weights).reshape(-1, len(self.obs_indices)),
                actions.reshape(-1, self.act_dim), lead)


def _preview(x) -> str:
    arr = x.detach().cpu().numpy() if B.is_torch(x) else np.asarray(x)
    flat = arr.reshape(-1)
    bad = np.flatnonzero(~np.isfinite(flat))
    where_bad = f" (first bad entry at flat index {bad[0]})" if bad.size else ""
    return f"array of shape {arr.shape}{where_bad}"
