"""``deterministic_actor`` gives ``predict(obs, deterministic=True)``'s actions bit for bit for
every kind of SB3 policy the learners save (PPO's actor-critic, with a shared or a separate
features extractor and the observation normaliser, SAC's and TD3's policies), including
actions clipped or squashed at the bounds; it declines what it does not cover; an evaluation
through it is the evaluation through ``predict``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.policies import ActorCriticPolicy

import acgym
import acgym.datasets as d
from baselines import BC
from baselines.common import ObsNormalizer
from baselines.evaluation import evaluate_policy
from baselines.inference import deterministic_actor

torch.set_num_threads(1)

TASK = "M+O"
NET = {"net_arch": [16, 16]}


@pytest.fixture(scope="module")
def env():
    env = gym.make(acgym.get_task(TASK).id)
    yield env
    env.close()


@pytest.fixture(scope="module")
def demos():
    return d.load("acil/maze2d-expert-v0").trajectories[:3]


def scale_last_layer(module: torch.nn.Module, std: float) -> None:
    """Draw the output layer large, so that actions reach the bounds (clipped or squashed)."""
    generator = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(std * torch.randn(p.shape, generator=generator))


def models(env, demos):
    ppo = PPO("MlpPolicy", env, policy_kwargs=dict(NET), seed=0, device="cpu")
    separate = PPO("MlpPolicy", env, seed=0, device="cpu",
                   policy_kwargs={**NET, "share_features_extractor": False})
    sac = SAC("MlpPolicy", env, policy_kwargs=dict(NET), seed=0, device="cpu")
    td3 = TD3("MlpPolicy", env, policy_kwargs=dict(NET), seed=0, device="cpu")
    bc = BC(TASK, demos, seed=0, device="cpu", policy_kwargs=dict(NET), log_dir=None)
    scale_last_layer(ppo.policy.action_net, 3.0)
    scale_last_layer(separate.policy.action_net, 3.0)
    scale_last_layer(sac.actor.mu, 3.0)
    scale_last_layer(td3.actor.mu, 3.0)
    scale_last_layer(bc.policy.action_net, 3.0)
    assert isinstance(bc.policy.features_extractor, ObsNormalizer)
    return {"ppo": ppo, "ppo-separate-extractor": separate, "sac": sac, "td3": td3,
            "bc-learner": bc, "bc-policy": bc.policy}


def test_the_actions_are_predict_s_bit_for_bit(env, demos):
    rng = np.random.default_rng(0)
    observations = np.concatenate([rng.normal(size=(100, 6)), 20 * rng.normal(size=(100, 6))])
    for name, model in models(env, demos).items():
        actor = deterministic_actor(model)
        assert actor is not None, name
        at_bounds = 0
        for obs in observations:
            want = model.predict(obs, deterministic=True)[0]
            got = actor(obs)
            assert got.dtype == want.dtype and got.shape == want.shape == (2,), name
            assert np.array_equal(got, want), (name, got, want)
            at_bounds += bool(np.any(np.abs(want) >= 1.0 - 1e-6))
        assert at_bounds > 0, name  # the clipping / squashing is exercised


def test_it_declines_what_it_does_not_cover(env):
    class OwnPredict:
        def predict(self, obs, deterministic=True):
            return np.zeros(2), None

    class OwnActions(ActorCriticPolicy):
        def _predict(self, observation, deterministic=False):
            return super()._predict(observation, deterministic) * 0.5

    sde = PPO("MlpPolicy", env, policy_kwargs=dict(NET), use_sde=True, seed=0, device="cpu")
    own = PPO(OwnActions, env, policy_kwargs=dict(NET), seed=0, device="cpu")
    for model in (OwnPredict(), sde, own, own.policy, object()):
        assert deterministic_actor(model) is None


def test_it_takes_one_observation_and_sets_evaluation_mode(env):
    model = PPO("MlpPolicy", env, policy_kwargs=dict(NET), seed=0, device="cpu")
    model.policy.set_training_mode(True)
    actor = deterministic_actor(model)
    assert not model.policy.training
    with pytest.raises(ValueError, match="one observation"):
        actor(np.zeros((3, 6)))


class PredictOnly:
    """A model whose only face is ``predict``: the evaluation cannot take the fast path."""

    def __init__(self, model):
        self.model = model

    def predict(self, obs, deterministic=True):
        return self.model.predict(obs, deterministic=deterministic)


def test_an_evaluation_through_it_is_the_evaluation_through_predict(env, demos):
    model = TD3("MlpPolicy", env, policy_kwargs=dict(NET), seed=0, device="cpu")
    scale_last_layer(model.actor.mu, 1.0)
    fast = evaluate_policy(model, TASK, n_episodes=2, seed=3, expert_trajectories=demos,
                           max_steps=60)
    slow = evaluate_policy(PredictOnly(model), TASK, n_episodes=2, seed=3,
                           expert_trajectories=demos, max_steps=60)
    assert fast.summary() == slow.summary()
    assert fast.projection_rate > 0
    for a, b in zip(fast.rollouts, slow.rollouts):
        assert np.array_equal(a, b)
    assert np.array_equal(fast.d_dtw, slow.d_dtw)
