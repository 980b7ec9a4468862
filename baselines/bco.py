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
    >>> bco = BCO("M+B", "acil/maze2d-expert-v0", log_dir="runs/bco")   # doctest: +SKIP
    >>> bco.train()                                                     # doctest: +SKIP
"""

from __future__ import annotations

import os
import time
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
from baselines.common import TransitionStandardizer, check_at_least, optimize
from baselines.protocol import DEFAULT_EVAL_EPISODES, DEFAULT_TOTAL_TIMESTEPS, OnlineLearner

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


class BCO(OnlineLearner):
    """BCO(alpha) with an IDM fit on the learner's own (projected) interaction.

    Args:
        task: task id or label (its constrained env, projection mode).
        demonstrations: expert or surrogate demos; only their states are used.
        alpha: post-demonstration steps per iteration, as a fraction of ``pre_demo_steps``.
        pre_demo_steps: random-action env steps before the first BC.
        idm_hidden: IDM hidden widths.
        idm_lr: IDM Adam learning rate.
        idm_batches: IDM gradient steps per fit (each iteration refits, warm-started).
        idm_batch_size: IDM batch size.
        bc_epochs: BC epochs on the relabelled demos per iteration (warm-started policy).
        bc_kwargs: kwargs of :class:`~baselines.bc.BC` (``batch_size``, ``lr``, ...).
        total_timesteps: cap on env steps (default 50K); never exceeded.
        eval_episodes: episodes per evaluation (one evaluation per iteration).
        expert_trajectories: demos for ``d_dtw`` (default the demonstrations).
        log_dir: folder for logs, ``evals.csv``, ``best_model.zip``, ``final_model.zip``.
        log_formats: SB3 logger formats.
        seed: seeds the env, the random actions, the nets and the batches.
        device: torch device.
    """

    def __init__(
        self,
        task: str,
        demonstrations: Any,
        *,
        alpha: float = 0.25,
        pre_demo_steps: int = 10_000,
        idm_hidden: Sequence[int] = (256, 256),
        idm_lr: float = 1e-3,
        idm_batches: int = 1000,
        idm_batch_size: int = 256,
        bc_epochs: int = 5,
        bc_kwargs: dict[str, Any] | None = None,
        total_timesteps: int = DEFAULT_TOTAL_TIMESTEPS,
        eval_episodes: int = DEFAULT_EVAL_EPISODES,
        expert_trajectories: Any = None,
        log_dir: str | os.PathLike | None = None,
        log_formats: Sequence[str] = ("csv", "tensorboard"),
        seed: int = 0,
        device: str | th.device = "auto",
    ) -> None:
        if not alpha > 0:
            raise ValueError(f"alpha must be > 0, got {alpha}")
        check_at_least(1, pre_demo_steps=pre_demo_steps, idm_batches=idm_batches,
                       idm_batch_size=idm_batch_size, bc_epochs=bc_epochs,
                       total_timesteps=total_timesteps)
        self.env = self._setup(task, demonstrations, gym.make, total_timesteps=total_timesteps,
                               eval_every=0, eval_episodes=eval_episodes,
                               expert_trajectories=expert_trajectories, log_dir=log_dir,
                               log_formats=log_formats, seed=seed, device=device,
                               check_action_bounds=False)
        self.env.action_space.seed(self.seed)
        self.alpha = float(alpha)
        self.pre_demo_steps = min(int(pre_demo_steps), self.total_timesteps)
        self.steps_per_iter = max(1, int(round(self.alpha * int(pre_demo_steps))))
        self.idm_batches = int(idm_batches)
        self.idm_batch_size = int(idm_batch_size)
        self.bc_epochs = int(bc_epochs)
        self.idm = InverseDynamicsModel(self.observation_space, self.action_space,
                                        idm_hidden).to(self.device)
        self.idm_optimizer = th.optim.Adam(self.idm.parameters(), lr=idm_lr)
        self.bc_kwargs = dict(bc_kwargs or {})
        self.bc_kwargs.setdefault("seed", self.seed)
        self.bc_kwargs.setdefault("device", self.device)
        self.bc: BC | None = None
        # the learner's own transitions (s, a_applied, s')
        self._obs: list[np.ndarray] = []
        self._acts: list[np.ndarray] = []
        self._next: list[np.ndarray] = []
        self._valid: list[bool] = []
        self.env_steps = 0
        self.iterations = 0
        self.idm_history: list[dict[str, float]] = []
        self._env_obs: np.ndarray | None = None
        self._episodes = 0

    # ----------------------------------------------------------------- interaction
    def collect(self, n_steps: int, policy: Any = None) -> int:
        """Take ``n_steps`` env steps (capped by the budget) and store ``(s, a_applied, s')``.

        Args:
            n_steps: steps wanted.
            policy: SB3-style policy sampled stochastically; None: uniform random actions.

        Returns:
            Steps taken.
        """
        n = min(int(n_steps), self.total_timesteps - self.env_steps)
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
            self.env_steps += 1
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
    def checkpoint(self) -> BC | None:
        """The BC learner (saved as the checkpoints), None before the first iteration."""
        return self.bc

    def step(self) -> dict[str, float]:
        """One BCO iteration: collect, fit the IDM, relabel, BC, evaluate.

        Returns:
            The iteration's IDM stats, BC loss and evaluation summary.
        """
        if self.iterations == 0:
            self.collect(self.pre_demo_steps)
        else:
            self.collect(self.steps_per_iter, self.bc.policy)
        idm = self.fit_idm()
        labelled = self.infer_expert_actions()
        if self.bc is None:
            self.bc = BC(self.observation_space, self.action_space, labelled, **self.bc_kwargs)
        else:
            self.bc.set_demonstrations(labelled)
        bc_stats = self.bc.train(n_epochs=self.bc_epochs)
        self.iterations += 1
        summary, _ = self.tracker.evaluate(self.bc.policy, self.env_steps)
        for key, value in idm.items():
            self.logger.record(f"idm/{key}", value)
        self.logger.record("bc/loss", float(np.mean(bc_stats["loss"][-20:])))
        self.logger.record("bc/mse_to_inferred", float(np.mean(bc_stats["mse"][-20:])))
        self.logger.record("time/env_steps", self.env_steps)
        self.logger.record("time/iterations", self.iterations)
        self.logger.dump(self.env_steps)
        return {**idm, "bc_loss": float(np.mean(bc_stats["loss"][-20:])),
                **{f"eval_{k}": v for k, v in summary.items()}}

    def train(self, progress: bool = False) -> BCO:
        """Iterate until the env-step cap; returns self."""
        t0 = time.time()
        while self.iterations == 0 or self.env_steps < self.total_timesteps:
            stats = self.step()
            if progress:
                print(f"bco iter {self.iterations} steps {self.env_steps} idm_val "
                      f"{stats['idm_val_error']:.4f} score {stats['eval_score']:.3f} "
                      f"({time.time() - t0:.0f}s)", flush=True)
        if self.log_dir is not None:
            self.bc.save(os.path.join(self.log_dir, "final_model.zip"))
        return self

    def close(self) -> None:
        """Close the env and the logger."""
        self.env.close()
        self.logger.close()
