"""WipeExpert: pure-numpy helpers, and a short real episode that must wipe dirt."""

from __future__ import annotations

import numpy as np
import pytest

from acgym.errors import ExpertError
from acgym.experts.wipe_expert import (
    DEFAULT_OBS_SLICES,
    FLAT_QUAT,
    WipeExpert,
    collect_wipe_demos,
    orientation_error,
)


def test_orientation_error_is_the_rotation_vector():
    half = np.sqrt(0.5)
    about_z_90 = np.array([0.0, 0.0, half, half])  # (x, y, z, w)
    np.testing.assert_allclose(
        orientation_error(about_z_90, np.array([0, 0, 0, 1.0])), [0, 0, np.pi / 2], atol=1e-12
    )
    np.testing.assert_allclose(orientation_error(FLAT_QUAT, -FLAT_QUAT), 0, atol=1e-12)


def test_missing_observation_key_raises():
    slices = dict(DEFAULT_OBS_SLICES)
    del slices["wipe_centroid"]
    with pytest.raises(ExpertError, match="wipe_centroid"):
        WipeExpert(slices)


def test_predict_is_bounded_and_large_when_far():
    obs = np.zeros(55)
    obs[DEFAULT_OBS_SLICES["robot0_eef_pos"]] = [0.05, 0.0, 1.10]
    obs[DEFAULT_OBS_SLICES["robot0_eef_quat"]] = FLAT_QUAT
    obs[DEFAULT_OBS_SLICES["wipe_radius"]] = 0.1
    obs[DEFAULT_OBS_SLICES["wipe_centroid"]] = [0.15, 0.0, 0.9]
    expert = WipeExpert()
    action, state = expert.predict(obs)
    assert state is None and action.shape == (6,) and action.dtype == np.float32
    assert np.all(np.abs(action) <= 1)
    assert np.max(np.abs(action[:3])) == 1.0  # saturated: the point of the W+B / W+L2 tasks
    with pytest.raises(ExpertError, match="one"):
        expert(np.zeros((2, 55)))


@pytest.mark.robosuite
def test_expert_wipes_in_a_short_episode():
    pytest.importorskip("robosuite")
    (demo,) = collect_wipe_demos(1, seed=1, horizon=60)
    steps = len(demo["actions"])
    assert demo["observations"].shape == (steps + 1, 55)
    assert demo["actions"].shape == (steps, 6) and demo["rewards"].shape == (steps,)
    assert set(demo["infos"]) >= {"wiped_fraction", "success", "arm_contact", "joint_limit"}
    assert all(v.shape == (steps,) for v in demo["infos"].values())
    # no early failure; either the 60 steps ran out or the table is clean
    assert demo["truncated"] or demo["infos"]["success"][-1]
    assert not demo["infos"]["arm_contact"].any() and not demo["infos"]["joint_limit"].any()
    # a broken expert (zero actions, or one that never reaches the table) wipes nothing; this
    # one has wiped 40% of seed 1's dirt after 60 steps
    assert demo["infos"]["wiped_fraction"][-1] >= 0.2
    scale = 60 / (100 * 50 + 60 * 25.51)  # robosuite's reward normalisation at horizon 60
    assert demo["rewards"].sum() > 20 * 50 * scale  # at least 20 markers' worth
    # most of its actions leave the W+B box |a_i| <= 0.3
    assert np.mean(np.any(np.abs(demo["actions"]) > 0.3, axis=1)) > 0.5
