"""CFIL (Freund et al., 2023): coupled flow imitation learning, and the off-policy machinery
that OPOLO and DIFO share with it.

Shared machinery (off-policy learners with a learned reward):

* :class:`RelabelingReplayBuffer`: an SB3 ``ReplayBuffer`` that also stores the *applied*
  action of every step (``info["acgym"]["applied_action"]``, after projection) and, when a
  ``reward_fn`` is set, replaces the stored rewards of every sampled batch by the current
  learned reward (the reward model keeps changing, so rewards are recomputed per batch, as the
  authors' SAC/TD3 code does).
* :class:`OffPolicyImitation`: builds the SB3 generator (SAC or TD3) in the task's constrained
  env with that buffer and the demo-statistics observation normaliser, runs ``learn`` once to
  the env-step cap with a callback that updates the reward model on its own cadence
  (:meth:`OffPolicyImitation.on_step`), evaluates every ``eval_every`` steps (best checkpoint
  kept: an SB3 save, ``SAC.load`` / ``TD3.load``) and logs every ``log_every`` steps.

CFIL: two MAFs (:mod:`baselines.flows`, one MADE block ``[256, 256]`` each) on the same input,
``x = c2 * tanh((log p_agent - log p_expert) / c1)`` with ``(c1, c2) = (15, 6)``. The flows
minimise the Donsker-Varadhan bound ``log mean_expert e^x - mean_agent x`` plus the flow
regulariser ``-E_agent log p_agent - E_expert log p_expert`` on batches smoothed with
multiplicative uniform noise ``x + smooth * (x + 0.001) * (U - 1/2)``; they are updated every
``flow_update_every`` env steps (10 Adam steps, batch 100, lr 1e-3). The reward is ``c2 - x``
(in ``[0, 2 c2]``). Inputs: ``s`` (CFIL-s, state only), ``ss`` (``(s, s')``) or ``sa`` (CFIL-sa,
expert actions against the learner's applied actions, or its policy actions with
``action_source="policy"``). Generator: SAC (``[256, 256]``, lr 1e-3, fixed entropy coefficient
0.2, batch 100, 2000 random steps).

Example:
    >>> from baselines.cfil import CFIL
    >>> cfil = CFIL("M+B", "acil/maze2d-expert-v0", inputs="s",
    ...             log_dir="runs/cfil_s")                     # doctest: +SKIP
    >>> cfil.train()                                           # doctest: +SKIP
"""

from __future__ import annotations

import math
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
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.utils import get_device
from torch import nn

from acgym.errors import ACILError
from baselines.common import as_trajectories, as_transitions, normalizer_kwargs, obs_statistics
from baselines.flows import MAF
from baselines.protocol import (
    DEFAULT_EVAL_EPISODES,
    DEFAULT_TOTAL_TIMESTEPS,
    EvalTracker,
    make_logger,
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
    def __init__(self, learner: OffPolicyImitation) -> None:
        super().__init__()
        self.learner = learner

    def _on_step(self) -> bool:
        self.learner._after_env_step()
        return True


class OffPolicyImitation:
    """Base of CFIL, OPOLO and DIFO: an SB3 off-policy generator on a learned reward.

    Subclasses set :attr:`algo_class` / :attr:`algo_defaults` / :attr:`default_net_arch` and
    implement :meth:`reward` (and :meth:`on_step` for their reward model's cadence).

    Args:
        task: task id or label; the generator acts in its constrained env (projection).
        demonstrations: expert or surrogate demos.
        gen_kwargs: kwargs of the SB3 algorithm over :attr:`algo_defaults`
            (``replay_buffer_class`` is always :class:`RelabelingReplayBuffer`).
        policy_kwargs: SB3 policy kwargs (default: :attr:`default_net_arch` and the observation
            normaliser fit on the demos).
        total_timesteps: env-step cap (default 50K); never exceeded.
        eval_every: env steps between evaluations (0: only at the end).
        eval_episodes: episodes per evaluation.
        log_every: env steps between logger dumps.
        expert_trajectories: demos for ``d_dtw`` (default the demonstrations).
        log_dir: folder for ``progress.csv``, TensorBoard, ``evals.csv``, ``best_model.zip``,
            ``final_model.zip``.
        log_formats: SB3 logger formats.
        seed: seeds the env, the generator, the reward model and its batches.
        device: torch device.
    """

    algo_class: type[OffPolicyAlgorithm] = SAC
    algo_defaults: dict[str, Any] = {}
    default_net_arch: Any = [256, 256]
    #: Whether the demonstrations' actions are read (and checked against the action box).
    uses_expert_actions = False

    def __init__(
        self,
        task: str,
        demonstrations: Any,
        *,
        gen_kwargs: dict[str, Any] | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        total_timesteps: int = DEFAULT_TOTAL_TIMESTEPS,
        eval_every: int = 5000,
        eval_episodes: int = DEFAULT_EVAL_EPISODES,
        log_every: int = 1000,
        expert_trajectories: Any = None,
        log_dir: str | os.PathLike | None = None,
        log_formats: Sequence[str] = ("csv", "tensorboard"),
        seed: int = 0,
        device: str | th.device = "auto",
    ) -> None:
        import acgym

        if int(total_timesteps) < 1:
            raise ValueError(f"total_timesteps must be >= 1, got {total_timesteps}")
        if int(eval_every) < 0 or int(log_every) < 1:
            raise ValueError(f"eval_every must be >= 0 and log_every >= 1, got {eval_every}, "
                             f"{log_every}")
        self.spec = acgym.get_task(task)
        self.task = self.spec.id
        self.seed = int(seed)
        self.device = get_device(device)
        self.rng = np.random.default_rng(self.seed)
        th.manual_seed(self.seed)
        self.torch_gen = th.Generator().manual_seed(self.seed)
        self.total_timesteps = int(total_timesteps)
        self.eval_every, self.log_every = int(eval_every), int(log_every)
        self.log_dir = None if log_dir is None else os.fspath(log_dir)
        self.logger = make_logger(self.log_dir, log_formats)

        venv = make_vec_env(self.spec.id, n_envs=1, seed=self.seed)
        self.observation_space, self.action_space = venv.observation_space, venv.action_space
        self.demos = as_transitions(demonstrations, self.observation_space, self.action_space,
                                    check_action_bounds=self.uses_expert_actions)
        if expert_trajectories is None and not hasattr(demonstrations, "obs"):
            expert_trajectories = as_trajectories(demonstrations)
        self.expert_trajectories = expert_trajectories
        self.expert = {k: th.as_tensor(np.asarray(getattr(self.demos, k)), dtype=th.float32,
                                       device=self.device)
                       for k in ("obs", "acts", "next_obs", "dones")}

        kwargs = dict(self.algo_defaults)
        kwargs["buffer_size"] = min(int(kwargs.get("buffer_size", 10**6)), self.total_timesteps)
        kwargs.update(gen_kwargs or {})
        if kwargs.pop("replay_buffer_class", RelabelingReplayBuffer) is not \
                RelabelingReplayBuffer:
            raise ValueError(f"{type(self).__name__} needs its RelabelingReplayBuffer; do not "
                             "pass replay_buffer_class")
        pk: dict[str, Any] = {"net_arch": self.default_net_arch}
        pk.update(normalizer_kwargs(self.demos.obs))
        pk.update(policy_kwargs or {})
        self.algo = self.make_algo(venv, pk, kwargs)
        self.buffer: RelabelingReplayBuffer = self.algo.replay_buffer
        self.buffer.reward_fn = self._relabel
        self.algo.set_logger(self.logger)
        self.tracker = EvalTracker(self.task, self.expert_trajectories,
                                   n_episodes=eval_episodes, seed=self.seed,
                                   log_dir=self.log_dir, logger=self.logger,
                                   save_best=self._save_best)
        self._last_eval_step = 0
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

    def on_step(self, step: int) -> dict[str, float] | None:
        """Called after every env step ``step`` (before it is stored); update the reward
        model on its cadence and return stats to log (or None)."""
        return None

    # ----------------------------------------------------------------- protocol
    @property
    def env_steps(self) -> int:
        """Env steps taken by the generator so far (evaluation excluded)."""
        return int(self.algo.num_timesteps)

    @property
    def policy(self):
        """The generator's SB3 policy."""
        return self.algo.policy

    def _save_best(self, path: str | None) -> None:
        if path is not None:
            self.algo.save(path)

    def evaluate(self) -> dict[str, float]:
        """Evaluate the generator now (keeps the best checkpoint); returns the summary."""
        summary, _ = self.tracker.evaluate(self.algo, self.env_steps)
        self._last_eval_step = self.env_steps
        return summary

    def _after_env_step(self) -> None:
        step = self.env_steps
        stats = self.on_step(step)
        if stats:
            for key, value in stats.items():
                self.logger.record(f"reward_model/{key}", value)
        if self.eval_every and step - self._last_eval_step >= self.eval_every:
            self.evaluate()
        if step % self.log_every == 0:
            self._dump(step)

    def _dump(self, step: int) -> None:
        if step == self._last_dump:
            return
        self._last_dump = step
        infos = list(self.algo.ep_info_buffer or [])
        if infos:
            self.logger.record("rollout/ep_rew_mean", float(np.mean([e["r"] for e in infos])))
            self.logger.record("rollout/ep_len_mean", float(np.mean([e["l"] for e in infos])))
        self.logger.record("time/env_steps", step)
        if self._t0 is not None:
            self.logger.record("time/fps", step / max(time.time() - self._t0, 1e-9))
        self.logger.dump(step)

    def train(self, total_timesteps: int | None = None, progress: bool = False
              ) -> OffPolicyImitation:
        """Run the generator (and the reward model's updates) to the env-step cap.

        Args:
            total_timesteps: cap on env steps (default the constructor's).
            progress: SB3's progress bar.

        Returns:
            self.
        """
        if total_timesteps is not None:
            if int(total_timesteps) < 1:
                raise ValueError(f"total_timesteps must be >= 1, got {total_timesteps}")
            self.total_timesteps = int(total_timesteps)
        self._t0 = time.time() if self._t0 is None else self._t0
        remaining = self.total_timesteps - self.env_steps
        if remaining > 0:
            self.algo.learn(total_timesteps=remaining, callback=_Hook(self), log_interval=None,
                            reset_num_timesteps=False, progress_bar=progress)
        if self._last_eval_step != self.env_steps or self.tracker.best is None:
            self.evaluate()
            self._last_dump = -1  # dump the final evaluation even if this step was dumped
        self._dump(self.env_steps)
        if self.log_dir is not None:
            self.algo.save(os.path.join(self.log_dir, "final_model.zip"))
        return self

    @classmethod
    def load_policy(cls, path: str | os.PathLike, device: str | th.device = "cpu"
                    ) -> OffPolicyAlgorithm:
        """A saved checkpoint as the SB3 algorithm (has ``predict``)."""
        return cls.algo_class.load(path, device=device)

    def close(self) -> None:
        """Close the env and the logger."""
        self.algo.get_env().close()
        self.logger.close()


# --------------------------------------------------------------------------- CFIL
class CoupledFlows(nn.Module):
    """CFIL's coupled flows on inputs ``x (B, D)``.

    ``flow_agent`` models the learner's distribution, ``flow_expert`` the expert's (their
    regulariser says so); inputs are z-normalised by the experts' statistics before the flows.

    Args:
        mean, std: ``(D,)`` normalisation (raw inputs -> flow inputs).
        n_blocks: MADE blocks per flow (CFIL: 1).
        hidden: MADE hidden widths (CFIL: ``(256, 256)``).
        tanh_scale: ``(c1, c2)``: ``x = c2 * tanh(log_ratio / c1)`` (CFIL: ``(15, 6)``;
            None: no squashing).
        smooth: multiplicative smoothing noise (CFIL: 0.5; 0: none).
        reg_weight: weight of the flow regulariser (CFIL: 1).
    """

    def __init__(self, mean: Sequence[float], std: Sequence[float], *, n_blocks: int = 1,
                 hidden: Sequence[int] = (256, 256),
                 tanh_scale: tuple[float, float] | None = (15.0, 6.0), smooth: float = 0.5,
                 reg_weight: float = 1.0) -> None:
        super().__init__()
        mean_t, std_t = th.as_tensor(mean, dtype=th.float32), th.as_tensor(std, dtype=th.float32)
        dim = int(mean_t.numel())
        self.register_buffer("mean", mean_t.reshape(dim))
        self.register_buffer("std", std_t.reshape(dim))
        self.flow_agent = MAF(dim, n_blocks, hidden)
        self.flow_expert = MAF(dim, n_blocks, hidden)
        if tanh_scale is not None and not (tanh_scale[0] > 0 and tanh_scale[1] > 0):
            raise ValueError(f"tanh_scale must be two positive numbers, got {tanh_scale}")
        self.tanh_scale = None if tanh_scale is None else tuple(float(c) for c in tanh_scale)
        self.smooth = float(smooth)
        self.reg_weight = float(reg_weight)

    def smoothed(self, x: th.Tensor, generator: th.Generator | None = None) -> th.Tensor:
        """``x + smooth * (x + 0.001) * (U - 1/2)`` per entry (CFIL's smoother)."""
        if self.smooth <= 0:
            return x
        u = th.rand(x.shape, generator=generator).to(x.device)
        return x + self.smooth * (x + 0.001) * (u - 0.5)

    def normalise(self, x: th.Tensor) -> th.Tensor:
        """Raw ``(B, D)`` -> flow inputs ``(B, D)``."""
        return ((x - self.mean) / self.std).clamp(-10.0, 10.0)

    def log_ratio(self, x: th.Tensor) -> th.Tensor:
        """The (squashed) ``x = log p_agent - log p_expert`` of raw ``x (B, D)`` -> ``(B,)``."""
        z = self.normalise(x)
        r = self.flow_agent.log_prob(z) - self.flow_expert.log_prob(z)
        if self.tanh_scale is None:
            return r
        c1, c2 = self.tanh_scale
        return c2 * th.tanh(r / c1)

    def dv_loss(self, expert: th.Tensor, agent: th.Tensor) -> th.Tensor:
        """Donsker-Varadhan ``log mean_expert e^x - mean_agent x`` of raw batches."""
        xe = self.log_ratio(expert)
        return th.logsumexp(xe, dim=0) - math.log(len(xe)) - self.log_ratio(agent).mean()

    def loss(self, expert: th.Tensor, agent: th.Tensor,
             generator: th.Generator | None = None) -> tuple[th.Tensor, dict[str, float]]:
        """The training loss of raw batches (smoothed here): DV plus the flow regulariser."""
        expert, agent = self.smoothed(expert, generator), self.smoothed(agent, generator)
        dv = self.dv_loss(expert, agent)
        reg = -(self.flow_agent.log_prob(self.normalise(agent)).mean()
                + self.flow_expert.log_prob(self.normalise(expert)).mean())
        total = dv + self.reg_weight * reg
        return total, {"dv_loss": float(dv.detach()), "flow_nll": float(reg.detach())}

    def reward(self, x: th.Tensor) -> th.Tensor:
        """CFIL's reward ``c2 - x`` of raw ``x (B, D)`` (``-x`` without squashing)."""
        shift = 0.0 if self.tanh_scale is None else self.tanh_scale[1]
        return shift - self.log_ratio(x)


#: SAC defaults of CFIL's generator (the authors' spinningup SAC).
CFIL_SAC_DEFAULTS: dict[str, Any] = {"learning_rate": 1e-3, "batch_size": 100,
                                     "ent_coef": 0.2, "learning_starts": 2000, "tau": 0.005,
                                     "gamma": 0.99, "train_freq": 1, "gradient_steps": 1,
                                     "buffer_size": 10**6}

CFIL_INPUTS = ("s", "ss", "sa")


class CFIL(OffPolicyImitation):
    """CFIL-s / CFIL-sa with an SB3 SAC generator.

    Args:
        task: task id or label.
        demonstrations: expert or surrogate demos (their actions are read only with
            ``inputs="sa"``).
        inputs: ``"s"`` (CFIL-s), ``"ss"`` (``(s, s')``, the authors' other state-only
            option) or ``"sa"`` (CFIL-sa).
        action_source: with ``"sa"``, the learner's action the flows see: ``"applied"`` (the
            projected, executed one; default, as GAIL here) or ``"policy"`` (the generator's
            own, before projection).
        flow_blocks, flow_hidden: each MAF's MADE blocks and hidden widths.
        flow_lr: Adam learning rate of both flows.
        flow_update_every: env steps between flow updates (CFIL: 1000).
        flow_update_steps: Adam steps per update (CFIL: 10).
        flow_batch_size: expert and learner samples per step (CFIL: 100).
        agent_window: learner samples come from the newest ``agent_window`` transitions (None:
            the whole replay buffer, CFIL's default).
        tanh_scale, smooth, reg_weight: see :class:`CoupledFlows`.
        Others: as :class:`OffPolicyImitation` (``gen_kwargs`` over
            :data:`CFIL_SAC_DEFAULTS`).
    """

    algo_class = SAC
    algo_defaults = CFIL_SAC_DEFAULTS

    def __init__(self, task: str, demonstrations: Any, *, inputs: str = "s",
                 action_source: str = "applied", flow_blocks: int = 1,
                 flow_hidden: Sequence[int] = (256, 256), flow_lr: float = 1e-3,
                 flow_update_every: int = 1000, flow_update_steps: int = 10,
                 flow_batch_size: int = 100, agent_window: int | None = None,
                 tanh_scale: tuple[float, float] | None = (15.0, 6.0), smooth: float = 0.5,
                 reg_weight: float = 1.0, **kwargs) -> None:
        if inputs not in CFIL_INPUTS:
            raise ValueError(f"inputs must be one of {CFIL_INPUTS} (s: CFIL-s, sa: CFIL-sa), "
                             f"got {inputs!r}")
        if action_source not in ("applied", "policy"):
            raise ValueError(f"action_source must be 'applied' or 'policy', got "
                             f"{action_source!r}")
        for name, value in (("flow_update_every", flow_update_every),
                            ("flow_update_steps", flow_update_steps),
                            ("flow_batch_size", flow_batch_size)):
            if int(value) < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        self.inputs, self.action_source = inputs, action_source
        self.uses_expert_actions = inputs == "sa"
        super().__init__(task, demonstrations, **kwargs)
        expert_x = self.flow_inputs(self.expert_batch_all())
        mean, std = obs_statistics(expert_x.cpu().numpy())
        self.flows = CoupledFlows(mean, std, n_blocks=flow_blocks, hidden=flow_hidden,
                                  tanh_scale=tanh_scale, smooth=smooth,
                                  reg_weight=reg_weight).to(self.device)
        self.flow_optimizer = th.optim.Adam(self.flows.parameters(), lr=flow_lr)
        self.flow_update_every = int(flow_update_every)
        self.flow_update_steps = int(flow_update_steps)
        self.flow_batch_size = int(flow_batch_size)
        self.agent_window = agent_window
        self.flow_history: list[dict[str, float]] = []

    def expert_batch_all(self) -> Batch:
        """Every expert transition as a :data:`Batch`."""
        batch = dict(self.expert)
        batch["policy_acts"] = batch["acts"]
        return batch

    def flow_inputs(self, batch: Batch) -> th.Tensor:
        """The flows' input ``(B, D)`` of a batch: ``s``, ``(s, s')`` or ``(s, a)``."""
        if self.inputs == "s":
            return batch["obs"]
        if self.inputs == "ss":
            return th.cat([batch["obs"], batch["next_obs"]], dim=1)
        key = "acts" if self.action_source == "applied" else "policy_acts"
        return th.cat([batch["obs"], batch[key]], dim=1)

    def reward(self, batch: Batch) -> th.Tensor:
        return self.flows.reward(self.flow_inputs(batch))

    def dv_loss(self, n: int = 1000) -> float:
        """The DV loss (no smoothing) on ``n`` fresh expert and learner samples."""
        with th.no_grad():
            return float(self.flows.dv_loss(self.flow_inputs(self.expert_batch(n)),
                                            self.flow_inputs(self.agent_batch(
                                                n, self.agent_window))))

    def update_flows(self, n_steps: int | None = None) -> dict[str, float]:
        """Adam steps of the coupled flows; returns the last step's losses."""
        stats: dict[str, float] = {}
        self.flows.train()
        for _ in range(self.flow_update_steps if n_steps is None else int(n_steps)):
            expert = self.flow_inputs(self.expert_batch(self.flow_batch_size))
            agent = self.flow_inputs(self.agent_batch(self.flow_batch_size, self.agent_window))
            loss, stats = self.flows.loss(expert, agent, self.torch_gen)
            self.flow_optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.flow_optimizer.step()
        self.flows.eval()
        self.flow_history.append(stats)
        return stats

    def on_step(self, step: int) -> dict[str, float] | None:
        if step % self.flow_update_every == 0 and self.buffer.size() > 0:
            return self.update_flows()
        return None
