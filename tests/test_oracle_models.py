"""The simulator-as-model classes of ``scripts/oracle_alignment.py`` reproduce the real env."""

import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import acgym  # noqa: F401

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "oracle_alignment.py"


@pytest.fixture(scope="module")
def oracle():
    spec = importlib.util.spec_from_file_location("oracle_alignment", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _compare(env, model, steps=20, seed=0):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        action = rng.uniform(-1, 1, env.action_space.shape)
        predicted = model.step(torch.as_tensor(obs[None], dtype=torch.float32),
                               torch.as_tensor(action[None], dtype=torch.float32))[0]
        obs, _, terminated, truncated, _ = env.step(action)
        np.testing.assert_allclose(predicted.numpy(), obs, atol=1e-4)
        if terminated or truncated:
            break


def test_maze_simulator_model_matches_pointmaze(oracle):
    env = gym.make("ACIL/Maze2d-v0")
    _compare(env, oracle.MazeSimulatorModel(env.unwrapped), steps=40)


def test_hopper_simulator_model_matches_the_env(oracle):
    env = gym.make("ACIL/Hopper-v0")
    _compare(env, oracle.SimulatorModel(env.unwrapped, 10.0))
