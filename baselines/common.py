"""Pieces every learner shares: demonstrations as arrays, an observation normaliser that travels
inside SB3's saved policies, and seeding.

* :func:`as_transitions`: a :class:`~acgym.datasets.Transitions`, a list of
  :class:`~acgym.datasets.Trajectory`, a :class:`~acgym.datasets.Dataset`, a dataset id or a path
  -> ``Transitions``, checked against the spaces.
* :func:`as_trajectories`: the same inputs (but not bare ``Transitions``) -> trajectories, for
  ``d_dtw`` and the state-only learners.
* :class:`ObsNormalizer`: an SB3 features extractor ``(x - mean) / std`` with the statistics as
  buffers, so ``policy.save`` / ``ActorCriticPolicy.load`` and ``PPO.save`` / ``PPO.load`` keep
  them (the class is found by import on load).
* :class:`Standardizer` and :class:`TransitionStandardizer`: the same normalisation inside the
  learners' own nets (reward nets, critics, discriminators, inverse dynamics models, VAEs).
* :func:`load_demonstrations`: a dataset id or path read once (other inputs as they are).
* :func:`optimize`: the optimiser loop of every auxiliary model (discriminators, critics,
  flows, denoisers, inverse dynamics models, VAEs).
"""

from __future__ import annotations

import os
import random
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from acgym.datasets import Dataset, Trajectory, Transitions, flatten_trajectories
from acgym.errors import DatasetError

Demonstrations = Transitions | Sequence[Trajectory] | Dataset | str | os.PathLike
"""What the learners accept as demonstrations (see :func:`as_transitions`)."""

#: Smallest standard deviation :class:`ObsNormalizer` divides by (an entry the demos never vary
#: is centred, not blown up).
MIN_STD = 1e-2


def _load_dataset(source: str | os.PathLike) -> Dataset:
    import acgym.datasets as d

    try:
        return d.load(os.fspath(source))
    except DatasetError:
        raise
    except Exception as exc:  # noqa: BLE001 - any failure to read is a dataset problem
        raise DatasetError(
            f"could not load demonstrations from {os.fspath(source)!r} ({exc}); give a dataset "
            "id such as 'acil/maze2d-expert-v0', a Minari directory or an HDF5 file"
        ) from exc


def load_demonstrations(demonstrations: Any) -> Any:
    """A dataset id or path as the loaded ``Dataset``; anything else as it is.

    Raises:
        DatasetError: the dataset cannot be read.
    """
    if isinstance(demonstrations, (str, os.PathLike)):
        return _load_dataset(demonstrations)
    return demonstrations


def as_trajectories(demonstrations: Any) -> list[Trajectory]:
    """Demonstrations as a list of trajectories.

    Args:
        demonstrations: a ``Dataset``, a sequence of ``Trajectory``, a dataset id or a path.

    Raises:
        DatasetError: nothing usable (bare ``Transitions`` carry no trajectory boundaries).
    """
    if isinstance(demonstrations, (str, os.PathLike)):
        demonstrations = _load_dataset(demonstrations)
    if isinstance(demonstrations, Dataset):
        trajs = list(demonstrations.trajectories)
    elif isinstance(demonstrations, Transitions):
        raise DatasetError(
            "trajectories are needed here but Transitions were given; pass the Dataset or the "
            "list of Trajectory objects instead"
        )
    elif isinstance(demonstrations, Sequence) and not isinstance(demonstrations, (str, bytes)):
        trajs = list(demonstrations)
    else:
        raise DatasetError(
            f"demonstrations must be a Dataset, a list of Trajectory, a dataset id or a path, "
            f"got {type(demonstrations).__name__}"
        )
    if not trajs:
        raise DatasetError("no demonstrations: the list of trajectories is empty")
    for i, t in enumerate(trajs):
        if not isinstance(t, Trajectory):
            raise DatasetError(
                f"demonstration {i} is a {type(t).__name__}, not an acgym Trajectory"
            )
    return trajs


def as_transitions(
    demonstrations: Any,
    observation_space: gym.Space | None = None,
    action_space: gym.Space | None = None,
    *,
    check_action_bounds: bool = True,
) -> Transitions:
    """Demonstrations as flat ``(s, a, s')`` transitions, checked against the spaces.

    Args:
        demonstrations: ``Transitions``, a sequence of ``Trajectory``, a ``Dataset``, a dataset
            id or a path.
        observation_space: ``Box`` of shape ``(obs_dim,)`` the observations must fit.
        action_space: ``Box`` of shape ``(act_dim,)`` the actions must fit.
        check_action_bounds: raise if an action lies outside ``action_space`` (by more than
            ``1e-5``; smaller excesses are clipped).

    Returns:
        ``Transitions`` with ``obs (N, obs_dim)``, ``acts (N, act_dim)`` (float32, inside the
        box), ``next_obs (N, obs_dim)``, ``dones (N,)``.

    Raises:
        DatasetError: empty, or shapes / bounds do not fit the spaces.
    """
    if isinstance(demonstrations, Transitions):
        trans = demonstrations
    else:
        trans = flatten_trajectories(as_trajectories(demonstrations))
    if len(trans) == 0:
        raise DatasetError("no demonstrations: 0 transitions")
    obs = np.asarray(trans.obs)
    acts = np.asarray(trans.acts, dtype=np.float32)
    if observation_space is not None:
        shape = tuple(observation_space.shape or ())
        if obs.shape[1:] != shape:
            raise DatasetError(
                f"demonstration observations have shape {obs.shape[1:]} but the observation "
                f"space is {observation_space}; use demos of the same environment"
            )
    if action_space is not None:
        if not isinstance(action_space, gym.spaces.Box):
            raise DatasetError(f"only Box action spaces are supported, got {action_space}")
        if acts.shape[1:] != action_space.shape:
            raise DatasetError(
                f"demonstration actions have shape {acts.shape[1:]} but the action space is "
                f"{action_space}; use demos of the same environment"
            )
        if check_action_bounds:
            low, high = action_space.low, action_space.high
            excess = np.maximum(acts - high, low - acts).max()
            if excess > 1e-5:
                raise DatasetError(
                    f"demonstration actions leave the action space {action_space} by up to "
                    f"{excess:.3g}; clip or rescale them to the box first"
                )
            acts = np.clip(acts, low, high)
    return Transitions(
        obs=obs, acts=acts, next_obs=np.asarray(trans.next_obs), dones=np.asarray(trans.dones),
        rews=trans.rews, infos=None,
    )


def obs_statistics(obs: np.ndarray, min_std: float = MIN_STD) -> tuple[list, list]:
    """Mean and (floored) std of ``obs (N, obs_dim)``, as lists for policy kwargs."""
    obs = np.asarray(obs, dtype=np.float64)
    return obs.mean(axis=0).tolist(), np.maximum(obs.std(axis=0), min_std).tolist()


class ObsNormalizer(BaseFeaturesExtractor):
    """Features extractor ``(obs - mean) / std`` with fixed statistics (e.g. the experts').

    The statistics are buffers of the module and constructor arguments of the policy, so they
    are saved and restored by SB3's own save/load.

    Args:
        observation_space: ``Box`` of shape ``(obs_dim,)``.
        mean: ``(obs_dim,)``; default zeros.
        std: ``(obs_dim,)``, positive; default ones.
        clip: clip the normalised features to ``[-clip, clip]`` (None: no clip).
    """

    def __init__(self, observation_space: gym.spaces.Box, mean: Sequence[float] | None = None,
                 std: Sequence[float] | None = None, clip: float | None = 10.0) -> None:
        if not isinstance(observation_space, gym.spaces.Box) or len(observation_space.shape) != 1:
            raise TypeError(
                f"ObsNormalizer needs a 1-D Box observation space, got {observation_space}"
            )
        dim = int(observation_space.shape[0])
        super().__init__(observation_space, features_dim=dim)
        mean_t = th.zeros(dim) if mean is None else th.as_tensor(mean, dtype=th.float32)
        std_t = th.ones(dim) if std is None else th.as_tensor(std, dtype=th.float32)
        if mean_t.shape != (dim,) or std_t.shape != (dim,):
            raise ValueError(
                f"ObsNormalizer mean and std must have shape ({dim},), got {tuple(mean_t.shape)} "
                f"and {tuple(std_t.shape)}"
            )
        if not bool((std_t > 0).all()):
            raise ValueError("ObsNormalizer std must be positive in every entry")
        self.register_buffer("mean", mean_t.reshape(dim))
        self.register_buffer("std", std_t.reshape(dim))
        self.clip = clip

    def forward(self, observations: th.Tensor) -> th.Tensor:
        """``observations (B, obs_dim)`` -> normalised ``(B, obs_dim)``."""
        z = (observations.float() - self.mean) / self.std
        return z if self.clip is None else z.clamp(-self.clip, self.clip)


def normalizer_kwargs(obs: np.ndarray) -> dict[str, Any]:
    """``policy_kwargs`` entries that make an SB3 policy normalise by ``obs (N, obs_dim)``."""
    mean, std = obs_statistics(obs)
    return {"features_extractor_class": ObsNormalizer,
            "features_extractor_kwargs": {"mean": mean, "std": std}}


class Standardizer(nn.Module):
    """``x (B, D) -> clip((x - mean) / std, -clip, clip)`` with the statistics as buffers.

    Args:
        dim: ``D``.
        clip: bound of the normalised values (None: no clip).
    """

    def __init__(self, dim: int, clip: float | None = 10.0) -> None:
        super().__init__()
        self.register_buffer("mean", th.zeros(int(dim)))
        self.register_buffer("std", th.ones(int(dim)))
        self.clip = clip

    def set_statistics(self, x: np.ndarray, min_std: float = MIN_STD) -> None:
        """Normalise by the mean / (floored) std of ``x (N, D)``."""
        mean, std = obs_statistics(x, min_std=min_std)
        self.mean.copy_(th.as_tensor(mean))
        self.std.copy_(th.as_tensor(std))

    def forward(self, x: th.Tensor) -> th.Tensor:
        z = (x - self.mean) / self.std
        return z if self.clip is None else z.clamp(-self.clip, self.clip)


class TransitionStandardizer(nn.Module):
    """Normalises a transition's state and its step: ``s -> (s - m) / sd``,
    ``(s, s') -> (s' - s - dm) / dsd`` (statistics of the data given to :meth:`set_statistics`).

    Args:
        obs_dim: observation size.
    """

    def __init__(self, obs_dim: int) -> None:
        super().__init__()
        self.state = Standardizer(obs_dim)
        self.step = Standardizer(obs_dim)

    def set_statistics(self, obs: np.ndarray, next_obs: np.ndarray) -> None:
        """Statistics of ``obs (N, obs_dim)`` and of the steps ``next_obs - obs``."""
        self.state.set_statistics(obs, min_std=1e-3)
        self.step.set_statistics(np.asarray(next_obs) - np.asarray(obs), min_std=1e-4)

    def forward(self, obs: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        """``[(s - m) / sd, (s' - s - dm) / dsd]``, ``(B, 2 obs_dim)``."""
        return th.cat([self.state(obs), self.step(next_obs - obs)], dim=1)


LossFn = Callable[[], tuple[th.Tensor, dict[str, float]]]
"""A fresh loss on a fresh batch, with statistics to report: ``() -> (loss, stats)``."""


def optimize(module: nn.Module, optimizer: th.optim.Optimizer, loss_fn: LossFn, n_steps: int
             ) -> list[dict[str, float]]:
    """``n_steps`` optimiser steps on ``loss_fn()`` with ``module`` in training mode, then
    eval mode.

    Returns:
        Each step's statistics (computed before that step's update).
    """
    history = []
    module.train()
    for _ in range(int(n_steps)):
        loss, stats = loss_fn()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        history.append(stats)
    module.eval()
    return history


def seed_everything(seed: int) -> np.random.Generator:
    """Seed Python, numpy and torch; return a fresh ``np.random.Generator(seed)``."""
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - seeds libraries that use the global RNG
    th.manual_seed(seed)
    return np.random.default_rng(seed)
