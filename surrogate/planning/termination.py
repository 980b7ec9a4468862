"""Termination functions of the base envs, evaluated on predicted observations (as mbrl-lib's
``termination_fns``), for the planner's optional termination penalty.

A function maps observations ``(..., obs_dim)`` to a bool tensor ``(...)`` that is ``True`` where
the env would end the episode. Only envs that terminate have one: Hopper (unhealthy), not
HalfCheetah, Maze2d (ends at the goal, which is not a failure) or Wipe.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

TerminationFn = Callable[[torch.Tensor], torch.Tensor]

#: gymnasium Hopper-v5's default healthy ranges (``terminate_when_unhealthy=True``)
HOPPER_HEALTHY_Z = 0.7
HOPPER_HEALTHY_ANGLE = 0.2
HOPPER_HEALTHY_STATE = 100.0


def hopper_unhealthy(obs: torch.Tensor) -> torch.Tensor:
    """Hopper-v5's termination: torso height ``obs[0] <= 0.7``, torso angle ``|obs[1]| >= 0.2``,
    or any of ``obs[1:]`` outside ``(-100, 100)``."""
    z, angle = obs[..., 0], obs[..., 1]
    healthy = ((z > HOPPER_HEALTHY_Z) & (angle.abs() < HOPPER_HEALTHY_ANGLE)
               & (obs[..., 1:].abs() < HOPPER_HEALTHY_STATE).all(-1))
    return ~healthy


TERMINATION_FNS: dict[str, TerminationFn] = {"ACIL/Hopper-v0": hopper_unhealthy}


def termination_fn(base_id: str) -> TerminationFn | None:
    """The termination function of an ACIL base env id, or ``None`` if it never fails."""
    return TERMINATION_FNS.get(base_id)
