"""Shared fixtures: observations from real rollouts of the base environments, and the
project's scripts (``scripts/NAME.py``) imported as modules."""

from __future__ import annotations

import functools
import importlib.util
from pathlib import Path

import pytest

import acgym  # noqa: F401  (registers the tasks)
from acgym.rollouts import random_rollout_observations


@pytest.fixture(scope="session")
def rollout_obs():
    """``rollout_obs(base_id) -> (10000, obs_dim)`` observations, computed once per session."""
    return functools.lru_cache(maxsize=None)(random_rollout_observations)


SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _load_script(name: str):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def load_script():
    """``load_script(NAME)``: ``scripts/NAME.py`` imported as a module (the scripts are not a
    package)."""
    return _load_script
