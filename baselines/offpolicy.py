"""Off-policy imitation with a learned reward: the machinery CFIL, OPOLO and DIFO share.

* :class:`RelabelingReplayBuffer`: an SB3 ``ReplayBuffer`` that also stores the *applied*
  action of every step (``info["acgym"]["applied_action"]``, after projection) and, when a
  ``reward_fn`` is set, replaces the stored rewards of every sampled batch by the current
  learned reward (the reward model keeps changing, so rewards are recomputed per batch, as the
  authors' SAC/TD3 code does).
* :class:`OffPolicyImitation`: builds the SB3 generator (SAC or TD3) in the constrained env
  with that buffer and the demo-statistics observation normaliser, and runs its ``learn`` with
  an SB3 callback that updates the reward model on its own cadence
  (:meth:`OffPolicyImitation.on_step`, or every ``reward_update_every`` steps through
  :meth:`OffPolicyImitation.update_reward_model`), calls the user's callback after every env
  step, and logs every ``log_every`` steps. The checkpoint is the SB3 algorithm
  (``SAC.load`` / ``TD3.load``).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from acgym.errors import ACILError
from baselines.common import normalizer_kwargs
from baselines.envs import make_vec_env
from baselines.learner import Learner
from baselines.settings import (
    SettingsError,
    at_least,
    check_expert_actions,
    check_sb3_kwargs,
)

Batch = dict[str, th.Tensor]
"""A transition batch: ``obs (B, obs_dim)``, ``acts (B, act_dim)`` (applied), ``policy_acts
(B, act_dim)`` (the generator's own, scaled to ``[-1, 1]``), ``next_obs (B, obs_dim)``,
``dones (B,)`` (terminations; time-limit truncations are 0)."""


# --------------------------------------------------------------------------- replay buffer
class RelabelingReplayBuffer(ReplayBuffer):
    """SB3 ``ReplayBuffer`` that keeps applied actions and relabels rewards on sampling.

    Set :attr:`reward_fn` (``Batch -> (B,)`` tensor) to replace the stored rewards of every
    batch :meth:`sample` returns; :meth:`sample_batch` draws batches for reward models.
    ``optimize_memory_usage`` is not supported.
    """

    def __init__(self, buffer_size: int, observation_space: spaces.Space,
                 action_space: spaces.Space, device: th.device | str = "auto", n_envs: int = 1,
                 optimize_memory_usage: bool = False, handle_timeout_termination: bool = True
                 ) -> None:
        if optimize_memory_usage:
            raise ValueError("RelabelingReplayBuffer does not support optimize_memory_usage; "
                             "leave it False")
        super().__init__(buffer_size, observation_space, action_space, device=device,
                         n_envs=n_envs, optimize_memory_usage=False,
                         handle_timeout_termination=handle_timeout_termination)
        self.applied_actions = np.zeros((self.buffer_size, self.n_envs, self.action_dim),
                                        dtype=np.float32)
        self.reward_fn: Callable[[Batch], th.Tensor] | None = None
        low, high = action_space.low, action_space.high
        self._low, self._span = np.asarray(low, np.float32), np.asarray(high - low, np.float32)

    #: The arrays of one row per stored step.
    _ROWS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts",
             "applied_actions")

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["reward_fn"] = None  # a learner's bound method: the learner sets it again
        if not self.full:  # only the rows in use (the buffer may be far from full)
            for key in self._ROWS:
                if isinstance(state.get(key), np.ndarray):
                    state[key] = state[key][:self.pos].copy()
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        if not state["full"]:
            for key in self._ROWS:
                rows = state.get(key)
                if isinstance(rows, np.ndarray):
                    full = np.zeros((state["buffer_size"], *rows.shape[1:]), rows.dtype)
                    full[:len(rows)] = rows
                    state[key] = full
        self.__dict__.update(state)

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        action = np.asarray(action).reshape((self.n_envs, self.action_dim))
        for i in range(self.n_envs):
            rec = infos[i].get("acgym") if i < len(infos) else None
            if rec is not None:
                self.applied_actions[self.pos, i] = rec["applied_action"]
            else:  # the executed action: the buffer action unscaled from [-1, 1]
                self.applied_actions[self.pos, i] = self._low + (action[i] + 1) / 2 * self._span
        super().add(obs, next_obs, action, reward, done, infos)

    def _arrays(self, batch_inds: np.ndarray, env_inds: np.ndarray) -> dict[str, np.ndarray]:
        return {"obs": self.observations[batch_inds, env_inds],
                "acts": self.applied_actions[batch_inds, env_inds],
                "policy_acts": self.actions[batch_inds, env_inds],
                "next_obs": self.next_observations[batch_inds, env_inds],
                "dones": self.dones[batch_inds, env_inds]
                * (1 - self.timeouts[batch_inds, env_inds]),
                "rewards": self.rewards[batch_inds, env_inds]}

    def _torch_batch(self, arrays: dict[str, np.ndarray]) -> Batch:
        return {k: th.as_tensor(np.asarray(v), dtype=th.float32, device=self.device)
                for k, v in arrays.items()}

    def _get_samples(self, batch_inds: np.ndarray, env=None) -> ReplayBufferSamples:
        env_inds = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))  # noqa: NPY002 - SB3's own sampling RNG
        arrays = self._arrays(batch_inds, env_inds)
        arrays["obs"] = self._normalize_obs(arrays["obs"], env)
        arrays["next_obs"] = self._normalize_obs(arrays["next_obs"], env)
        batch = self._torch_batch(arrays)
        rewards = batch["rewards"]
        if self.reward_fn is not None:
            with th.no_grad():
                rewards = self.reward_fn(batch).reshape(-1).float()
        return ReplayBufferSamples(batch["obs"], batch["policy_acts"], batch["next_obs"],
                                   batch["dones"].reshape(-1, 1), rewards.reshape(-1, 1))

    def sample_batch(self, n: int, rng: np.random.Generator, newest: int | None = None
                     ) -> Batch:
        """``n`` transitions drawn uniformly (with replacement) from the buffer, or from its
        ``newest`` entries; a :data:`Batch` (with ``rewards``, the env's)."""
        size = self.size()
        if size == 0:
            raise ACILError("the replay buffer is empty; collect some steps first")
        window = size if newest is None else min(int(newest), size)
        back = rng.integers(1, window + 1, size=int(n))
        batch_inds = (self.pos - back) % (self.buffer_size if self.full else size)
        env_inds = rng.integers(0, self.n_envs, size=int(n))
        return self._torch_batch(self._arrays(batch_inds, env_inds))


# --------------------------------------------------------------------------- learner base
class _Hook(BaseCallback):
    """The SB3 callback of the generator's ``learn``: the learner's work after every env step,
    then the user's callback."""

    def __init__(self, learner: OffPolicyImitation, callback: Any) -> None:
        super().__init__()
        self.learner, self.callback = learner, callback

    def _on_step(self) -> bool:
        return self.learner._after_env_step(self.callback)


class OffPolicyImitation(Learner):
    """Base of CFIL, OPOLO and DIFO: an SB3 off-policy generator on a learned reward.

    Subclasses set :attr:`algo_class` / :attr:`algo_defaults` / :attr:`default_net_arch` and
    implement :meth:`reward`; the reward model learns every :attr:`reward_update_every` env
    steps in :meth:`update_reward_model` (or on a cadence of their own in :meth:`on_step`).
    ``learn(total_timesteps)`` runs the generator's SB3 ``learn`` for that many env steps
    (with ``train_freq = k`` steps, in whole collections of ``k``); the callback is called
    after every env step.

    Args:
        env: an ACIL task id or label, a registered Gymnasium id or an env instance; the
            generator acts in it behind the constraint wrapper (projection).
        demonstrations: expert or surrogate demos.
        seed: seeds the env, the generator, the reward model and its batches.
        constraint: a constraint to enforce on ``env`` (``ActionConstraintWrapper``).
        gen_kwargs: kwargs of the SB3 algorithm over :attr:`algo_defaults`
            (``replay_buffer_class`` is always :class:`RelabelingReplayBuffer`).
        policy_kwargs: SB3 policy kwargs (default: :attr:`default_net_arch` and the observation
            normaliser fit on the demos).
        log_every: env steps between logger dumps.
        expert_actions: ``"raw"`` (default) or ``"projected"`` demo actions for the
            discriminator (:func:`~baselines.settings.check_expert_actions`).
        log_dir: folder for ``progress.csv`` and TensorBoard events.
        log_formats: SB3 logger formats.
        device: torch device.
        verbose: 1 also prints the logger's table.
    """

    algo_class: type[OffPolicyAlgorithm] = SAC
    algo_defaults: dict[str, Any] = {}
    default_net_arch: Any = [256, 256]
    #: Whether the demonstrations' actions are read (and checked against the action box).
    uses_expert_actions = False
    #: Env steps between :meth:`update_reward_model` calls (0: never; set by subclasses).
    reward_update_every = 0
    #: Algorithm keywords the learner sets itself (not allowed in ``gen_kwargs``).
    managed_gen_kwargs: tuple[str, ...] = ()

    def __init__(
        self,
        env: Any,
        demonstrations: Any,
        *,
        seed: int = 0,
        constraint: Any = None,
        gen_kwargs: dict[str, Any] | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        log_every: int = 1000,
        expert_actions: str = "raw",
        log_dir: str | os.PathLike | None = None,
        log_formats: Sequence[str] = ("csv", "tensorboard"),
        device: str | th.device = "auto",
        verbose: int = 0,
    ) -> None:
        owner = type(self).__name__
        at_least(owner, 1, log_every=log_every)
        check_expert_actions(owner, expert_actions, self.uses_expert_actions)
        gen_kwargs = dict(gen_kwargs or {})
        if gen_kwargs.pop("replay_buffer_class", RelabelingReplayBuffer) is not \
                RelabelingReplayBuffer:
            raise SettingsError(f"{owner} needs its RelabelingReplayBuffer; do not pass "
                                "replay_buffer_class")
        check_sb3_kwargs(owner, self.algo_class, gen_kwargs, policy_kwargs,
                         managed=("replay_buffer_class", *self.managed_gen_kwargs))
        self.log_every = int(log_every)
        self._setup(env, seed=seed, constraint=constraint, device=device, log_dir=log_dir,
                    log_formats=log_formats, verbose=verbose)
        venv = make_vec_env(self.env_source, n_envs=1, seed=self.seed)
        self._set_demonstrations(demonstrations, venv.observation_space, venv.action_space,
                                 check_action_bounds=self.uses_expert_actions,
                                 expert_actions=expert_actions)
        self.expert = {k: th.as_tensor(np.asarray(getattr(self.demos, k)), dtype=th.float32,
                                       device=self.device)
                       for k in ("obs", "acts", "next_obs", "dones")}

        kwargs = dict(self.algo_defaults)
        kwargs.update(gen_kwargs)
        pk: dict[str, Any] = {"net_arch": self.default_net_arch}
        pk.update(normalizer_kwargs(self.demos.obs))
        pk.update(policy_kwargs or {})
        self.algo = self.make_algo(venv, pk, kwargs)
        self.buffer: RelabelingReplayBuffer = self.algo.replay_buffer
        self.buffer.reward_fn = self._relabel
        self.algo.set_logger(self.logger)
        self._last_dump = -1
        self._t0: float | None = None

    def make_algo(self, venv, policy_kwargs: dict[str, Any], kwargs: dict[str, Any]
                  ) -> OffPolicyAlgorithm:
        """The SB3 generator (subclasses may build their own class)."""
        return self.algo_class("MlpPolicy", venv, policy_kwargs=policy_kwargs,
                               replay_buffer_class=RelabelingReplayBuffer, seed=self.seed,
                               device=self.device, verbose=0, **kwargs)

    # ----------------------------------------------------------------- reward model
    def reward(self, batch: Batch) -> th.Tensor:
        """The learned reward ``(B,)`` of a :data:`Batch` (subclasses)."""
        raise NotImplementedError

    def _relabel(self, batch: Batch) -> th.Tensor:
        return self.reward(batch)

    def reward_np(self, obs: np.ndarray, acts: np.ndarray, next_obs: np.ndarray,
                  dones: np.ndarray | None = None) -> np.ndarray:
        """:meth:`reward` of numpy arrays ``(n, ...)`` -> ``(n,)`` (``acts`` applied; the
        policy action is taken equal to it)."""
        n = len(obs)
        arrays = {"obs": obs, "acts": acts, "policy_acts": acts, "next_obs": next_obs,
                  "dones": np.zeros(n) if dones is None else dones}
        batch = {k: th.as_tensor(np.asarray(v), dtype=th.float32, device=self.device)
                 for k, v in arrays.items()}
        with th.no_grad():
            return self.reward(batch).cpu().numpy()

    def expert_batch(self, n: int) -> Batch:
        """``n`` expert transitions drawn uniformly (``policy_acts`` = ``acts``)."""
        idx = th.as_tensor(self.rng.integers(0, len(self.demos), size=int(n)),
                           device=self.device)
        batch = {k: v[idx] for k, v in self.expert.items()}
        batch["policy_acts"] = batch["acts"]
        return batch

    def agent_batch(self, n: int, newest: int | None = None) -> Batch:
        """``n`` of the learner's transitions from the replay buffer (or its ``newest``)."""
        return self.buffer.sample_batch(n, self.rng, newest)

    def update_reward_model(self) -> dict[str, float]:
        """One update of the reward model (subclasses); returns stats to log."""
        raise NotImplementedError

    def on_step(self, step: int) -> dict[str, float] | None:
        """Called after every env step ``step`` (before it is stored); updates the reward
        model every :attr:`reward_update_every` steps once the buffer has data, and returns
        stats to log (or None)."""
        if (self.reward_update_every and step % self.reward_update_every == 0
                and self.buffer.size() > 0):
            return self.update_reward_model()
        return None

    # ----------------------------------------------------------------- protocol
    @property
    def num_timesteps(self) -> int:
        """Env steps taken by the generator so far (evaluation excluded)."""
        return int(self.algo.num_timesteps)

    @property
    def checkpoint(self) -> OffPolicyAlgorithm:
        """The generator (saved by :meth:`save_policy` with its SB3 ``save``)."""
        return self.algo

    def _after_env_step(self, callback: Any) -> bool:
        step = self.env_steps
        stats = self.on_step(step)
        if stats:
            for key, value in stats.items():
                self.logger.record(f"reward_model/{key}", value)
        due = step % self.log_every == 0
        if due:
            self._record_progress(step)
        keep_going = callback.on_step()
        if due:
            self._dump(step)
        return keep_going

    def _record_progress(self, step: int) -> None:
        infos = list(self.algo.ep_info_buffer or [])
        if infos:
            self.logger.record("rollout/ep_rew_mean", float(np.mean([e["r"] for e in infos])))
            self.logger.record("rollout/ep_len_mean", float(np.mean([e["l"] for e in infos])))
        self.logger.record("time/env_steps", step)
        if self._t0 is not None:
            self.logger.record("time/fps", step / max(time.time() - self._t0, 1e-9))

    def _dump(self, step: int) -> None:
        self._last_dump = step
        self._dump_logs(step)

    def _learn(self, target: int, callback: Any) -> None:
        self._t0 = time.time() if self._t0 is None else self._t0
        remaining = target - self.env_steps
        if remaining > 0:
            self.algo.learn(total_timesteps=remaining, callback=_Hook(self, callback),
                            log_interval=None, reset_num_timesteps=False, progress_bar=False)
        if self._last_dump != self.env_steps:
            self._record_progress(self.env_steps)

    @classmethod
    def _load_checkpoint(cls, path: str, device: Any) -> OffPolicyAlgorithm:
        return cls.algo_class.load(path, device=device)

    def set_logger(self, logger) -> None:
        """Record to ``logger`` (the generator too)."""
        self.logger = logger
        self.algo.set_logger(logger)

    def get_env(self) -> Any:
        """The generator's VecEnv."""
        return self.algo.get_env()

    def _after_load(self) -> None:
        self.buffer.reward_fn = self._relabel

    def _device_holders(self) -> list[Any]:
        return [self.algo, self.buffer]

    def _set_device(self, device) -> None:
        super()._set_device(device)
        self.expert = {k: v.to(device) for k, v in self.expert.items()}
