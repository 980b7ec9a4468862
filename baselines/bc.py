"""Behaviour cloning (as ``imitation``'s ``bc.BC``) with an SB3 ``ActorCriticPolicy``.

Loss per batch (the same terms as ``imitation``)::

    loss = -mean log pi(a_e | s_e) - ent_weight * mean H(pi(. | s_e)) + l2_weight * ||theta||^2 / 2

The policy is a diagonal Gaussian whose mean network is what ``predict(obs,
deterministic=True)`` returns (clipped to the action space by SB3); demonstration actions are
taken to lie inside the action space (checked). Observations are normalised inside the policy by
the demonstrations' mean and std (:class:`~baselines.common.ObsNormalizer`), so the saved policy
needs nothing else to run.

BC has the learners' shape (:mod:`baselines.learner`): ``learn(total_timesteps)`` counts
*gradient steps* (BC never steps an env; its ``env`` only gives the spaces and, for evaluation,
a copy of the constrained env), and the callback is called after every gradient step.
``train(n_epochs=... | n_batches=...)`` is the lower-level loop. Batches run through the
demos epoch by epoch, each epoch a new seeded order; a call that ends inside an epoch leaves the
rest of it to the next call, so ``learn(a); learn(b)`` gives what ``learn(a + b)`` gives.

Example:
    >>> import acgym.datasets as d
    >>> from baselines.bc import BC
    >>> ds = d.load("acil/maze2d-expert-v0")
    >>> bc = BC("M+B", ds, seed=0).learn(200)          # 200 gradient steps
    >>> action, _ = bc.predict(ds[0].obs[0], deterministic=True)
    >>> action.shape
    (2,)
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.policies import ActorCriticPolicy

from baselines.common import as_transitions, load_demonstrations, normalizer_kwargs
from baselines.learner import Learner
from baselines.settings import SettingsError, at_least, non_negative, positive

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


class BC(Learner):
    """Behaviour cloning of demonstrations into an SB3 ``ActorCriticPolicy``.

    Args:
        env: whose spaces the policy fits: an ACIL task id or label, a registered Gymnasium id
            or an env instance (never stepped). The older form ``BC(observation_space,
            action_space, demonstrations, ...)`` is accepted too (then there is no env to
            evaluate in unless the evaluation is given one).
        demonstrations: ``Transitions``, a list of ``Trajectory``, a ``Dataset``, a dataset id
            or a path.
        seed: seeds the policy initialisation, the batch order and the observation noise.
        constraint: the constraint of evaluation copies of ``env`` (as the online learners).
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
        log_every: gradient steps between ``bc/*`` logger records in ``learn``.
        device: torch device (``"auto"``: CUDA if available).
        logger: an SB3 ``Logger`` to record ``bc/*`` keys (default: ``log_dir``'s, or none).
        log_dir: folder of ``progress.csv`` and TensorBoard events (None: nothing written).
        log_formats: SB3 logger formats.
        verbose: 1 also prints the logger's table.

    Raises:
        DatasetError: demonstrations that do not fit the spaces.
        SettingsError: bad settings.
    """

    timestep_unit = "gradient steps"
    callback_unit = "gradient step"

    def __init__(
        self,
        env: Any,
        demonstrations: Any,
        *legacy: Any,
        seed: int = 0,
        constraint: Any = None,
        policy_kwargs: dict[str, Any] | None = None,
        batch_size: int = 256,
        lr: float = 1e-3,
        ent_weight: float = 1e-3,
        l2_weight: float = 0.0,
        obs_noise: float = 0.0,
        log_every: int = 100,
        device: str | th.device = "auto",
        logger: Logger | None = None,
        log_dir: str | os.PathLike | None = None,
        log_formats: Sequence[str] = ("csv", "tensorboard"),
        verbose: int = 0,
    ) -> None:
        at_least("BC", 1, batch_size=batch_size, log_every=log_every)
        positive("BC", lr=lr)
        non_negative("BC", ent_weight=ent_weight, l2_weight=l2_weight)
        if not isinstance(obs_noise, (int, float)) or not np.isfinite(obs_noise) \
                or obs_noise < 0:
            raise SettingsError(f"BC: obs_noise must be a finite number >= 0, got {obs_noise!r}")
        if isinstance(env, gym.spaces.Space):
            if len(legacy) != 1 or not isinstance(demonstrations, gym.spaces.Space):
                raise SettingsError("BC(observation_space, action_space, demonstrations) takes "
                                    "both spaces and the demonstrations; or use BC(env, "
                                    "demonstrations)")
            spaces, demonstrations, env = (env, demonstrations), legacy[0], None
        elif legacy:
            raise SettingsError(f"BC takes (env, demonstrations) and keyword settings, got "
                                f"{len(legacy)} more positional argument(s)")
        else:
            spaces = None
        self._setup(env, seed=seed, constraint=constraint, device=device, log_dir=log_dir,
                    log_formats=log_formats, verbose=verbose)
        if logger is not None:
            self.logger = logger
        observation_space, action_space = spaces or self.env_source.spaces()
        if not isinstance(action_space, gym.spaces.Box):
            raise SettingsError(f"BC needs a Box action space, got {action_space}")
        self.observation_space, self.action_space = observation_space, action_space
        self.batch_size = int(batch_size)
        self.lr = float(lr)
        self.ent_weight = float(ent_weight)
        self.l2_weight = float(l2_weight)
        self.obs_noise = float(obs_noise)
        self.log_every = int(log_every)
        self._rng = th.Generator().manual_seed(self.seed)
        demonstrations = load_demonstrations(demonstrations)
        self.set_demonstrations(demonstrations)
        self.expert_trajectories = None if hasattr(demonstrations, "obs") else \
            demonstrations
        kwargs = default_policy_kwargs(self.transitions.obs)
        kwargs.update(policy_kwargs or {})
        self.policy_kwargs = kwargs
        th.manual_seed(self.seed)
        self._policy = ActorCriticPolicy(
            observation_space, action_space, lr_schedule=lambda _: self.lr, **kwargs
        ).to(self.device)
        self.optimizer = self._policy.optimizer
        self.n_batches_trained = 0
        self.epochs_trained = 0
        self.history: dict[str, list[float]] = {}

    @property
    def policy(self) -> ActorCriticPolicy:
        """The ``ActorCriticPolicy``."""
        return self._policy

    @property
    def checkpoint(self) -> ActorCriticPolicy:
        """The policy (saved by :meth:`save_policy` with SB3's ``policy.save``)."""
        return self._policy

    @property
    def num_timesteps(self) -> int:
        """Gradient steps taken so far."""
        return self.n_batches_trained

    @property
    def env_steps(self) -> int:
        """0: BC never steps an env."""
        return 0

    @property
    def batches_per_epoch(self) -> int:
        """Gradient steps of one pass over the demos: ``N // min(batch_size, N)``."""
        return self.n_demos // min(self.batch_size, self.n_demos)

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
        self._order: th.Tensor | None = None  # the current epoch's order (a new epoch next)
        self._order_pos = 0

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

        Exactly one of ``n_epochs`` and ``n_batches`` must be given (``n_epochs`` is
        ``n_epochs * batches_per_epoch`` gradient steps). Each epoch visits the demos in a new
        random order (``torch.Generator`` seeded by ``seed``) in batches of
        ``min(batch_size, N)``; the last, smaller batch of an epoch is dropped; a call that
        stops inside an epoch leaves the rest of it to the next call.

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
            SettingsError: neither or both of ``n_epochs`` / ``n_batches``, or non-positive.
        """
        if (n_epochs is None) == (n_batches is None):
            raise SettingsError(
                f"BC.train: give exactly one of n_epochs and n_batches, got n_epochs={n_epochs}, "
                f"n_batches={n_batches}"
            )
        if n_batches is not None:
            at_least("BC.train", 1, n_batches=n_batches)
        else:
            at_least("BC.train", 1, n_epochs=n_epochs)
        at_least("BC.train", 1, log_every=log_every)
        budget = int(n_batches) if n_batches is not None else int(n_epochs) * \
            self.batches_per_epoch
        return self._run(budget, log_every=int(log_every), progress=progress,
                         on_epoch_end=on_epoch_end)

    def _learn(self, target: int, callback: Any) -> None:
        self._run(target - self.n_batches_trained, log_every=self.log_every, callback=callback)

    def _run(self, budget: int, *, log_every: int, progress: bool = False,
             on_epoch_end: Callable[[], Any] | None = None, callback: Any = None
             ) -> dict[str, np.ndarray]:
        """``budget`` gradient steps (fewer if ``on_epoch_end`` or ``callback.on_step``
        returns False); the per-batch histories of this call."""
        n = self.n_demos
        bs = min(self.batch_size, n)
        per_epoch = n // bs
        out: dict[str, list[float]] = {}
        self._policy.set_training_mode(True)
        done = 0
        try:
            while done < budget:
                if self._order is None or self._order_pos >= per_epoch:
                    self._order = th.randperm(n, generator=self._rng).to(self.device)
                    self._order_pos = 0
                k = self._order_pos
                idx = self._order[k * bs:(k + 1) * bs]
                loss, terms = self.loss(self._noisy(self._obs[idx]), self._acts[idx])
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                self._order_pos += 1
                done += 1
                self.n_batches_trained += 1
                for key, value in terms.items():
                    out.setdefault(key, []).append(value)
                if done % log_every == 0 or done == budget:
                    self._record(terms, progress)
                if callback is not None and not callback.on_step():
                    break
                if self._order_pos >= per_epoch:
                    self.epochs_trained += 1
                    if on_epoch_end is not None and on_epoch_end() is False:
                        break
        finally:
            self._policy.set_training_mode(False)
        for key, values in out.items():
            self.history.setdefault(key, []).extend(values)
        return {key: np.asarray(values) for key, values in out.items()}

    def _noisy(self, obs: th.Tensor) -> th.Tensor:
        """``obs`` ``(B, obs_dim)`` plus ``obs_noise``-scaled Gaussian noise (seeded)."""
        if self.obs_noise == 0.0:
            return obs
        noise = th.randn(obs.shape, generator=self._rng).to(self.device)
        return obs + self.obs_noise * self._obs_std * noise

    def _record(self, terms: dict[str, float], progress: bool) -> None:
        if self.logger is not None:
            for key, value in terms.items():
                self.logger.record(f"bc/{key}", value)
            self.logger.record("bc/epoch", self.epochs_trained)
            self.logger.record("bc/batch", self.n_batches_trained)
            self.logger.dump(self.n_batches_trained)
        if progress:
            print(f"bc batch {self.n_batches_trained} epoch {self.epochs_trained}: loss "
                  f"{terms['loss']:.4f} neglogp {terms['neglogp']:.4f} mse {terms['mse']:.4f}",
                  flush=True)

    # --------------------------------------------------------------- io
    @classmethod
    def _load_checkpoint(cls, path: str, device: Any) -> ActorCriticPolicy:
        return ActorCriticPolicy.load(path, device=device)

    @classmethod
    def load_policy(cls, path: str | os.PathLike, device: str | th.device = "auto"
                    ) -> ActorCriticPolicy:
        """The policy saved by :meth:`save_policy` (``ActorCriticPolicy.load``), or that of a
        whole BC saved by :meth:`save`."""
        return super().load_policy(path, device=device)

    def _set_device(self, device: th.device) -> None:
        super()._set_device(device)
        self._obs, self._acts = self._obs.to(device), self._acts.to(device)
        self._obs_std = self._obs_std.to(device)
        if self._order is not None:
            self._order = self._order.to(device)

    def get_env(self) -> None:
        """None: BC has no training env."""
        return None

    def close(self) -> None:
        """Close the logger."""
        if self.logger is not None:
            self.logger.close()
