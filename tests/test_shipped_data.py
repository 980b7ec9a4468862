"""Every shipped dataset and expert loads, validates and matches its environment."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import acgym
import acgym.datasets as datasets
from acgym.experts.collect import expert_policy_path, load_sb3_expert

EXPECTED = {"acil/maze2d-expert-v0": 100, "acil/wipe-expert-v0": 10, "acil/hopper-expert-v0": 5,
            "acil/hopper-robust-expert-v0": 5, "acil/halfcheetah-expert-v0": 5}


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


@pytest.mark.parametrize("env_name, policy, dataset_id, env_id", [
    ("halfcheetah", "halfcheetah.zip", "acil/halfcheetah-expert-v0", "ACIL/HalfCheetah-v0"),
    ("hopper", "hopper.zip", "acil/hopper-expert-v0", "ACIL/Hopper-v0"),
    ("hopper", "hopper_robust.zip", "acil/hopper-robust-expert-v0", "ACIL/Hopper-v0"),
])
def test_shipped_expert_replays_its_demo(env_name, policy, dataset_id, env_id):
    """The shipped policy and demos belong together: same seed, same first actions."""
    path = expert_policy_path(env_name).parent / policy
    if not path.exists():
        pytest.skip(f"no shipped expert {policy}")
    model = load_sb3_expert(env_name, path)
    demo = datasets.load(dataset_id).trajectories[0]
    env = gym.make(env_id)
    obs, _ = env.reset(seed=demo.seed)
    np.testing.assert_allclose(obs, demo.obs[0])
    for t in range(20):
        action, _ = model.predict(obs, deterministic=True)
        np.testing.assert_allclose(action, demo.acts[t], atol=1e-5)
        obs, *_ = env.step(action)
    env.close()
