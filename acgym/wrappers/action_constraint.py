"""``ActionConstraintWrapper``: no infeasible action ever reaches the simulator."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from acgym.constraints import Constraint
from acgym.errors import ConstraintViolationError, InvalidActionError
from acgym.validation import as_action

#: slack on the feasibility test before an action counts as infeasible (float32 policy outputs)
FEASIBILITY_TOL = 1e-8


class ActionConstraintWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Enforce a state-dependent action constraint on a Box-action environment.

    Each action is judged against the observation on which it was chosen (the one returned by
    the previous ``reset``/``step``). In ``mode="project"`` an infeasible action is replaced by
    its exact Euclidean projection onto ``C(s)``; in ``mode="raise"`` it raises
    :class:`~acgym.errors.ConstraintViolationError` and the simulator is not stepped.

    ``info["acgym"]`` on every step holds ``raw_action``, ``applied_action``, ``projected``
    (bool) and ``projection_distance`` (Euclidean); at the end of an episode (terminated or
    truncated) it also holds ``episode_projections``, ``episode_steps`` and
    ``episode_projection_rate``. The action space stays the base env's finite Box, as SB3
    requires; the constraint is ``env.get_wrapper_attr("constraint")``. Whether ``reset``
    accepts ``options={"initial_state": obs0}`` for this base env is
    ``env.get_wrapper_attr("supports_initial_state")`` (True for Maze2d, Hopper and
    HalfCheetah; False for Wipe, which is reset by seed).

    Args:
        env: environment with a ``Box`` action space of shape ``(constraint.act_dim,)``.
        constraint: the feasible set.
        mode: ``"project"`` or ``"raise"``.
        obs_fn: maps the env's observation to the vector the constraint reads (default:
            the observation itself, which must then be a flat array).

    Example:
        >>> import gymnasium as gym
        >>> from acgym.constraints import Box
        >>> env = ActionConstraintWrapper(gym.make("Hopper-v5"), Box(3, 0.9))  # doctest: +SKIP
    """

    def __init__(self, env: gym.Env, constraint: Constraint, mode: str = "project",
                 obs_fn=None):
        gym.utils.RecordConstructorArgs.__init__(self, constraint=constraint, mode=mode)
        gym.Wrapper.__init__(self, env)
        if not isinstance(constraint, Constraint):
            raise TypeError(f"ActionConstraintWrapper needs an acgym Constraint, got "
                            f"{type(constraint).__name__}")
        space = env.action_space
        if not isinstance(space, gym.spaces.Box) or space.shape != (constraint.act_dim,):
            raise InvalidActionError(
                f"ActionConstraintWrapper needs a Box action space of shape "
                f"({constraint.act_dim},) for {constraint!r}, got {space}"
            )
        if mode not in ("project", "raise"):
            raise ValueError(f"ActionConstraintWrapper: mode must be 'project' or 'raise', "
                             f"got {mode!r}")
        self.constraint = constraint
        self.mode = mode
        # the constraint's unchecked row path gives the same bits where its checked methods
        # only add input handling (not PolyhedralConstraint, whose project names empty sets)
        self._rows = (type(constraint).violation is Constraint.violation
                      and type(constraint).project is Constraint.project)
        self._obs_needed = max(constraint.obs_indices) + 1 if constraint.needs_obs else 0
        self._obs_fn = obs_fn or (lambda obs: obs)
        self._last_obs: np.ndarray | None = None
        self._episode_projections = 0
        self._episode_steps = 0

    @property
    def supports_initial_state(self) -> bool:
        """Whether ``reset(options={"initial_state": obs0})`` can start the base env at
        ``obs0`` (:func:`acgym.envs.state.supports_initial_state`); when False, such a reset
        raises ``ACILError`` before anything is reset."""
        from acgym.envs.state import supports_initial_state

        return supports_initial_state(self.env)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset; ``options={"initial_state": obs0}`` starts the episode at ``obs0`` (see
        :func:`acgym.envs.state.reset_to_observation`) where :attr:`supports_initial_state`
        is True."""
        if options and "initial_state" in options:
            from acgym.envs.state import reset_to_observation

            obs, info = reset_to_observation(self.env, options["initial_state"], seed, options)
        else:
            obs, info = self.env.reset(seed=seed, options=options)
        self._last_obs = np.asarray(self._obs_fn(obs), dtype=np.float64)
        self._episode_projections = 0
        self._episode_steps = 0
        return obs, info

    def feasible_action(self, action) -> tuple[np.ndarray, bool, float]:
        """The action that would be applied now: ``(applied (act_dim,), projected, distance)``.

        Raises:
            InvalidActionError: wrong shape or non-finite values.
            ConstraintViolationError: infeasible and ``mode="raise"``.
        """
        if self._last_obs is None:
            raise gym.error.ResetNeeded("ActionConstraintWrapper: call reset() before step()")
        raw = as_action(action, self.constraint.act_dim, "ActionConstraintWrapper")
        params = self._row_params()
        if params is not False and self.mode == "project":
            row = raw[None]
            if self.constraint.violation_rows(params, row)[0] <= FEASIBILITY_TOL:
                return raw, False, 0.0
            applied = self.constraint.project_rows(params, row)[0]
            return applied, True, float(np.linalg.norm(applied - raw))
        obs = self._last_obs if self.constraint.needs_obs else None
        if self.constraint.violation(obs, raw) <= FEASIBILITY_TOL:
            return raw, False, 0.0
        if self.mode == "raise":
            amount = float(self.constraint.violation(obs, raw))
            where = ""
            if self.constraint.needs_obs:
                read = self._last_obs[list(self.constraint.obs_indices)]
                where = f" at observation entries {self.constraint.obs_indices} = {read}"
            raise ConstraintViolationError(
                f"action {raw} violates {self.constraint!r} by {amount:.3g}{where}; "
                "use mode='project' to project it instead"
            )
        applied = self.constraint.project(obs, raw)
        return applied, True, float(np.linalg.norm(applied - raw))

    def _row_params(self):
        """The constraint's row parameters at the current observation (None when it reads
        none), or False where the checked methods must run: a constraint without the row
        path, or an observation they would refuse (too short, not finite)."""
        if not self._rows:
            return False
        if not self._obs_needed:
            return None
        obs = self._last_obs
        if obs.ndim != 1 or obs.shape[0] < self._obs_needed:
            return False
        params = self.constraint.gather(obs[None])
        return params if np.isfinite(params).all() else False

    def step(self, action):
        applied, projected, distance = self.feasible_action(action)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        self._last_obs = np.asarray(self._obs_fn(obs), dtype=np.float64)
        self._episode_steps += 1
        self._episode_projections += int(projected)
        record = {
            "raw_action": np.asarray(action, dtype=np.float64),
            "applied_action": applied,
            "projected": projected,
            "projection_distance": distance,
        }
        if terminated or truncated:
            record["episode_projections"] = self._episode_projections
            record["episode_steps"] = self._episode_steps
            record["episode_projection_rate"] = self._episode_projections / self._episode_steps
        info = dict(info)
        info["acgym"] = record
        return obs, reward, terminated, truncated, info
