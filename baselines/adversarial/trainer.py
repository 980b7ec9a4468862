"""The :class:`AdversarialTrainer`: the generator / discriminator loop GAIL, GAIfO, AIRL share.

An :class:`AdversarialTrainer` holds

* an SB3 generator (PPO by default, SAC as an option) that acts in the task's constrained env
  (projection wrapper), so every executed action is feasible;
* a reward net (:class:`RewardNet`) read by the discriminator;
* a :class:`RewardVecEnvWrapper` that replaces the env reward by the learned one (the true
  reward stays in ``info["original_env_rew"]``) and buffers the generator's transitions
  ``(s, a_applied, s', done)`` for the discriminator;
* the expert transitions (demonstrations).

Training alternates rounds: the generator learns for ``gen_train_timesteps`` env steps on the
current learned reward, then the discriminator takes ``n_disc_updates_per_round`` Adam steps on
binary cross-entropy between expert batches (label 1) and the newest generator samples
(label 0). Subclasses (GAIL, GAIfO, AIRL) supply only the discriminator logits
(:meth:`AdversarialTrainer.logits_expert_is_high`) and the reward net.

The action the discriminator sees for generator samples is the *applied* action
(``info["acgym"]["applied_action"]``, after projection), the action the simulator executed.
"""
from __future__ import annotations

import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from torch.nn import functional as F

from baselines.adversarial.networks import (
    RewardNet,
    bce_disc_loss,
    policy_log_prob,
)
from baselines.adversarial.reward_wrapper import RewardVecEnvWrapper
from baselines.common import normalizer_kwargs
from baselines.envs import make_vec_env
from baselines.learner import Learner
from baselines.settings import (
    SettingsError,
    at_least,
    check_expert_actions,
    check_sb3_kwargs,
    positive,
)

GENERATORS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}

#: Generator defaults (on top of SB3's) chosen for a 50K-step budget.
GEN_DEFAULTS: dict[str, dict[str, Any]] = {
    "ppo": {"n_steps": 1024, "batch_size": 64, "n_epochs": 10, "learning_rate": 3e-4,
            "gamma": 0.99, "gae_lambda": 0.95, "ent_coef": 0.0},
    "sac": {"learning_starts": 1000, "batch_size": 256, "learning_rate": 3e-4,
            "buffer_size": 100_000},
}


class _StopAtCap(BaseCallback):
    """Stops an off-policy ``learn`` that would pass the env-step cap.

    SB3 collects ``train_freq`` steps before each update without looking at its budget; this
    stops a collection that reaches ``cap`` before its end (that step is then neither stored
    nor trained on, as SB3 does when a callback stops it). A collection that ends at ``cap``
    is left to finish, so the last step is stored and trained on.
    """

    def __init__(self, venv: RewardVecEnvWrapper, cap: int) -> None:
        super().__init__()
        self.venv, self.cap = venv, cap

    def _on_step(self) -> bool:
        if self.venv.env_steps < self.cap:
            return True
        from stable_baselines3.common.utils import should_collect_more_steps

        return not should_collect_more_steps(self.locals["train_freq"],
                                             self.locals["num_collected_steps"],
                                             self.locals["num_collected_episodes"])


class AdversarialTrainer(Learner):
    """Base of GAIL, GAIfO and AIRL: an SB3 generator against a discriminator.

    ``learn(total_timesteps)`` runs rounds (``gen_train_timesteps`` generator env steps, then
    ``n_disc_updates_per_round`` discriminator steps) while a whole round fits; the callback is
    called once per round.

    Args:
        env: an ACIL task id or label, a registered Gymnasium id or an env instance; the
            generator acts in it behind the constraint wrapper (projection).
        demonstrations: expert or surrogate demos (``Dataset``, trajectories, ``Transitions``,
            an id or a path). Their actions are read only by discriminators that use actions.
        seed: seeds the envs, generator, discriminator and batches.
        constraint: a constraint to enforce on ``env`` (``ActionConstraintWrapper``).
        reward_net: the discriminator's net (default from :meth:`default_reward_net`).
        gen_algo: ``"ppo"`` (default), ``"sac"``, an SB3 algorithm class, or a built algorithm
            (its env is replaced by the reward-wrapped one).
        gen_kwargs: kwargs of the generator class, over :data:`GEN_DEFAULTS`.
        policy_kwargs: generator policy kwargs (default: net ``[64, 64]`` and an observation
            normaliser fit on the demos).
        n_envs: parallel envs (``DummyVecEnv``; 1 with an env instance).
        gen_train_timesteps: env steps per round (default: PPO ``n_steps * n_envs``, SAC 1000).
        n_disc_updates_per_round: discriminator steps per round.
        demo_batch_size: expert samples (and as many generator samples) per discriminator step.
        disc_lr: discriminator Adam learning rate.
        gen_replay_buffer_capacity: newest generator transitions the discriminator draws from
            (default ``gen_train_timesteps``).
        expert_actions: ``"raw"`` (default) or ``"projected"`` demo actions for the
            discriminator (:func:`~baselines.settings.check_expert_actions`).
        log_dir: folder for ``progress.csv`` and TensorBoard events (None: nothing written).
        log_formats: SB3 logger formats.
        device: torch device.
        verbose: 1 also prints the logger's table.

    Raises:
        DatasetError: demos that do not fit the env's spaces.
        SettingsError: bad settings (``UnknownSettingError``: an unknown keyword, also inside
            ``gen_kwargs`` / ``policy_kwargs``).
    """

    #: Whether :meth:`logits_expert_is_high` needs ``log pi(a|s)`` (AIRL).
    needs_log_prob = False
    #: Whether the discriminator reads actions (GAIfO's does not).
    uses_expert_actions = True
    callback_unit = "round"

    def __init__(
        self,
        env: Any,
        demonstrations: Any,
        *,
        seed: int = 0,
        constraint: Any = None,
        reward_net: RewardNet | None = None,
        gen_algo: str | type[BaseAlgorithm] | BaseAlgorithm = "ppo",
        gen_kwargs: dict[str, Any] | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        n_envs: int = 1,
        gen_train_timesteps: int | None = None,
        n_disc_updates_per_round: int = 4,
        demo_batch_size: int = 256,
        disc_lr: float = 3e-4,
        gen_replay_buffer_capacity: int | None = None,
        expert_actions: str = "raw",
        log_dir: str | os.PathLike | None = None,
        log_formats: Sequence[str] = ("csv", "tensorboard"),
        device: str | th.device = "auto",
        verbose: int = 0,
    ) -> None:
        owner = type(self).__name__
        at_least(owner, 1, n_envs=n_envs, n_disc_updates_per_round=n_disc_updates_per_round,
                 demo_batch_size=demo_batch_size)
        positive(owner, disc_lr=disc_lr)
        if gen_train_timesteps is not None:
            at_least(owner, 1, gen_train_timesteps=gen_train_timesteps)
        if gen_replay_buffer_capacity is not None:
            at_least(owner, 1, gen_replay_buffer_capacity=gen_replay_buffer_capacity)
        check_expert_actions(owner, expert_actions, self.uses_expert_actions)
        generator = resolve_generator(owner, gen_algo)
        if generator is not None:
            check_sb3_kwargs(owner, generator[0], gen_kwargs, policy_kwargs)
        self._setup(env, seed=seed, constraint=constraint, device=device, log_dir=log_dir,
                    log_formats=log_formats, verbose=verbose)
        venv = make_vec_env(self.env_source, n_envs=int(n_envs), seed=self.seed)
        self._set_demonstrations(demonstrations, venv.observation_space, venv.action_space,
                                 check_action_bounds=True, expert_actions=expert_actions)
        self._demo_t = {k: th.as_tensor(np.asarray(getattr(self.demos, k)),
                                        dtype=th.float32, device=self.device)
                        for k in ("obs", "acts", "next_obs", "dones")}
        self.demo_batch_size = int(demo_batch_size)
        self.n_disc_updates_per_round = int(n_disc_updates_per_round)

        self.reward_net = (reward_net if reward_net is not None
                           else self.default_reward_net(self.observation_space,
                                                        self.action_space))
        self.reward_net.set_obs_statistics(self.demos.obs)
        self.reward_net.to(self.device)
        self.disc_optimizer = th.optim.Adam(self.reward_net.parameters(), lr=disc_lr)

        self.gen_algo = self._make_generator(gen_algo, gen_kwargs, policy_kwargs, venv)
        if gen_train_timesteps is None:
            if isinstance(self.gen_algo, OnPolicyAlgorithm):
                gen_train_timesteps = self.gen_algo.n_steps * self.gen_algo.n_envs
            else:
                gen_train_timesteps = 1000
        self.gen_train_timesteps = int(gen_train_timesteps)
        capacity = gen_replay_buffer_capacity or self.gen_train_timesteps
        self.venv_wrapped = RewardVecEnvWrapper(venv, self.reward_fn, buffer_size=capacity)
        self.gen_algo.set_env(self.venv_wrapped)
        self.gen_algo.set_logger(self.logger)
        self.rounds = 0
        self.disc_history: list[dict[str, float]] = []
        self._t0: float | None = None

    # ----------------------------------------------------------------- construction
    def default_reward_net(self, observation_space, action_space) -> RewardNet:
        """The discriminator net when none is given (subclasses choose the inputs)."""
        raise NotImplementedError

    def _make_generator(self, gen_algo, gen_kwargs, policy_kwargs, venv) -> BaseAlgorithm:
        if isinstance(gen_algo, BaseAlgorithm):
            return gen_algo
        cls, defaults = resolve_generator(type(self).__name__, gen_algo)
        defaults.update(gen_kwargs or {})
        pk = {"net_arch": [64, 64] if cls is not SAC else [256, 256]}
        pk.update(normalizer_kwargs(self.demos.obs))
        pk.update(policy_kwargs or {})
        return cls("MlpPolicy", venv, policy_kwargs=pk, seed=self.seed, device=self.device,
                   verbose=0, **defaults)

    # ----------------------------------------------------------------- discriminator
    def logits_expert_is_high(self, state: th.Tensor, action: th.Tensor,
                              next_state: th.Tensor, done: th.Tensor,
                              log_policy_act_prob: th.Tensor | None) -> th.Tensor:
        """Discriminator logits ``(B,)``, high for expert-like samples (subclasses)."""
        raise NotImplementedError

    def _learned_reward(self, state, action, next_state, done) -> th.Tensor:
        """The generator's reward ``(B,)`` (default: ``-log(1 - D) = softplus(logit)``)."""
        log_pi = None
        if self.needs_log_prob:
            log_pi = policy_log_prob(self.gen_algo.policy, state, action)
        return F.softplus(self.logits_expert_is_high(state, action, next_state, done, log_pi))

    def reward_fn(self, obs: np.ndarray, acts: np.ndarray, next_obs: np.ndarray,
                  dones: np.ndarray) -> np.ndarray:
        """The :class:`~baselines.adversarial.reward_wrapper.RewardFn` given to the env wrapper:
        ``(n, ...)`` -> ``(n,)``."""
        t = [th.as_tensor(np.asarray(x), dtype=th.float32, device=self.device)
             for x in (obs, acts, next_obs, dones)]
        self.reward_net.eval()
        with th.no_grad():
            out = self._learned_reward(*t)
        return out.cpu().numpy()

    def _batch(self, n: int) -> tuple[dict[str, th.Tensor], dict[str, th.Tensor]]:
        idx = th.as_tensor(self.rng.integers(0, len(self.demos), size=n), device=self.device)
        expert = {k: v[idx] for k, v in self._demo_t.items()}
        gen_np = self.venv_wrapped.sample(n, self.rng)
        gen = {k: th.as_tensor(v, dtype=th.float32, device=self.device)
               for k, v in gen_np.items()}
        return expert, gen

    def disc_logits(self, batch: dict[str, th.Tensor]) -> th.Tensor:
        """Logits ``(B,)`` of a batch dict with ``obs, acts, next_obs, dones``."""
        log_pi = None
        if self.needs_log_prob:
            with th.no_grad():
                log_pi = policy_log_prob(self.gen_algo.policy, batch["obs"], batch["acts"])
        return self.logits_expert_is_high(batch["obs"], batch["acts"], batch["next_obs"],
                                          batch["dones"], log_pi)

    def disc_stats(self, n: int | None = None) -> dict[str, float]:
        """Discriminator loss and accuracies on a fresh batch, without updating.

        Args:
            n: expert (and generator) samples (default ``demo_batch_size``).
        """
        expert, gen = self._batch(n or self.demo_batch_size)
        self.reward_net.eval()
        with th.no_grad():
            return self._loss_and_stats(expert, gen)[1]

    def _loss_and_stats(self, expert, gen) -> tuple[th.Tensor, dict[str, float]]:
        return bce_disc_loss(self.disc_logits(expert), self.disc_logits(gen))

    def train_disc(self) -> dict[str, float]:
        """One discriminator Adam step on expert vs newest generator samples.

        Returns:
            ``disc_loss``, ``disc_acc`` (mean of the two class accuracies),
            ``disc_acc_expert``, ``disc_acc_gen``, ``disc_entropy`` (before the step).
        """
        expert, gen = self._batch(self.demo_batch_size)
        self.reward_net.train()
        loss, stats = self._loss_and_stats(expert, gen)
        self.disc_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.disc_optimizer.step()
        self.disc_history.append(stats)
        return stats

    # ----------------------------------------------------------------- generator
    @property
    def num_timesteps(self) -> int:
        """Env steps taken by the generator so far (evaluation excluded)."""
        return self.venv_wrapped.env_steps

    def _round_size(self, target: int) -> int:
        remaining = target - self.env_steps
        if isinstance(self.gen_algo, OnPolicyAlgorithm):
            rollout = self.gen_algo.n_steps * self.gen_algo.n_envs
            size = max(rollout, self.gen_train_timesteps // rollout * rollout)
            while size > remaining and size > rollout:
                size -= rollout
            return size if size <= remaining else 0
        n_envs = self.gen_algo.n_envs
        return min(self.gen_train_timesteps, remaining) // n_envs * n_envs

    def train_gen(self, n_steps: int, target: int | None = None) -> None:
        """Generator ``learn`` for ``n_steps`` env steps on the current learned reward (an
        off-policy generator stops at ``target`` env steps, default ``env_steps + n_steps``)."""
        cap = self.env_steps + int(n_steps) if target is None else int(target)
        callback = None if isinstance(self.gen_algo, OnPolicyAlgorithm) else _StopAtCap(
            self.venv_wrapped, cap)
        # log_interval: the trainer dumps the logger once per round itself
        self.gen_algo.learn(total_timesteps=n_steps, reset_num_timesteps=False,
                            callback=callback, progress_bar=False, log_interval=10**9)

    # ----------------------------------------------------------------- protocol
    @property
    def checkpoint(self) -> BaseAlgorithm:
        """The generator (saved by :meth:`save_policy` with its SB3 ``save``)."""
        return self.gen_algo

    def _learn(self, target: int, callback: Any) -> None:
        self._t0 = time.time() if self._t0 is None else self._t0
        while True:
            n = self._round_size(target)
            if n <= 0:
                break
            given = (self.venv_wrapped.learned_reward_sum, self.venv_wrapped.env_steps)
            self.train_gen(n, target)
            if self.venv_wrapped.env_steps > given[1]:
                self.logger.record("rollout/learned_rew_mean",
                                   (self.venv_wrapped.learned_reward_sum - given[0])
                                   / (self.venv_wrapped.env_steps - given[1]))
            for _ in range(self.n_disc_updates_per_round):
                stats = self.train_disc()
            self.rounds += 1
            for key, value in stats.items():
                self.logger.record(f"disc/{key}", value)
            true = self.venv_wrapped.episode_true_returns[-20:]
            if true:
                self.logger.record("rollout/true_ep_rew_mean", float(np.mean(true)))
            infos = list(self.gen_algo.ep_info_buffer or [])
            if infos:
                self.logger.record("rollout/ep_len_mean", float(np.mean([e["l"] for e in infos])))
            self.logger.record("time/env_steps", self.env_steps)
            self.logger.record("time/rounds", self.rounds)
            self.logger.record("time/fps", self.env_steps / max(time.time() - self._t0, 1e-9))
            keep_going = callback.on_step()
            self._dump_logs(self.env_steps)
            if not keep_going:
                break

    def set_logger(self, logger) -> None:
        """Record to ``logger`` (the generator too)."""
        self.logger = logger
        self.gen_algo.set_logger(logger)

    def get_env(self) -> RewardVecEnvWrapper:
        """The generator's (reward-wrapped) VecEnv."""
        return self.venv_wrapped

    def _device_holders(self) -> list[Any]:
        return [self.gen_algo, getattr(self.gen_algo, "replay_buffer", None),
                getattr(self.gen_algo, "rollout_buffer", None)]

    def _set_device(self, device) -> None:
        super()._set_device(device)
        self._demo_t = {k: v.to(device) for k, v in self._demo_t.items()}

    @classmethod
    def _load_checkpoint(cls, path: str, device: Any) -> BaseAlgorithm:
        """The saved generator, loaded with its own SB3 class (``PPO.load``, ``SAC.load``)."""
        from stable_baselines3.common.save_util import load_from_zip_file

        data, _, _ = load_from_zip_file(path, device=device, load_data=True)
        policy_class = (data or {}).get("policy_class")
        algo = PPO if isinstance(policy_class, type) and issubclass(
            policy_class, ActorCriticPolicy) else SAC
        return algo.load(path, device=device)


def resolve_generator(owner: str, gen_algo: Any) -> tuple[type[BaseAlgorithm], dict] | None:
    """``(class, defaults)`` of a generator given by name or class (None for an instance).

    Raises:
        SettingsError: an unknown name or a wrong type.
    """
    if isinstance(gen_algo, BaseAlgorithm):
        return None
    if isinstance(gen_algo, str):
        key = gen_algo.lower()
        if key not in GENERATORS:
            raise SettingsError(
                f"{owner}: unknown generator {gen_algo!r}; gen_algo must be one of "
                f"{sorted(GENERATORS)}, an SB3 algorithm class or an instance")
        return GENERATORS[key], dict(GEN_DEFAULTS[key])
    if isinstance(gen_algo, type) and issubclass(gen_algo, BaseAlgorithm):
        key = next((k for k, c in GENERATORS.items() if issubclass(gen_algo, c)), "")
        return gen_algo, dict(GEN_DEFAULTS.get(key, {}))
    raise SettingsError(f"{owner}: gen_algo must be 'ppo', 'sac', an SB3 class or an instance, "
                        f"got {gen_algo!r}")
