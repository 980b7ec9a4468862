"""The reward VecEnv wrapper and its transition buffer: the env side of the reward seam.

:class:`RewardVecEnvWrapper` replaces the env reward by a learned one (:class:`RewardFn`), keeps
the true reward in ``info["original_env_rew"]`` and buffers the generator's transitions
``(s, a_applied, s', done)`` for the discriminator.
"""

from __future__ import annotations

import inspect
from typing import Any, Protocol

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from acgym.errors import ACILError


class RewardFn(Protocol):
    """The seam between the env wrapper and the learner (as ``imitation``'s ``RewardFn``)."""

    def __call__(self, obs: np.ndarray, acts: np.ndarray, next_obs: np.ndarray,
                 dones: np.ndarray) -> np.ndarray:
        """``(n, obs_dim), (n, act_dim), (n, obs_dim), (n,)`` -> rewards ``(n,)``."""
        ...


class RewardVecEnvWrapper(VecEnvWrapper):
    """Replaces a VecEnv's rewards by ``reward_fn(s, a, s', done)`` and buffers transitions.

    ``a`` is the action the simulator executed (``info["acgym"]["applied_action"]`` when the env
    reports it, else the action passed to ``step``); ``s'`` the true final observation of an
    episode that ended (``info["terminal_observation"]``), not the reset one. The original
    reward is kept in ``info["original_env_rew"]``; :attr:`env_steps` counts env steps
    (``n_envs`` per ``step``) and :attr:`learned_reward_sum` adds up the learned rewards given
    out. Pickled, it keeps only the buffered transitions.

    Args:
        venv: the VecEnv (one Box observation).
        reward_fn: the learned reward.
        buffer_size: generator transitions kept for the discriminator (a ring: the oldest go
            first); None keeps every transition (the arrays grow).
    """

    def __init__(self, venv: VecEnv, reward_fn: RewardFn, buffer_size: int | None = 4096
                 ) -> None:
        super().__init__(venv)
        self.reward_fn = reward_fn
        self.growing = buffer_size is None
        self.buffer_size = 1024 if buffer_size is None else int(buffer_size)
        obs_dim = int(np.prod(venv.observation_space.shape))
        act_dim = int(np.prod(venv.action_space.shape))
        self._buf = {"obs": np.zeros((self.buffer_size, obs_dim), np.float32),
                     "acts": np.zeros((self.buffer_size, act_dim), np.float32),
                     "next_obs": np.zeros((self.buffer_size, obs_dim), np.float32),
                     "dones": np.zeros(self.buffer_size, bool)}
        self._pos = 0
        self._full = False
        self.env_steps = 0
        self.learned_reward_sum = 0.0
        self._last_obs: np.ndarray | None = None
        self._actions: np.ndarray | None = None
        self.episode_true_returns: list[float] = []
        self._true_ret = np.zeros(venv.num_envs)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["class_attributes"]  # the class's members, rebuilt on unpickling
        if not self._full:  # only the rows in use
            state["_buf"] = {k: v[:self._pos].copy() for k, v in self._buf.items()}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        buf = state["_buf"]
        if not state["_full"]:
            rows = state["buffer_size"]
            full = {k: np.zeros((rows, *v.shape[1:]), v.dtype) for k, v in buf.items()}
            for k, v in buf.items():
                full[k][:len(v)] = v
            state["_buf"] = full
        state.setdefault("learned_reward_sum", 0.0)  # pickled before it was kept
        self.__dict__.update(state)
        self.class_attributes = dict(inspect.getmembers(self.__class__))

    def reset(self) -> np.ndarray:
        obs = self.venv.reset()
        self._last_obs = np.array(obs, copy=True)
        self._true_ret[:] = 0.0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.array(actions, copy=True)
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rews, dones, infos = self.venv.step_wait()
        if self._last_obs is None:
            raise ACILError("RewardVecEnvWrapper.step before reset; call reset() first")
        next_obs = np.array(obs, copy=True)
        acts = np.array(self._actions, dtype=np.float32).reshape(len(infos), -1)
        for i, info in enumerate(infos):
            if dones[i] and "terminal_observation" in info:
                next_obs[i] = info["terminal_observation"]
            rec = info.get("acgym")
            if rec is not None:
                acts[i] = rec["applied_action"]
        dones_b = np.asarray(dones, dtype=bool)
        learned = np.asarray(self.reward_fn(self._last_obs, acts, next_obs, dones_b),
                             dtype=np.float32).reshape(-1)
        self._true_ret += rews
        self.learned_reward_sum += float(learned.sum(dtype=np.float64))
        for i, info in enumerate(infos):
            info["original_env_rew"] = float(rews[i])
            info["learned_rew"] = float(learned[i])
            if dones[i]:
                self.episode_true_returns.append(float(self._true_ret[i]))
                self._true_ret[i] = 0.0
        self._store(self._last_obs, acts, next_obs, dones_b)
        self._last_obs = np.array(obs, copy=True)
        self.env_steps += len(infos)
        return obs, learned, dones, infos

    def _store(self, obs, acts, next_obs, dones) -> None:
        for k in range(len(obs)):
            j = self._pos
            if self.growing and j == self.buffer_size:
                self._buf = {key: np.concatenate([v, np.zeros_like(v)])
                             for key, v in self._buf.items()}
                self.buffer_size *= 2
            self._buf["obs"][j] = obs[k]
            self._buf["acts"][j] = acts[k]
            self._buf["next_obs"][j] = next_obs[k]
            self._buf["dones"][j] = dones[k]
            if self.growing:
                self._pos = j + 1
            else:
                self._pos = (j + 1) % self.buffer_size
                self._full = self._full or self._pos == 0

    @property
    def n_buffered(self) -> int:
        """Generator transitions currently buffered."""
        return self.buffer_size if self._full else self._pos

    def newest(self, n: int) -> dict[str, np.ndarray]:
        """The newest ``min(n, buffered)`` transitions in order (``obs, acts, next_obs,
        dones``)."""
        n = min(int(n), self.n_buffered)
        if n == 0:
            raise ACILError("no learner transitions collected yet")
        idx = (self._pos - n + np.arange(n)) % self.buffer_size
        return {k: v[idx] for k, v in self._buf.items()}

    def everything(self) -> dict[str, np.ndarray]:
        """Every buffered transition (``obs, acts, next_obs, dones``)."""
        return self.newest(self.n_buffered)

    def sample(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """``n`` buffered generator transitions drawn uniformly (with replacement).

        Returns:
            ``obs (n, obs_dim)``, ``acts (n, act_dim)``, ``next_obs (n, obs_dim)``,
            ``dones (n,)``.
        """
        if self.n_buffered == 0:
            raise ACILError("no generator transitions buffered yet; train the generator first")
        idx = rng.integers(0, self.n_buffered, size=int(n))
        return {k: v[idx] for k, v in self._buf.items()}

