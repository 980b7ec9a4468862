"""Expert training: actuator-strength randomisation and fine-tuning a shipped expert."""

import csv

import gymnasium as gym
import numpy as np
import pytest

from acgym.errors import ExpertError
from acgym.experts.sb3_training import TrainConfig, train_expert
from acgym.experts.strength_randomization import ActuatorStrengthRandomization


class _RecordAction(gym.Wrapper):
    def __init__(self, env):
        super().__init__(env)
        self.last = None

    def step(self, action):
        self.last = np.array(action)
        return self.env.step(action)


def test_strength_scales_every_action_by_the_episode_strength():
    inner = _RecordAction(gym.make("Hopper-v5"))
    env = ActuatorStrengthRandomization(inner, low=0.5, high=0.8, seed=3)
    strengths = []
    for episode in range(5):
        _, info = env.reset(seed=episode)
        strengths.append(info["actuator_strength"])
        action = np.array([1.0, -0.5, 0.25])
        env.step(action)
        np.testing.assert_allclose(inner.last, env.strength * action)
    assert all(0.5 <= k <= 0.8 for k in strengths)
    assert len(set(strengths)) == 5  # a new strength every episode
    env.reset(seed=1)
    assert env.strength == strengths[1]  # reset(seed) reproduces the draw


@pytest.mark.parametrize("low, high", [(0.0, 1.0), (0.9, 0.8), (float("nan"), 1.0)])
def test_strength_range_is_validated(low, high):
    with pytest.raises(ExpertError, match="0 < low <= high"):
        ActuatorStrengthRandomization(gym.make("Hopper-v5"), low, high)


def test_fine_tuning_a_shipped_expert_starts_from_its_weights(tmp_path):
    from stable_baselines3 import SAC

    shipped = "acgym/data/experts/hopper.zip"
    config = TrainConfig(env="hopper", total_steps=300, init_from=shipped,
                         strength_range=(0.75, 1.0), learning_starts=200, eval_every=300,
                         checkpoint_every=300, n_eval_episodes=1, keep_snapshots=True)
    model = train_expert(config, tmp_path, progress=False)
    assert model.num_timesteps == 300  # steps count from 0 when fine-tuning
    original = SAC.load(shipped, device="cpu")
    fresh = SAC("MlpPolicy", "Hopper-v5", device="cpu", seed=0)

    def first_layer(m):
        return next(m.actor.parameters()).detach().numpy()

    # 100 updates move the actor a little away from the shipped one, nowhere near a fresh one
    drift = np.abs(first_layer(model) - first_layer(original)).mean()
    distance_to_fresh = np.abs(first_layer(fresh) - first_layer(original)).mean()
    assert 0.0 < drift < 0.1 * distance_to_fresh
    rows = list(csv.DictReader(open(tmp_path / "evaluations.csv")))
    assert rows[0]["step"] == "300" and "mean_return_weakest" in rows[0]
    assert (tmp_path / "snapshots" / "step_300.zip").exists()


def test_fine_tuning_from_a_missing_zip_names_it(tmp_path):
    config = TrainConfig(env="hopper", total_steps=10, init_from=str(tmp_path / "nope.zip"))
    with pytest.raises(ExpertError, match="nope.zip"):
        train_expert(config, tmp_path / "out", progress=False)
