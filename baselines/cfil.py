"""CFIL (Freund et al., 2023): coupled flow imitation learning, on the shared off-policy
machinery of :mod:`baselines.offpolicy`.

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
    >>> cfil = CFIL("M+B", "acil/maze2d-expert-v0", inputs="s", seed=0,
    ...             log_dir="runs/cfil_s")                     # doctest: +SKIP
    >>> cfil.learn(50_000)                                     # doctest: +SKIP
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch as th
from stable_baselines3 import SAC
from torch import nn

from baselines.common import obs_statistics, optimize
from baselines.flows import MAF
from baselines.offpolicy import Batch, OffPolicyImitation
from baselines.settings import SettingsError, at_least, non_negative, one_of, positive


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
        env: an ACIL task id or label, a registered Gymnasium id or an env instance.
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

    def __init__(self, env: Any, demonstrations: Any, *, inputs: str = "s",
                 action_source: str = "applied", flow_blocks: int = 1,
                 flow_hidden: Sequence[int] = (256, 256), flow_lr: float = 1e-3,
                 flow_update_every: int = 1000, flow_update_steps: int = 10,
                 flow_batch_size: int = 100, agent_window: int | None = None,
                 tanh_scale: tuple[float, float] | None = (15.0, 6.0), smooth: float = 0.5,
                 reg_weight: float = 1.0, **settings: Any) -> None:
        one_of("CFIL", "inputs", inputs, CFIL_INPUTS, "s: CFIL-s, ss: (s, s'), sa: CFIL-sa")
        one_of("CFIL", "action_source", action_source, ("applied", "policy"))
        at_least("CFIL", 1, flow_blocks=flow_blocks, flow_update_every=flow_update_every,
                 flow_update_steps=flow_update_steps, flow_batch_size=flow_batch_size)
        positive("CFIL", flow_lr=flow_lr)
        non_negative("CFIL", smooth=smooth, reg_weight=reg_weight)
        if agent_window is not None:
            at_least("CFIL", 1, agent_window=agent_window)
        if tanh_scale is not None:
            if len(tuple(tanh_scale)) != 2:
                raise SettingsError(f"CFIL: tanh_scale must be two positive numbers (c1, c2) or "
                                    f"None, got {tanh_scale!r}")
            positive("CFIL", tanh_scale_c1=tanh_scale[0], tanh_scale_c2=tanh_scale[1])
        self.inputs, self.action_source = inputs, action_source
        self.uses_expert_actions = inputs == "sa"
        super().__init__(env, demonstrations, **settings)
        expert_x = self.flow_inputs(self.expert_batch_all())
        mean, std = obs_statistics(expert_x.cpu().numpy())
        self.flows = CoupledFlows(mean, std, n_blocks=flow_blocks, hidden=flow_hidden,
                                  tanh_scale=tanh_scale, smooth=smooth,
                                  reg_weight=reg_weight).to(self.device)
        self.flow_optimizer = th.optim.Adam(self.flows.parameters(), lr=flow_lr)
        self.flow_update_every = self.reward_update_every = int(flow_update_every)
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

        def loss_fn():
            expert = self.flow_inputs(self.expert_batch(self.flow_batch_size))
            agent = self.flow_inputs(self.agent_batch(self.flow_batch_size, self.agent_window))
            return self.flows.loss(expert, agent, self.torch_gen)

        history = optimize(self.flows, self.flow_optimizer, loss_fn,
                           self.flow_update_steps if n_steps is None else n_steps)
        stats = history[-1] if history else {}
        self.flow_history.append(stats)
        return stats

    def update_reward_model(self) -> dict[str, float]:
        return self.update_flows()
