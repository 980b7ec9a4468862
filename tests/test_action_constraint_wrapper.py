"""ActionConstraintWrapper: what the simulator actually receives."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from acgym.constraints import Box, Orthoplex
from acgym.errors import ConstraintViolationError, InvalidActionError
from acgym.wrappers import ActionConstraintWrapper


class EchoEnv(gym.Env):
    """Observation = [step, vx, vy]; records every action it receives; ends after 3 steps."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
        self.action_space = gym.spaces.Box(-1, 1, (2,), np.float32)
        self.received = []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0, 2.0, 1.0]), {}

    def step(self, action):
        self.received.append(np.array(action, dtype=np.float64))
        self.t += 1
        # velocities change so the constraint must be judged on the previous observation
        obs = np.array([self.t, 4.0, 4.0])
        return obs, 0.0, False, self.t >= 3, {"echo": np.array(action)}


def test_projects_against_the_observation_the_action_was_chosen_on():
    base = EchoEnv()
    c = Orthoplex(2, (1, 2), 1.0)
    env = ActionConstraintWrapper(base, c)
    obs, _ = env.reset(seed=0)
    action = np.array([1.0, 1.0])
    _, _, _, _, info = env.step(action)
    expected = c.project(obs, action)  # chosen on the reset observation (w = 2, 1)
    np.testing.assert_allclose(base.received[-1], expected)
    assert c.is_feasible(obs, base.received[-1])
    record = info["acgym"]
    assert record["projected"] is True
    np.testing.assert_allclose(record["raw_action"], action)
    np.testing.assert_allclose(record["applied_action"], expected)
    assert record["projection_distance"] == pytest.approx(np.linalg.norm(expected - action))


def test_feasible_action_is_passed_unchanged_and_episode_counts_reported():
    base = EchoEnv()
    env = ActionConstraintWrapper(base, Box(2, 0.5))
    env.reset()
    _, _, _, _, info = env.step(np.array([0.1, -0.2]))
    np.testing.assert_array_equal(base.received[-1], [0.1, -0.2])
    assert info["acgym"]["projected"] is False and info["acgym"]["projection_distance"] == 0.0
    assert "episode_projections" not in info["acgym"]
    env.step(np.array([0.9, 0.0]))
    _, _, _, truncated, info = env.step(np.array([0.9, 0.9]))
    assert truncated
    assert info["acgym"]["episode_projections"] == 2
    assert info["acgym"]["episode_steps"] == 3
    assert info["acgym"]["episode_projection_rate"] == pytest.approx(2 / 3)
    assert all(np.abs(a).max() <= 0.5 for a in base.received)
    env.reset()  # counters restart
    _, _, _, _, info = env.step(np.array([0.0, 0.0]))
    assert info["acgym"]["projected"] is False


def test_raise_mode_never_steps_the_simulator():
    base = EchoEnv()
    env = ActionConstraintWrapper(base, Box(2, 0.5), mode="raise")
    env.reset()
    with pytest.raises(ConstraintViolationError, match="violates Box"):
        env.step(np.array([0.9, 0.0]))
    assert base.received == []


@pytest.mark.parametrize("bad, match", [
    (np.array([np.nan, 0.0]), "non-finite"),
    (np.array([0.0, 0.0, 0.0]), r"shape \(2,\)"),
])
def test_bad_actions_raise_before_the_simulator(bad, match):
    base = EchoEnv()
    env = ActionConstraintWrapper(base, Box(2, 0.5))
    env.reset()
    with pytest.raises(InvalidActionError, match=match):
        env.step(bad)
    assert base.received == []


def test_construction_checks():
    with pytest.raises(InvalidActionError, match=r"shape \(3,\)"):
        ActionConstraintWrapper(EchoEnv(), Box(3, 0.5))
    with pytest.raises(ValueError, match="mode"):
        ActionConstraintWrapper(EchoEnv(), Box(2, 0.5), mode="clip")
    with pytest.raises(TypeError, match="Constraint"):
        ActionConstraintWrapper(EchoEnv(), "box")


def test_step_before_reset():
    env = ActionConstraintWrapper(EchoEnv(), Box(2, 0.5))
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(2))


def test_action_space_and_constraint_attribute():
    env = ActionConstraintWrapper(EchoEnv(), Box(2, 0.5))
    assert env.action_space == EchoEnv().action_space
    assert np.isfinite(env.action_space.low).all()
    assert isinstance(env.get_wrapper_attr("constraint"), Box)


def _task_constraints():
    from acgym.constraints import Constraint, Polyhedral
    from acgym.tasks import TASKS

    found = {spec.label: spec.make_constraint() for spec in TASKS.values()}
    found["user disc"] = Constraint.from_projection(
        lambda obs, a: a / np.maximum(1.0, np.linalg.norm(a, axis=-1, keepdims=True) / 0.5),
        lambda obs, a: np.linalg.norm(a, axis=-1) <= 0.5, act_dim=2)
    found["polyhedral"] = Polyhedral(2, G=np.array([[1.0, 1.0]]), h=np.array([0.5]))
    return found


@pytest.mark.parametrize("label", list(_task_constraints()))
def test_the_row_path_applies_the_same_actions_as_the_checked_one(label):
    """Every task's constraint (and a user's) judged and projected on its unchecked row path
    gives the checked path's applied action, flag and distance, bit for bit."""
    c = _task_constraints()[label]
    obs_dim = max(c.obs_indices, default=0) + 3
    base = EchoEnv()
    base.action_space = gym.spaces.Box(-1, 1, (c.act_dim,), np.float32)
    fast, checked = ActionConstraintWrapper(base, c), ActionConstraintWrapper(base, c)
    checked._rows = False
    assert fast._rows is (label != "polyhedral")
    rng = np.random.default_rng(0)
    projected = 0
    for _ in range(300):
        obs = 3.0 * rng.normal(size=obs_dim)
        fast._last_obs = checked._last_obs = obs
        action = rng.uniform(-1.2, 1.2, size=c.act_dim) * rng.choice([0.05, 0.3, 1.0])
        got, want = fast.feasible_action(action), checked.feasible_action(action)
        assert np.array_equal(got[0], want[0]) and got[1:] == want[1:], (label, obs, action)
        projected += int(want[1])
    assert 0 < projected < 300, label


def test_an_observation_the_constraint_would_refuse_still_raises():
    env = ActionConstraintWrapper(EchoEnv(), Orthoplex(2, (1, 2), 1.0))
    env.reset(seed=0)
    env._last_obs = np.array([0.0, np.nan, 1.0])
    with pytest.raises(InvalidActionError, match="non-finite observation"):
        env.feasible_action(np.array([0.9, 0.9]))
    env._last_obs = np.array([0.0, 1.0])
    with pytest.raises(InvalidActionError, match="reads observation index 2"):
        env.feasible_action(np.array([0.9, 0.9]))
