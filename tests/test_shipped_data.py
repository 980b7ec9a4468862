"""Every shipped dataset and expert loads, validates and matches its environment."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import acgym
import acgym.datasets as datasets
from acgym.experts.collect import expert_policy_path, load_sb3_expert

EXPECTED = {"acil/maze2d-expert-v0": 100, "acil/wipe-expert-v0": 10, "acil/hopper-expert-v0": 5,
            "acil/halfcheetah-expert-v0": 5}


@pytest.mark.parametrize("dataset_id", sorted(EXPECTED))
def test_shipped_dataset_loads_and_validates(dataset_id):
    assert dataset_id in datasets.shipped_datasets()
    ds = datasets.load(dataset_id)
    assert len(ds.trajectories) == EXPECTED[dataset_id]
    assert ds.metadata.kind == "expert" and ds.metadata.command
    assert ds.metadata.env_id in acgym.BASE_ENVS
    for t in ds.trajectories:
        assert t.obs.shape[1:] == ds.observation_space.shape
        assert t.seed is not None


def test_halfcheetah_expert_replays_its_demo():
    """The shipped policy and demos belong together: same seed, same first actions."""
    if not expert_policy_path("halfcheetah").exists():
        pytest.skip("no shipped HalfCheetah expert")
    model = load_sb3_expert("halfcheetah")
    demo = datasets.load("acil/halfcheetah-expert-v0").trajectories[0]
    env = gym.make("ACIL/HalfCheetah-v0")
    obs, _ = env.reset(seed=demo.seed)
    np.testing.assert_allclose(obs, demo.obs[0])
    for t in range(20):
        action, _ = model.predict(obs, deterministic=True)
        np.testing.assert_allclose(action, demo.acts[t], atol=1e-5)
        obs, *_ = env.step(action)
    env.close()
