"""Registered ids: gym.make, env checker, feasibility of executed actions, SB3 smoke runs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import acgym
from acgym.errors import UnknownTaskError

ROBOSUITE_IDS = {"ACIL/Wipe-v0", "ACIL/Wipe-WB-v0", "ACIL/Wipe-WL2-v0"}
ALL_IDS = sorted(acgym.TASKS) + sorted(acgym.BASE_ENVS)


def _param(env_id):
    marks = [pytest.mark.robosuite] if env_id in ROBOSUITE_IDS else []
    return pytest.param(env_id, marks=marks, id=env_id)


def test_twelve_ids_registered():
    assert len(acgym.TASKS) == 8 and len(acgym.BASE_ENVS) == 4
    for env_id in ALL_IDS:
        assert env_id in gym.registry


@pytest.mark.parametrize("env_id", [_param(i) for i in ALL_IDS])
def test_env_checker(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped if env_id in ROBOSUITE_IDS else env, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", [_param(i) for i in sorted(acgym.TASKS)])
def test_executed_actions_are_feasible(env_id):
    env = gym.make(env_id)
    constraint = env.get_wrapper_attr("constraint")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        next_obs, _, terminated, truncated, info = env.step(action)
        applied = info["acgym"]["applied_action"]
        assert constraint.is_feasible(obs, applied, atol=1e-8)
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()


def test_bound_keyword_and_labels():
    env = gym.make("ACIL/Maze2d-MB-v0", bound=0.07)
    assert env.get_wrapper_attr("constraint").bound.tolist() == [0.07, 0.07]
    assert acgym.get_task("H+M").id == "ACIL/Hopper-HM-v0"
    assert acgym.get_task("W+L").id == "ACIL/Wipe-WL2-v0"
    with pytest.raises(UnknownTaskError, match="known ids"):
        acgym.get_task("H+X")
    with pytest.raises(acgym.errors.InfeasibleConstraintError):
        gym.make("ACIL/Hopper-HB-v0", bound=-1.0)


@pytest.mark.parametrize("env_id", [_param(i) for i in sorted(acgym.TASKS)])
def test_sb3_trains_a_few_hundred_steps(env_id):
    from stable_baselines3 import PPO

    env = gym.make(env_id, **({"horizon": 50} if env_id in ROBOSUITE_IDS else {}))
    model = PPO("MlpPolicy", env, n_steps=128, batch_size=64, n_epochs=1,
                policy_kwargs={"net_arch": [16]}, device="cpu", seed=0)
    model.learn(256)
    assert model.num_timesteps >= 256
    env.close()


@pytest.mark.parametrize(("task", "metric"), [
    ("M+B", "success"), ("ACIL/Maze2d-MO-v0", "success"), ("ACIL/Maze2d-v0", "success"),
    ("H+M", "return"), ("HC+O", "return"), ("W+B", "return"), ("W+L", "return"),
    ("ACIL/Wipe-v0", "return"), ("Pendulum-v1", None),
])
def test_score_metric_is_the_papers_column(task, metric):
    assert acgym.tasks.score_metric(task) == metric


def test_score_metric_reads_a_made_envs_id():
    env = gym.make("ACIL/Maze2d-MB-v0")
    try:
        assert acgym.tasks.score_metric(env) == "success"
    finally:
        env.close()
    env = gym.make("Pendulum-v1")
    try:
        assert acgym.tasks.score_metric(env) is None
    finally:
        env.close()
