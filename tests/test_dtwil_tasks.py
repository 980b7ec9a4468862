"""DTWIL on every task family, through ``gym.make`` with Gymnasium's default env checkers.

One alignment episode per task with a tiny planner and model (a couple of seconds each; the
Wipe ones about 10-15 s, most of it building robosuite). Each run checks that the episode
starts at the expert's first observation, that no reset failed on the way (a failed first
reset breaks Gymnasium's passive env checker at the first step), that the env was restored
from the observation where it can be and reset by the demonstration's seed where it cannot
(Wipe), and that Gymnasium's checkers had nothing to warn about.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

import acgym.datasets as datasets
from acgym.constraints import Box
from acgym.errors import ACILError
from acgym.tasks import get_task
from acgym.wrappers import ActionConstraintWrapper
from surrogate.dtwil import generate_surrogates, make_config, reset_to_expert_start

BUDGET = 24

TASK_PARAMS = [
    "M+B", "M+O", "H+B", "H+M", "HC+B", "HC+O",
    pytest.param("W+B", marks=pytest.mark.robosuite),
    pytest.param("W+L2", marks=pytest.mark.robosuite),
]

EXPERTS = {
    "ACIL/Maze2d-v0": "acil/maze2d-expert-v0",
    "ACIL/Hopper-v0": "acil/hopper-expert-v0",
    "ACIL/HalfCheetah-v0": "acil/halfcheetah-expert-v0",
    "ACIL/Wipe-v0": "acil/wipe-expert-v0",
}


@pytest.fixture
def reset_log(monkeypatch):
    """Every ``ActionConstraintWrapper.reset`` call: ``(used initial_state, raised,
    supports_initial_state)``."""
    calls = []
    original = ActionConstraintWrapper.reset

    def spy(self, *, seed=None, options=None):
        restoring = bool(options and "initial_state" in options)
        try:
            out = original(self, seed=seed, options=options)
        except Exception:
            calls.append((restoring, True, self.supports_initial_state))
            raise
        calls.append((restoring, False, self.supports_initial_state))
        return out

    monkeypatch.setattr(ActionConstraintWrapper, "reset", spy)
    return calls


@pytest.mark.parametrize("label", TASK_PARAMS)
def test_dtwil_runs_one_episode_on_every_task(label, tmp_path, reset_log):
    spec = get_task(label)
    if spec.base_id == "ACIL/Wipe-v0":
        pytest.importorskip("robosuite")
    torch.set_num_threads(1)
    expert = list(datasets.load(EXPERTS[spec.base_id]).trajectories)[0]
    config = make_config(
        label, "quick", budget=BUDGET, seed=1, device="cpu",
        planner={"horizon": 3, "population": 16, "elites": 4, "cem_iterations": 1,
                 "rejection_tries": 1},
        model={"ensemble_size": 2, "hidden": 16, "n_layers": 1, "epochs": 2},
    )
    # the env DTWIL builds has the passive checker on (gym.make's default)
    probe = gym.make(spec.id)
    wrappers = []
    env = probe
    while isinstance(env, gym.Wrapper):
        wrappers.append(type(env).__name__)
        env = env.env
    probe.close()
    assert "PassiveEnvChecker" in wrappers
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = generate_surrogates(config, [expert], tmp_path / "run", progress=False,
                                     max_iterations=1, tensorboard=False)
    checker_warnings = [str(w.message) for w in caught if "WARN:" in str(w.message)]
    assert checker_warnings == []
    assert result.state.iteration == 1 and result.state.env_steps == BUDGET
    rollout = result.rollouts[0]
    assert len(rollout.acts) == BUDGET
    np.testing.assert_allclose(rollout.obs[0], expert.obs[0], atol=1e-6)
    constraint = spec.make_constraint()
    obs = rollout.obs[:-1] if constraint.needs_obs else None
    assert bool(constraint.is_feasible(obs, rollout.acts, atol=1e-8).all())
    assert reset_log, "DTWIL did not reset through the constraint wrapper"
    assert not any(raised for _, raised, _ in reset_log)
    restorable = spec.base_id != "ACIL/Wipe-v0"
    assert all(supported == restorable for _, _, supported in reset_log)
    assert all(restoring == restorable for restoring, _, _ in reset_log)


class _Echo(gym.Env):
    """A 2-D env that cannot be restored from an observation; counts its resets."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def __init__(self):
        self.resets = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.resets += 1
        return np.full(2, float(seed or 0)), {}

    def step(self, action):
        return np.zeros(2), 0.0, False, False, {}


def test_an_env_without_a_restorer_is_reset_by_seed_and_never_half_way():
    from acgym.datasets import Trajectory

    base = _Echo()
    env = ActionConstraintWrapper(base, Box(2, 0.5))
    assert env.get_wrapper_attr("supports_initial_state") is False
    with pytest.raises(ACILError, match="supports_initial_state is False"):
        env.reset(options={"initial_state": np.zeros(2)})
    assert base.resets == 0  # refused before anything was reset
    demo = Trajectory(obs=np.full((3, 2), 7.0), acts=np.zeros((2, 2)), seed=7)
    np.testing.assert_array_equal(reset_to_expert_start(env, demo, seed=0), [7.0, 7.0])
    assert base.resets == 1
    wrong = Trajectory(obs=np.full((3, 2), 7.0), acts=np.zeros((2, 2)), seed=8)
    with pytest.raises(ACILError, match="does not reproduce"):
        reset_to_expert_start(env, wrong, seed=0)
    unseeded = Trajectory(obs=np.full((3, 2), 7.0), acts=np.zeros((2, 2)))
    with pytest.raises(ACILError, match="records no reset seed"):
        reset_to_expert_start(env, unseeded, seed=0)
    assert base.resets == 2  # the unseeded demo reset nothing


@pytest.mark.parametrize("task", ["M+O", "H+B", "HC+O"])
def test_restorable_tasks_say_so(task):
    env = gym.make(get_task(task).id)
    assert env.get_wrapper_attr("supports_initial_state") is True
    env.close()
