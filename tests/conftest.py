"""Shared fixtures: observations from real rollouts of the base environments."""

from __future__ import annotations

import functools

import pytest

import acgym  # noqa: F401  (registers the tasks)
from acgym.rollouts import random_rollout_observations


@pytest.fixture(scope="session")
def rollout_obs():
    """``rollout_obs(base_id) -> (10000, obs_dim)`` observations, computed once per session."""
    return functools.lru_cache(maxsize=None)(random_rollout_observations)
