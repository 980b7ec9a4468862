"""Behaviour cloning (as ``imitation``'s ``bc.BC``) with an SB3 ``ActorCriticPolicy``.

Loss per batch (the same terms as ``imitation``)::

    loss = -mean log pi(a_e | s_e) - ent_weight * mean H(pi(. | s_e)) + l2_weight * ||theta||^2 / 2

The policy is a diagonal Gaussian whose mean network is what ``predict(obs,
deterministic=True)`` returns (clipped to the action space by SB3); demonstration actions are
taken to lie inside the action space (checked). Observations are normalised inside the policy by
the demonstrations' mean and std (:class:`~baselines.common.ObsNormalizer`), so the saved policy
needs nothing else to run.

Example:
    >>> import acgym.datasets as d
    >>> from baselines.bc import BC
    >>> ds = d.load("acil/maze2d-expert-v0")
    >>> bc = BC(ds.observation_space, ds.action_space, ds, seed=0)
    >>> stats = bc.train(n_epochs=1)
    >>> action, _ = bc.policy.predict(ds[0].obs[0], deterministic=True)
    >>> action.shape
    (2,)
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.utils import get_device

from baselines.common import as_transitions, normalizer_kwargs

#: Default network of the BC policy (separate pi and vf towers of this shape, ReLU).
DEFAULT_NET_ARCH = (256, 256)


def default_policy_kwargs(obs: np.ndarray | None = None) -> dict[str, Any]:
    """``ActorCriticPolicy`` kwargs used when none are given.

    Args:
        obs: ``(N, obs_dim)`` observations to normalise by (None: no normaliser).
    """
    kwargs: dict[str, Any] = {"net_arch": list(DEFAULT_NET_ARCH), "activation_fn": th.nn.ReLU,
                              "log_std_init": -1.0}
    if obs is not None:
        kwargs.update(normalizer_kwargs(obs))
    return kwargs


class BC:
    """Behaviour cloning of demonstrations into an SB3 ``ActorCriticPolicy``.

    Args:
        observation_space: the env's ``Box`` observation space ``(obs_dim,)``.
        action_space: the env's ``Box`` action space ``(act_dim,)``.
        demonstrations: ``Transitions``, a list of ``Trajectory``, a ``Dataset``, a dataset id
            or a path.
        policy_kwargs: extra ``ActorCriticPolicy`` kwargs, merged over
            :func:`default_policy_kwargs` (net ``[256, 256]`` ReLU, ``log_std_init=-1``,
            observation normaliser fit on the demos; pass your own ``features_extractor_class``
            and ``features_extractor_kwargs`` to replace it).
        batch_size: transitions per gradient step (capped at the number of demos).
        lr: Adam learning rate.
        ent_weight: weight of the entropy bonus.
        l2_weight: weight of ``||theta||^2 / 2``.
        obs_noise: std of the Gaussian noise added to each training batch's observations, in
            units of the demos' per-dimension std (0: none). A regulariser for small demo
            sets: the policy sees states near, not only on, the demonstrated ones.
        device: torch device (``"auto"``: CUDA if available).
        seed: seeds the policy initialisation and the batch order.
        logger: an SB3 ``Logger`` to record ``bc/*`` keys (optional).

    Raises:
        DatasetError: demonstrations that do not fit the spaces.
        ValueError: bad hyperparameters.
    """

    def __init__(
        self,
        observation_space: gym.spaces.Box,
        action_space: gym.spaces.Box,
        demonstrations: Any,
        *,
        policy_kwargs: dict[str, Any] | None = None,
        batch_size: int = 256,
        lr: float = 1e-3,
        ent_weight: float = 1e-3,
        l2_weight: float = 0.0,
        obs_noise: float = 0.0,
        device: str | th.device = "auto",
        seed: int = 0,
        logger: Logger | None = None,
    ) -> None:
        if not isinstance(action_space, gym.spaces.Box):
            raise TypeError(f"BC needs a Box action space, got {action_space}")
        if int(batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if lr <= 0:
            raise ValueError(f"lr must be > 0, got {lr}")
        if ent_weight < 0 or l2_weight < 0:
            raise ValueError(
                f"ent_weight and l2_weight must be >= 0, got {ent_weight} and {l2_weight}"
            )
        if not np.isfinite(obs_noise) or obs_noise < 0:
            raise ValueError(f"obs_noise must be a finite number >= 0, got {obs_noise}")
        self.observation_space = observation_space
        self.action_space = action_space
        self.batch_size = int(batch_size)
        self.lr = float(lr)
        self.ent_weight = float(ent_weight)
        self.l2_weight = float(l2_weight)
        self.obs_noise = float(obs_noise)
        self.device = get_device(device)
        self.seed = int(seed)
        self.logger = logger
        self._rng = th.Generator().manual_seed(self.seed)
        self.set_demonstrations(demonstrations)

        kwargs = default_policy_kwargs(self.transitions.obs)
        kwargs.update(policy_kwargs or {})
        self.policy_kwargs = kwargs
        th.manual_seed(self.seed)
        self.policy = ActorCriticPolicy(
            observation_space, action_space, lr_schedule=lambda _: self.lr, **kwargs
        ).to(self.device)
        self.optimizer = self.policy.optimizer
        self.n_batches_trained = 0
        self.history: dict[str, list[float]] = {}

    # --------------------------------------------------------------- data
    def set_demonstrations(self, demonstrations: Any) -> None:
        """Replace the demonstrations (the policy and its normaliser are kept).

        Args:
            demonstrations: as in the constructor.
        """
        self.transitions = as_transitions(demonstrations, self.observation_space,
                                          self.action_space)
        self._obs = th.as_tensor(self.transitions.obs, dtype=th.float32, device=self.device)
        self._acts = th.as_tensor(self.transitions.acts, dtype=th.float32, device=self.device)
        self._obs_std = th.clamp(self._obs.std(dim=0, unbiased=False), min=1e-8) \
            if self._obs.shape[0] > 1 else th.ones_like(self._obs[0])

    @property
    def n_demos(self) -> int:
        """Number of demonstration transitions ``N``."""
        return int(self._obs.shape[0])

    # --------------------------------------------------------------- loss
    def loss(self, obs: th.Tensor, acts: th.Tensor) -> tuple[th.Tensor, dict[str, float]]:
        """BC loss on one batch.

        Args:
            obs: ``(B, obs_dim)``.
            acts: ``(B, act_dim)``.

        Returns:
            The scalar loss and its terms (``loss``, ``neglogp``, ``entropy``, ``ent_loss``,
            ``l2_norm``, ``l2_loss``, ``mse`` of the deterministic action).
        """
        dist = self.policy.get_distribution(obs)
        log_prob = dist.log_prob(acts)
        entropy = dist.entropy()
        neglogp = -log_prob.mean()
        ent = entropy.mean() if entropy is not None else th.zeros((), device=obs.device)
        ent_loss = -self.ent_weight * ent
        l2_norm = sum(th.sum(th.square(w)) for w in self.policy.parameters()) / 2
        l2_loss = self.l2_weight * l2_norm
        loss = neglogp + ent_loss + l2_loss
        with th.no_grad():
            mean_action = dist.mode()
            mse = th.mean(th.square(mean_action - acts))
        terms = {"loss": loss, "neglogp": neglogp, "entropy": ent, "ent_loss": ent_loss,
                 "l2_norm": l2_norm, "l2_loss": l2_loss, "mse": mse}
        terms = {key: float(th.as_tensor(v).detach()) for key, v in terms.items()}
        return loss, terms

    def action_mse(self, transitions: Any = None) -> float:
        """Mean squared error of ``predict(deterministic=True)`` against demo actions.

        Args:
            transitions: demos to score (default the training demos); actions clipped to the
                action space like the policy's.
        """
        if transitions is None:
            obs, acts = self.transitions.obs, self.transitions.acts
        else:
            t = as_transitions(transitions, self.observation_space, self.action_space)
            obs, acts = t.obs, t.acts
        pred, _ = self.policy.predict(obs, deterministic=True)
        return float(np.mean(np.square(pred - acts)))

    # --------------------------------------------------------------- train
    def train(
        self,
        n_epochs: int | None = None,
        n_batches: int | None = None,
        progress: bool = False,
        log_every: int = 100,
        on_epoch_end: Callable[[], Any] | None = None,
    ) -> dict[str, np.ndarray]:
        """Train for ``n_epochs`` passes over the demos or ``n_batches`` gradient steps.

        Exactly one of ``n_epochs`` and ``n_batches`` must be given. Each epoch visits the demos
        in a new random order (``torch.Generator`` seeded by ``seed``) in batches of
        ``min(batch_size, N)``; the last, smaller batch of an epoch is dropped.

        Args:
            n_epochs: passes over the demonstrations.
            n_batches: gradient steps.
            progress: print a line every ``log_every`` batches.
            log_every: batches between logger records / progress lines.
            on_epoch_end: called with no arguments after each epoch (as ``imitation``);
                returning ``False`` stops training.

        Returns:
            Per-batch histories of this call: ``loss``, ``neglogp``, ``entropy``, ``ent_loss``,
            ``l2_norm``, ``l2_loss``, ``mse``, each ``(n_batches,)``.

        Raises:
            ValueError: neither or both of ``n_epochs`` / ``n_batches``, or non-positive.
        """
        if (n_epochs is None) == (n_batches is None):
            raise ValueError(
                f"give exactly one of n_epochs and n_batches, got n_epochs={n_epochs}, "
                f"n_batches={n_batches}"
            )
        total = n_epochs if n_epochs is not None else n_batches
        if int(total) < 1:
            raise ValueError(f"n_epochs / n_batches must be >= 1, got {total}")
        if int(log_every) < 1:
            raise ValueError(f"log_every must be >= 1, got {log_every}")
        n = self.n_demos
        bs = min(self.batch_size, n)
        per_epoch = n // bs
        budget = int(n_batches) if n_batches is not None else int(n_epochs) * per_epoch
        out: dict[str, list[float]] = {}
        self.policy.set_training_mode(True)
        done, epoch = 0, 0
        while done < budget:
            order = th.randperm(n, generator=self._rng).to(self.device)
            for k in range(per_epoch):
                if done >= budget:
                    break
                idx = order[k * bs:(k + 1) * bs]
                loss, terms = self.loss(self._noisy(self._obs[idx]), self._acts[idx])
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                done += 1
                self.n_batches_trained += 1
                for key, value in terms.items():
                    out.setdefault(key, []).append(value)
                if done % log_every == 0 or done == budget:
                    self._record(terms, epoch, progress)
            epoch += 1
            if on_epoch_end is not None and done <= budget and on_epoch_end() is False:
                break
        self.policy.set_training_mode(False)
        for key, values in out.items():
            self.history.setdefault(key, []).extend(values)
        return {key: np.asarray(values) for key, values in out.items()}

    def _noisy(self, obs: th.Tensor) -> th.Tensor:
        """``obs`` ``(B, obs_dim)`` plus ``obs_noise``-scaled Gaussian noise (seeded)."""
        if self.obs_noise == 0.0:
            return obs
        noise = th.randn(obs.shape, generator=self._rng).to(self.device)
        return obs + self.obs_noise * self._obs_std * noise

    def _record(self, terms: dict[str, float], epoch: int, progress: bool) -> None:
        if self.logger is not None:
            for key, value in terms.items():
                self.logger.record(f"bc/{key}", value)
            self.logger.record("bc/epoch", epoch)
            self.logger.record("bc/batch", self.n_batches_trained)
            self.logger.dump(self.n_batches_trained)
        if progress:
            print(f"bc batch {self.n_batches_trained} epoch {epoch}: loss {terms['loss']:.4f} "
                  f"neglogp {terms['neglogp']:.4f} mse {terms['mse']:.4f}", flush=True)

    # --------------------------------------------------------------- io
    def save(self, path: str | os.PathLike) -> None:
        """Save the policy with SB3's ``policy.save`` (load with :meth:`load_policy`)."""
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        self.policy.save(os.fspath(path))

    @staticmethod
    def load_policy(path: str | os.PathLike, device: str | th.device = "auto") -> ActorCriticPolicy:
        """Load a policy saved by :meth:`save` (``ActorCriticPolicy.load``)."""
        return ActorCriticPolicy.load(os.fspath(path), device=device)
