"""baselines.ensemble: the mean action of its members; the BC scripts' ensemble option."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import acgym.datasets as d
from acil.dtwil_results import _bc_policy
from baselines.ensemble import MeanActionEnsemble

torch.set_num_threads(1)


class _Constant:
    def __init__(self, action):
        self.action = np.asarray(action, dtype=np.float32)
        self.calls = []

    def predict(self, obs, deterministic=False):
        self.calls.append(deterministic)
        obs = np.asarray(obs)
        return (np.broadcast_to(self.action, obs.shape[:-1] + self.action.shape).copy(), None)


def test_mean_of_members_single_and_batched():
    members = [_Constant([0.2, -1.0]), _Constant([0.6, 0.0]), _Constant([-0.2, 0.5])]
    ensemble = MeanActionEnsemble(members)
    action, state = ensemble.predict(np.zeros(4), deterministic=False)
    np.testing.assert_allclose(action, [0.2, -1.0 / 6], rtol=1e-6)
    assert state is None and action.dtype == np.float32 and len(ensemble) == 3
    assert all(m.calls == [True] for m in members)  # members always act deterministically
    batch, _ = ensemble.predict(np.zeros((5, 4)))
    assert batch.shape == (5, 2)
    np.testing.assert_allclose(batch, np.tile([0.2, -1.0 / 6], (5, 1)), rtol=1e-6)


def test_errors():
    with pytest.raises(ValueError, match="at least one member"):
        MeanActionEnsemble([])
    with pytest.raises(ValueError, match="member 1 .* has no predict"):
        MeanActionEnsemble([_Constant([0.0]), object()])


def test_bc_ensemble_member_zero_is_the_single_bc():
    maze = d.load("acil/maze2d-expert-v0")
    env = gym.make("ACIL/Maze2d-MB-v0")
    demos = list(maze.trajectories[:2])
    single = _bc_policy(env, demos, seed=4, n_batches=5)
    ensemble = _bc_policy(env, demos, seed=4, n_batches=5, ensemble=3)
    assert isinstance(ensemble, MeanActionEnsemble) and len(ensemble) == 3
    vectors = [m.parameters_to_vector() for m in ensemble.members]
    np.testing.assert_array_equal(vectors[0], single.parameters_to_vector())
    assert not np.array_equal(vectors[0], vectors[1])
    obs = demos[0].obs[:7]
    expected = np.mean([m.predict(obs, deterministic=True)[0] for m in ensemble.members], axis=0)
    np.testing.assert_allclose(ensemble.predict(obs)[0], expected, rtol=1e-6)
    with pytest.raises(ValueError, match="ensemble must be >= 1"):
        _bc_policy(env, demos, seed=4, n_batches=5, ensemble=0)
    env.close()
