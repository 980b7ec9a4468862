"""WipeEnv: spaces, Gymnasium API conformance, seeding, action checks, episode ends.

One env (horizon 20) is built for the module: building robosuite takes seconds.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("robosuite")

from acgym.envs.wipe import WIPE_ACTION_DIM, WipeEnv  # noqa: E402
from acgym.errors import ACILError, InvalidActionError  # noqa: E402

pytestmark = pytest.mark.robosuite

HORIZON = 20


@pytest.fixture(scope="module")
def env():
    e = WipeEnv(horizon=HORIZON)
    yield e
    e.close()


def test_spaces_and_layout(env):
    assert env.action_space.shape == (WIPE_ACTION_DIM,) == (6,)
    assert env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert env.rs_env.action_dim == 6
    assert env.observation_space.dtype == np.float64
    assert env.observation_space.shape == (55,)
    # slices tile the observation in order, proprio first, then the condensed object state
    stops = [env.obs_slices[k].stop for k in env.obs_keys]
    starts = [env.obs_slices[k].start for k in env.obs_keys]
    assert starts[0] == 0 and starts[1:] == stops[:-1] and stops[-1] == 55
    assert env.obs_slices["robot0_eef_pos"] == slice(35, 38)
    assert env.obs_keys[-4:] == [
        "proportion_wiped",
        "wipe_radius",
        "wipe_centroid",
        "gripper_to_wipe_centroid",
    ]


def test_check_env(env):
    from gymnasium.utils.env_checker import check_env

    check_env(env, skip_render_check=True)


def test_seeding_is_deterministic_and_obs_size_constant(env):
    obs_a, info = env.reset(seed=3)
    obs_b, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs_a, obs_b)
    assert info["wiped_fraction"] == 0.0 and info["success"] is False
    next_a, _ = env.reset()
    obs_c, _ = env.reset(seed=4)
    centroid = env.obs_slices["wipe_centroid"]
    assert not np.allclose(obs_a[centroid], obs_c[centroid])  # another dirt path
    env.reset(seed=3)
    next_b, _ = env.reset()  # the resets after a seeded one repeat too
    np.testing.assert_array_equal(next_a, next_b)
    for obs in (obs_a, obs_c, next_a):
        assert obs.shape == env.observation_space.shape and obs.dtype == np.float64
        assert env.observation_space.contains(obs)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros(5), r"shape \(6,\), got shape \(5,\)"),
        (np.zeros((1, 6)), r"got shape \(1, 6\)"),
        (np.array([0, 0, np.nan, 0, 0, 0]), "non-finite"),
        (np.array([0, np.inf, 0, 0, 0, 0]), "non-finite"),
        ("left", "numeric action"),
    ],
)
def test_bad_action_raises(env, bad, match):
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match=match):
        env.step(bad)


def test_truncates_at_horizon(env):
    env.reset(seed=1)
    for t in range(1, HORIZON + 1):
        obs, reward, terminated, truncated, info = env.step(np.zeros(6, dtype=np.float32))
        assert isinstance(reward, float) and not terminated
        assert truncated == (t == HORIZON)
        assert set(info) >= {"wiped_fraction", "success", "arm_contact", "joint_limit"}
    with pytest.raises(ACILError, match="after the episode ended"):
        env.step(np.zeros(6))


def test_all_markers_wiped_terminates_with_success(env):
    env.reset(seed=2)
    rs = env.rs_env
    rs.wiped_markers = list(rs.model.mujoco_arena.markers)  # as if the table were clean
    obs, _, terminated, truncated, info = env.step(np.zeros(6))
    assert terminated and not truncated
    assert info["success"] is True and info["wiped_fraction"] == 1.0
    assert obs[env.obs_slices["proportion_wiped"]][0] == 1.0


def test_arm_failure_terminates(env):
    env.reset(seed=0)
    tilt_and_push_down = np.array([0, 0, -1, 0, 1, 0], dtype=np.float32)
    for _ in range(HORIZON):
        _, reward, terminated, truncated, info = env.step(tilt_and_push_down)
        if terminated or truncated:
            break
    assert terminated and not truncated  # about 14 steps: a link hits the table
    assert info["arm_contact"] or info["joint_limit"]
    assert not info["success"] and reward < 0  # robosuite's collision penalty


def test_constructor_rejects_bad_arguments():
    with pytest.raises(ValueError, match="render_mode=None"):
        WipeEnv(render_mode="human")
    with pytest.raises(ValueError, match="has_renderer"):
        WipeEnv(has_renderer=True)
    with pytest.raises(ValueError, match="positive int"):
        WipeEnv(horizon=0)


def test_robosuite_info_lines_are_held_back_and_its_level_restored(env, capfd):
    import logging

    from acgym.envs.wipe import ROBOSUITE_LOGGER

    logger = logging.getLogger(ROBOSUITE_LOGGER)
    before = logger.level
    capfd.readouterr()
    env.reset(seed=3)  # a hard reset loads the robot's controller again
    assert "Loading controller configuration" not in capfd.readouterr().err
    assert logger.level == before  # robosuite's other INFO lines still pass
