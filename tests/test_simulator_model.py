"""surrogate.models.simulator: the simulator-as-model classes reproduce the real env."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import acgym  # noqa: F401


@pytest.fixture(scope="module")
def oracle():
    from surrogate.models import simulator

    return simulator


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


def test_policy_rollout_candidates_are_feasible_model_rollouts(oracle):
    """``--candidate-bc``'s proposal: the policy rolled out through the simulator model, each
    action projected at the state it is applied at, shaped ``(1, H, A)``."""
    env = gym.make("ACIL/Hopper-HM-v0")
    obs, _ = env.reset(seed=0)
    model = oracle.SimulatorModel(env.unwrapped, 10.0)
    constraint = env.get_wrapper_attr("constraint")

    class Greedy:  # full torque along every joint's velocity: the most power there is
        def predict(self, o, deterministic=True):
            return np.where(o[:, 8:11] >= 0, 1.0, -1.0).astype(np.float32), None

    propose = oracle.policy_rollout_candidates(Greedy(), model, constraint, horizon=25)
    plan = propose(obs, 0)
    assert plan.shape == (1, 25, 3)
    assert (plan < 1 - 1e-3).any()  # the projection had work to do
    s = torch.as_tensor(obs, dtype=torch.float32)[None]
    for h in range(25):
        a = plan[0, h][None]
        assert constraint.is_feasible(s.double().numpy(), a.double().numpy(), atol=1e-5).all()
        s = model.step(s, a)
