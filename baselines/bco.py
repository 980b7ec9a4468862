"""BCO(alpha) (Torabi et al., 2018): behavioural cloning from observation.

1. Pre-demonstration: ``pre_demo_steps`` env steps with uniformly random actions in the task's
   constrained env; each step's *applied* action (``info["acgym"]["applied_action"]``, after
   projection) is recorded with ``(s, s')``.
2. An inverse dynamics model (IDM) ``a = M(s, s')`` is fit on the learner's own transitions.
3. It labels the expert's ``(s, s')`` pairs with inferred (hence feasible-like) actions;
   :class:`~baselines.bc.BC` learns from them.
4. Iterate: ``alpha * pre_demo_steps`` more steps with the current policy (stochastic), refit
   the IDM on everything collected, relabel, continue BC; until the env-step cap.

Expert actions are never read, so BCO learns from state-only demonstrations.

Example:
    >>> from baselines.bco import BCO
    >>> bco = BCO("M+B", "acil/maze2d-expert-v0", seed=0, log_dir="runs/bco")  # doctest: +SKIP
    >>> bco.learn(50_000)                                                      # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from torch import nn

from acgym.datasets import Transitions
from acgym.errors import ACILError
from baselines.adversarial.common import mlp
from baselines.bc import BC
from baselines.common import TransitionStandardizer, optimize
from baselines.envs import ReplayableEnv
from baselines.learner import Learner
from baselines.settings import at_least, check_known, known_settings, positive

IDMBatch = tuple[th.Tensor, th.Tensor, th.Tensor]
"""``(obs (B, obs_dim), next_obs (B, obs_dim), applied actions (B, act_dim))``."""


class InverseDynamicsModel(nn.Module):
    """``M(s, s') -> a`` inside the action box, fit on the learner's own transitions.

    Input: ``[(s - mean) / std, (s' - s - dmean) / dstd]`` with statistics of the learner's data
    (:meth:`set_statistics`); output ``low + (tanh(x) + 1) / 2 * (high - low)``. Shared by BCO,
    SAIL (its policy prior) and OPOLO (inverse-action regularisation): :meth:`fit` takes the
    Adam steps, :meth:`error` measures it.

    Args:
        observation_space: ``Box (obs_dim,)``.
        action_space: finite ``Box (act_dim,)``.
        hidden: hidden widths.
    """

    def __init__(self, observation_space: gym.spaces.Box, action_space: gym.spaces.Box,
                 hidden: Sequence[int] = (256, 256)) -> None:
        super().__init__()
        if not np.all(np.isfinite(action_space.low)) or not np.all(
                np.isfinite(action_space.high)):
            raise ACILError(f"the IDM needs a finite action box, got {action_space}")
        obs_dim = int(np.prod(observation_space.shape))
        act_dim = int(np.prod(action_space.shape))
        self.net = mlp(2 * obs_dim, hidden, act_dim)
        self.register_buffer("low", th.as_tensor(action_space.low, dtype=th.float32))
        self.register_buffer("high", th.as_tensor(action_space.high, dtype=th.float32))
        self.normalizer = TransitionStandardizer(obs_dim)

    def set_statistics(self, obs: np.ndarray, next_obs: np.ndarray) -> None:
        """Normalise by ``obs (N, obs_dim)`` and the deltas ``next_obs - obs``."""
        self.normalizer.set_statistics(obs, next_obs)

    def forward(self, obs: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        """``obs (B, obs_dim)``, ``next_obs (B, obs_dim)`` -> actions ``(B, act_dim)``."""
        z = self.normalizer(obs, next_obs)
        return self.low + (th.tanh(self.net(z)) + 1.0) * 0.5 * (self.high - self.low)

    def error(self, obs: th.Tensor, next_obs: th.Tensor, acts: th.Tensor) -> float:
        """Mean squared action error ``mean (M(s, s') - a)^2`` of ``(B, ...)`` tensors."""
        with th.no_grad():
            return float(th.mean(th.square(self(obs, next_obs) - acts)))

    def fit(self, optimizer: th.optim.Optimizer, sample: Callable[[], IDMBatch], n_steps: int
            ) -> list[float]:
        """``n_steps`` Adam steps on the mean squared action error of batches ``sample()``
        returns; leaves the model in eval mode and returns the losses."""

        def loss_fn():
            obs, next_obs, acts = sample()
            loss = th.mean(th.square(self(obs, next_obs) - acts))
            return loss, {"loss": float(loss.detach())}

        return [h["loss"] for h in optimize(self, optimizer, loss_fn, n_steps)]


class BCO(Learner):
    """BCO(alpha) with an IDM fit on the learner's own (projected) interaction.

    ``learn(total_timesteps)`` runs iterations until the env steps reach the target: the first
    takes ``pre_demo_steps`` random steps, each later one ``alpha * pre_demo_steps`` policy
    steps (both cut at the target); the callback is called once per iteration.

    Args:
        env: an ACIL task id or label, a registered Gymnasium id or an env instance (behind
            its constraint wrapper: the IDM learns the applied actions).
        demonstrations: expert or surrogate demos; only their states are used.
        seed: seeds the env, the random actions, the nets and the batches.
        constraint: a constraint to enforce on ``env`` (``ActionConstraintWrapper``).
        alpha: post-demonstration steps per iteration, as a fraction of ``pre_demo_steps``.
        pre_demo_steps: random-action env steps before the first BC.
        idm_hidden: IDM hidden widths.
        idm_lr: IDM Adam learning rate.
        idm_batches: IDM gradient steps per fit (each iteration refits, warm-started).
        idm_batch_size: IDM batch size.
        bc_epochs: BC epochs on the relabelled demos per iteration (warm-started policy).
        bc_kwargs: settings of :class:`~baselines.bc.BC` (``batch_size``, ``lr``, ...).
        log_dir: folder for ``progress.csv`` and TensorBoard events.
        log_formats: SB3 logger formats.
        device: torch device.
        verbose: 1 also prints the logger's table.
    """

    callback_unit = "iteration"

    def __init__(
        self,
        env: Any,
        demonstrations: Any,
        *,
        seed: int = 0,
        constraint: Any = None,
        alpha: float = 0.25,
        pre_demo_steps: int = 10_000,
        idm_hidden: Sequence[int] = (256, 256),
        idm_lr: float = 1e-3,
        idm_batches: int = 1000,
        idm_batch_size: int = 256,
        bc_epochs: int = 5,
        bc_kwargs: dict[str, Any] | None = None,
        log_dir: str | os.PathLike | None = None,
        log_formats: Sequence[str] = ("csv", "tensorboard"),
        device: str | th.device = "auto",
        verbose: int = 0,
    ) -> None:
        positive("BCO", alpha=alpha, idm_lr=idm_lr)
        at_least("BCO", 1, pre_demo_steps=pre_demo_steps, idm_batches=idm_batches,
                 idm_batch_size=idm_batch_size, bc_epochs=bc_epochs)
        bc_kwargs = dict(bc_kwargs or {})
        check_known("BCO bc_kwargs", bc_kwargs,
                    [k for k in known_settings(BC) if k not in ("env", "demonstrations")])
        self._setup(env, seed=seed, constraint=constraint, device=device, log_dir=log_dir,
                    log_formats=log_formats, verbose=verbose)
        self.env = ReplayableEnv(self.env_source)
        self._set_demonstrations(demonstrations, self.env.observation_space,
                                 self.env.action_space, check_action_bounds=False)
        self.env.action_space.seed(self.seed)
        self.alpha = float(alpha)
        self.pre_demo_steps = int(pre_demo_steps)
        self.steps_per_iter = max(1, int(round(self.alpha * int(pre_demo_steps))))
        self.idm_batches = int(idm_batches)
        self.idm_batch_size = int(idm_batch_size)
        self.bc_epochs = int(bc_epochs)
        self.idm = InverseDynamicsModel(self.observation_space, self.action_space,
                                        idm_hidden).to(self.device)
        self.idm_optimizer = th.optim.Adam(self.idm.parameters(), lr=idm_lr)
        self.bc_kwargs = bc_kwargs
        self.bc_kwargs.setdefault("seed", self.seed)
        self.bc_kwargs.setdefault("device", self.device)
        self.bc: BC | None = None
        # the learner's own transitions (s, a_applied, s')
        self._obs: list[np.ndarray] = []
        self._acts: list[np.ndarray] = []
        self._next: list[np.ndarray] = []
        self._valid: list[bool] = []
        self._env_steps = 0
        self.iterations = 0
        self.idm_history: list[dict[str, float]] = []
        self._env_obs: np.ndarray | None = None
        self._episodes = 0
        self._cap: int | None = None

    @property
    def num_timesteps(self) -> int:
        """Env steps taken so far (evaluation excluded)."""
        return self._env_steps

    # ----------------------------------------------------------------- interaction
    def collect(self, n_steps: int, policy: Any = None, cap: int | None = None) -> int:
        """Take ``n_steps`` env steps (never beyond ``cap`` env steps in all) and store
        ``(s, a_applied, s')``.

        Args:
            n_steps: steps wanted.
            policy: SB3-style policy sampled stochastically; None: uniform random actions.
            cap: total env steps not to pass (default: no cap).

        Returns:
            Steps taken.
        """
        n = int(n_steps) if cap is None else min(int(n_steps), int(cap) - self.env_steps)
        for _ in range(max(n, 0)):
            if self._env_obs is None:
                self._env_obs, _ = self.env.reset(seed=self.seed * 100_003 + self._episodes)
                self._episodes += 1
            obs = self._env_obs
            if policy is None:
                action = self.action_space.sample()
            else:
                action, _ = policy.predict(obs, deterministic=False)
            next_obs, _, terminated, truncated, info = self.env.step(action)
            applied = info.get("acgym", {}).get("applied_action", action)
            self._obs.append(np.asarray(obs, dtype=np.float32))
            self._acts.append(np.asarray(applied, dtype=np.float32))
            self._next.append(np.asarray(next_obs, dtype=np.float32))
            self._valid.append(self.rng.random() < 0.1)
            self._env_steps += 1
            self._env_obs = None if (terminated or truncated) else next_obs
        return max(n, 0)

    def agent_data(self) -> dict[str, np.ndarray]:
        """The learner's transitions: ``obs (M, obs_dim)``, ``acts (M, act_dim)``,
        ``next_obs (M, obs_dim)``, ``valid (M,)`` (the 10% held out from IDM fitting)."""
        if not self._obs:
            raise ACILError("no interaction collected yet; call collect() first")
        return {"obs": np.stack(self._obs), "acts": np.stack(self._acts),
                "next_obs": np.stack(self._next), "valid": np.asarray(self._valid)}

    # ----------------------------------------------------------------- IDM
    def idm_error(self, data: dict[str, np.ndarray] | None = None,
                  held_out: bool = True) -> float:
        """IDM mean squared action error on the held-out (or training) agent transitions."""
        data = data or self.agent_data()
        mask = data["valid"] if held_out else ~data["valid"]
        if not mask.any():
            mask = np.ones_like(mask)
        return self.idm.error(*(th.as_tensor(data[k][mask], device=self.device)
                                for k in ("obs", "next_obs", "acts")))

    def fit_idm(self, n_batches: int | None = None) -> dict[str, float]:
        """Fit the IDM on the training part of the learner's data (warm start).

        Returns:
            ``idm_loss`` (last batches), ``idm_val_error`` before and after.
        """
        data = self.agent_data()
        train = ~data["valid"]
        if not train.any():
            train = np.ones_like(train)
        self.idm.set_statistics(data["obs"][train], data["next_obs"][train])
        before = self.idm_error(data)
        obs, nxt, acts = (th.as_tensor(data[k][train], device=self.device)
                          for k in ("obs", "next_obs", "acts"))
        m = len(obs)
        gen = th.Generator().manual_seed(int(self.rng.integers(2**31)))

        def sample() -> IDMBatch:
            idx = th.randint(0, m, (min(self.idm_batch_size, m),), generator=gen).to(
                self.device)
            return obs[idx], nxt[idx], acts[idx]

        losses = self.idm.fit(self.idm_optimizer, sample, n_batches or self.idm_batches)
        stats = {"idm_loss": float(np.mean(losses[-20:])), "idm_val_error_before": before,
                 "idm_val_error": self.idm_error(data), "idm_samples": float(m)}
        self.idm_history.append(stats)
        return stats

    def infer_expert_actions(self) -> Transitions:
        """The demos with IDM-inferred actions: ``Transitions`` of ``(s_e, M(s_e, s'_e), s'_e)``.
        """
        obs = th.as_tensor(self.demos.obs, dtype=th.float32, device=self.device)
        nxt = th.as_tensor(self.demos.next_obs, dtype=th.float32, device=self.device)
        with th.no_grad():
            acts = self.idm(obs, nxt).cpu().numpy()
        acts = np.clip(acts, self.action_space.low, self.action_space.high)
        return Transitions(obs=self.demos.obs, acts=acts, next_obs=self.demos.next_obs,
                           dones=self.demos.dones)

    # ----------------------------------------------------------------- protocol
    @property
    def checkpoint(self) -> Any:
        """The BC policy (saved by :meth:`save_policy`), None before the first iteration."""
        return None if self.bc is None else self.bc.policy

    def step(self, cap: int | None = None) -> dict[str, float]:
        """One BCO iteration: collect (never beyond ``cap`` env steps), fit the IDM, relabel,
        BC.

        Returns:
            The iteration's IDM stats and BC loss.
        """
        if self.iterations == 0:
            self.collect(self.pre_demo_steps, cap=cap)
        else:
            self.collect(self.steps_per_iter, self.bc.policy, cap=cap)
        idm = self.fit_idm()
        labelled = self.infer_expert_actions()
        if self.bc is None:
            self.bc = BC(self.observation_space, self.action_space, labelled, **self.bc_kwargs)
        else:
            self.bc.set_demonstrations(labelled)
        bc_stats = self.bc.train(n_epochs=self.bc_epochs)
        self.iterations += 1
        for key, value in idm.items():
            self.logger.record(f"idm/{key}", value)
        self.logger.record("bc/loss", float(np.mean(bc_stats["loss"][-20:])))
        self.logger.record("bc/mse_to_inferred", float(np.mean(bc_stats["mse"][-20:])))
        self.logger.record("time/env_steps", self.env_steps)
        self.logger.record("time/iterations", self.iterations)
        return {**idm, "bc_loss": float(np.mean(bc_stats["loss"][-20:]))}

    def _learn(self, target: int, callback: Any) -> None:
        while self.env_steps < target:
            self.step(cap=target)
            keep_going = callback.on_step()
            self._dump_logs(self.env_steps)
            if not keep_going:
                break

    @classmethod
    def _load_checkpoint(cls, path: str, device: Any) -> Any:
        return BC.load_policy(path, device=device)

    def get_env(self) -> Any:
        """The training env (a ``gym.Env`` behind its constraint wrapper)."""
        return self.env

    def _set_device(self, device) -> None:
        super()._set_device(device)
        if self.bc is not None:
            self.bc._set_device(device)
