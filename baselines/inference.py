"""Deterministic actions of SB3 policies one observation at a time, without ``predict``'s
per-call overhead.

``BasePolicy.predict`` walks every module to set evaluation mode, checks and copies the
observation, and (for Gaussian policies) builds a ``torch.distributions.Normal`` only to take its
mean, on every call. An evaluation calls it once per env step, so it pays that overhead on
every step (``benchmarks/evaluation.py`` measures the difference). :func:`deterministic_actor`
returns the same computation without it: the same modules, called in the same order on the
same tensors, so its actions are bit for bit those of ``predict(obs, deterministic=True)``
(``tests/test_inference.py`` checks it for every kind of policy the learners save).

It covers the policies whose deterministic action is a plain forward pass: PPO/A2C's
``ActorCriticPolicy`` with a diagonal Gaussian, SAC's and TD3's policies, with ``Box``
observation and action spaces and without gSDE. Anything else (a subclass that changes how
actions are computed, a recurrent or user-defined ``predict``) gets ``None``, and callers keep
calling ``predict``.

Example:
    >>> act = deterministic_actor(model)          # doctest: +SKIP
    >>> action = act(obs)  # == model.predict(obs, deterministic=True)[0]  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy, BaseModel, BasePolicy
from stable_baselines3.sac.policies import Actor as SACActor
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import Actor as TD3Actor
from stable_baselines3.td3.policies import TD3Policy

#: ``(obs (obs_dim,)) -> action (act_dim,)``.
Actor = Callable[[np.ndarray], np.ndarray]


def _sb3_policy(model: Any) -> BasePolicy | None:
    """The SB3 policy whose ``predict`` answers ``model.predict``, or None when ``predict`` is
    anything else (a learner's own, an ensemble's)."""
    from baselines.learner import Learner

    if isinstance(model, Learner) and type(model).predict is Learner.predict:
        model = model.checkpoint
    if isinstance(model, BaseAlgorithm) and type(model).predict is BaseAlgorithm.predict:
        model = model.policy
    if isinstance(model, BasePolicy) and type(model).predict is BasePolicy.predict:
        return model
    return None


def _same(obj: Any, base: type, *names: str) -> bool:
    """Whether ``obj`` uses ``base``'s own methods ``names`` (no subclass changed them)."""
    return isinstance(obj, base) and all(getattr(type(obj), n) is getattr(base, n) for n in names)


def _forward(policy: BasePolicy) -> Callable[[th.Tensor], th.Tensor] | None:
    """The module calls of ``policy._predict(obs, deterministic=True)``, or None."""
    if getattr(policy, "use_sde", False):
        return None
    if _same(policy, ActorCriticPolicy, "_predict", "get_distribution",
             "_get_action_dist_from_latent"):
        if type(policy.action_dist) is not DiagGaussianDistribution:
            return None

        def actor_critic(obs: th.Tensor) -> th.Tensor:
            features = BaseModel.extract_features(policy, obs, policy.pi_features_extractor)
            return policy.action_net(policy.mlp_extractor.forward_actor(features))

        return actor_critic
    if _same(policy, SACPolicy, "_predict") and _same(policy.actor, SACActor, "forward",
                                                       "get_action_dist_params"):
        actor = policy.actor

        def squashed_gaussian(obs: th.Tensor) -> th.Tensor:
            features = actor.extract_features(obs, actor.features_extractor)
            return th.tanh(actor.mu(actor.latent_pi(features)))

        return squashed_gaussian
    if _same(policy, TD3Policy, "_predict") and _same(policy.actor, TD3Actor, "forward"):
        actor = policy.actor

        def deterministic(obs: th.Tensor) -> th.Tensor:
            return actor.mu(actor.extract_features(obs, actor.features_extractor))

        return deterministic
    return None


def deterministic_actor(model: Any) -> Actor | None:
    """``obs -> model.predict(obs, deterministic=True)[0]`` for one unbatched observation, bit
    for bit, or None when ``model`` is not a policy this module covers.

    Args:
        model: an SB3 algorithm or policy, or a :class:`~baselines.learner.Learner` whose
            ``predict`` is its checkpoint's.

    Returns:
        A function of one ``(obs_dim,)`` observation returning its ``(act_dim,)`` action, or
        None. The policy is put in evaluation mode once, here, as ``predict`` would on every
        call; training it again (which sets training mode) calls for a new actor.
    """
    policy = _sb3_policy(model)
    if policy is None or not isinstance(policy.observation_space, spaces.Box) \
            or not isinstance(policy.action_space, spaces.Box):
        return None
    forward = _forward(policy)
    if forward is None:
        return None
    policy.set_training_mode(False)
    obs_shape, act_shape = policy.observation_space.shape, policy.action_space.shape
    low, high, device = policy.action_space.low, policy.action_space.high, policy.device
    squash = bool(policy.squash_output)

    def act(obs: np.ndarray) -> np.ndarray:
        observation = np.array(obs).reshape((-1, *obs_shape))
        if observation.shape[0] != 1:
            raise ValueError(f"deterministic_actor takes one observation of shape {obs_shape}, "
                             f"got shape {np.shape(obs)}")
        with th.no_grad():
            actions = forward(th.as_tensor(observation, device=device))
        actions = actions.cpu().numpy().reshape((-1, *act_shape))
        actions = policy.unscale_action(actions) if squash else np.clip(actions, low, high)
        return actions.squeeze(axis=0)

    return act
