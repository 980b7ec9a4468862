"""DIFO (Huang et al., 2024): diffusion imitation from observation, on an SB3 SAC generator.

The discriminator is a conditional DDPM (:class:`~baselines.diffusion.ConditionalDDPM`, cosine
schedule, 1000 steps, an MLP ``[256, 256, 256]`` with FiLM conditioning) over the next state
``s'`` given the state ``s`` and a label ``c`` in {agent = 0, expert = 1}; states are
z-normalised by the experts' statistics. With ``L_c(s, s')`` the denoising loss under label
``c``, the logit is ``logit_scale * (L_agent - L_expert)`` (high when the expert-conditioned
model explains the transition better), the loss is
``mse_weight * E_expert[L_expert] + bce_weight * BCE(logit, label)``, and the generator's reward
``softplus(logit) = -log(1 - D)`` is recomputed on every replay batch with ``t`` drawn from
``reward_t_range`` (the authors' 250..750).

Affordability on 2 CPU cores (the authors: 8 env steps, then 8 SAC and 8 discriminator updates,
about 50-70 ms per env step here): the discriminator takes ``disc_update_steps = 8`` Adam steps
every ``disc_update_every = 64`` env steps (one eighth of the authors' rate), each on 128 expert
and 128 learner samples; both labels are evaluated at the *same* ``(t, epsilon)`` in one batched
pass (common random numbers, a lower-variance logit). The SAC side keeps the authors' cadence
(8 env steps, 8 updates).

Example:
    >>> from baselines.difo import DIFO
    >>> difo = DIFO("M+B", "acil/maze2d-expert-v0", seed=0)   # doctest: +SKIP
    >>> difo.learn(50_000)                                    # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import SAC
from torch.nn import functional as F

from baselines.adversarial.common import bce_disc_loss
from baselines.common import Standardizer, optimize
from baselines.diffusion import ConditionalDDPM
from baselines.offpolicy import Batch, OffPolicyImitation
from baselines.settings import SettingsError, at_least, non_negative, positive

AGENT, EXPERT = 0, 1

#: SAC defaults of DIFO's generator (SB3's SAC with the authors' 8-step cadence).
DIFO_SAC_DEFAULTS: dict[str, Any] = {"learning_rate": 3e-4, "batch_size": 256,
                                     "learning_starts": 2000, "train_freq": 8,
                                     "gradient_steps": 8, "tau": 0.005, "gamma": 0.99,
                                     "buffer_size": 10**6}


class DIFO(OffPolicyImitation):
    """DIFO with an SB3 SAC generator in the task's constrained env.

    Args:
        env: an ACIL task id or label, a registered Gymnasium id or an env instance.
        demonstrations: expert or surrogate demos; only their states are used.
        hidden: denoiser hidden widths (DIFO: ``(256, 256, 256)``).
        emb_dim: denoiser embedding width (default ``max(32, 4 * obs_dim)``).
        n_diffusion_steps: DDPM steps ``T`` (DIFO: 1000).
        logit_scale: ``logit = logit_scale * (L_agent - L_expert)`` (DIFO: 10).
        mse_weight: weight of ``E_expert[L_expert]``.
        bce_weight: ``lambda_BCE``.
        disc_lr: Adam learning rate of the denoiser.
        disc_update_every: env steps between discriminator updates.
        disc_update_steps: Adam steps per update.
        disc_batch_size: expert and learner samples per step.
        reward_t_range: ``[low, high)`` of the timesteps of the reward's losses.
        reward_n_samples: ``(t, epsilon)`` draws averaged per reward.
        Others: as :class:`~baselines.offpolicy.OffPolicyImitation` (``gen_kwargs`` over
            :data:`DIFO_SAC_DEFAULTS`).
    """

    algo_class = SAC
    algo_defaults = DIFO_SAC_DEFAULTS

    def __init__(self, env: Any, demonstrations: Any, *,
                 hidden: Sequence[int] = (256, 256, 256), emb_dim: int | None = None,
                 n_diffusion_steps: int = 1000, logit_scale: float = 10.0,
                 mse_weight: float = 1.0, bce_weight: float = 1.0, disc_lr: float = 3e-4,
                 disc_update_every: int = 64, disc_update_steps: int = 8,
                 disc_batch_size: int = 128, reward_t_range: tuple[int, int] = (250, 750),
                 reward_n_samples: int = 1, **settings: Any) -> None:
        at_least("DIFO", 1, disc_update_every=disc_update_every,
                 disc_update_steps=disc_update_steps, disc_batch_size=disc_batch_size,
                 reward_n_samples=reward_n_samples, n_diffusion_steps=n_diffusion_steps)
        if emb_dim is not None:
            at_least("DIFO", 1, emb_dim=emb_dim)
        if len(tuple(reward_t_range)) != 2 or not all(
                isinstance(v, (int, np.integer)) for v in reward_t_range):
            raise SettingsError(f"DIFO: reward_t_range must be two integers (low, high), got "
                                f"{reward_t_range!r}")
        low, high = (int(v) for v in reward_t_range)
        if not 0 <= low < high <= int(n_diffusion_steps):
            raise SettingsError(f"DIFO: reward_t_range must satisfy 0 <= low < high <= "
                                f"n_diffusion_steps ({n_diffusion_steps}), got {reward_t_range}")
        non_negative("DIFO", mse_weight=mse_weight, bce_weight=bce_weight)
        positive("DIFO", logit_scale=logit_scale, disc_lr=disc_lr)
        super().__init__(env, demonstrations, **settings)
        obs_dim = int(np.prod(self.observation_space.shape))
        self.ddpm = ConditionalDDPM(obs_dim, obs_dim, hidden, emb_dim,
                                    n_steps=n_diffusion_steps).to(self.device)
        self.obs_norm = Standardizer(obs_dim).to(self.device)
        self.obs_norm.set_statistics(self.demos.obs)
        self.disc_optimizer = th.optim.Adam(self.ddpm.parameters(), lr=disc_lr)
        self.logit_scale, self.mse_weight, self.bce_weight = (float(logit_scale),
                                                              float(mse_weight),
                                                              float(bce_weight))
        self.disc_update_every = self.reward_update_every = int(disc_update_every)
        self.disc_update_steps = int(disc_update_steps)
        self.disc_batch_size = int(disc_batch_size)
        self.reward_t_range = (low, high)
        self.reward_n_samples = int(reward_n_samples)
        self.disc_history: list[dict[str, float]] = []

    # ----------------------------------------------------------------- discriminator
    def denoising_losses(self, batch: Batch, t_range: tuple[int, int] | None = None
                         ) -> th.Tensor:
        """``(2, B)``: ``L_agent`` (row 0) and ``L_expert`` (row 1) of the batch's ``s'`` given
        ``s``, at shared ``(t, epsilon)``."""
        return self.ddpm.losses(self.obs_norm(batch["next_obs"]), self.obs_norm(batch["obs"]),
                                labels=(AGENT, EXPERT), t_range=t_range,
                                generator=self.torch_gen)

    def logits(self, batch: Batch, t_range: tuple[int, int] | None = None,
               n_samples: int = 1) -> th.Tensor:
        """``logit_scale * (L_agent - L_expert)`` averaged over ``n_samples`` draws, ``(B,)``."""
        out = 0.0
        for _ in range(int(n_samples)):
            losses = self.denoising_losses(batch, t_range)
            out = out + self.logit_scale * (losses[AGENT] - losses[EXPERT])
        return out / int(n_samples)

    def reward(self, batch: Batch) -> th.Tensor:
        """``softplus(logit)`` with ``t`` in :attr:`reward_t_range`, ``(B,)``."""
        return F.softplus(self.logits(batch, self.reward_t_range, self.reward_n_samples))

    def _disc_loss(self, expert: Batch, agent: Batch, t_range: tuple[int, int] | None
                   ) -> tuple[th.Tensor, dict[str, float]]:
        le, la = self.denoising_losses(expert, t_range), self.denoising_losses(agent, t_range)
        mse = le[EXPERT].mean()
        bce, stats = bce_disc_loss(self.logit_scale * (le[AGENT] - le[EXPERT]),
                                   self.logit_scale * (la[AGENT] - la[EXPERT]))
        stats["disc_bce"] = stats.pop("disc_loss")
        loss = self.mse_weight * mse + self.bce_weight * bce
        return loss, {"diffusion_loss": float(mse.detach()), **stats}

    def disc_stats(self, n: int = 1000) -> dict[str, float]:
        """The discriminator's terms on fresh batches (training timesteps), without updating.
        """
        with th.no_grad():
            return self._disc_loss(self.expert_batch(n), self.agent_batch(n), None)[1]

    def train_disc(self, n_steps: int | None = None) -> dict[str, float]:
        """Adam steps of the denoiser; returns the last step's terms."""
        history = optimize(self.ddpm, self.disc_optimizer,
                           lambda: self._disc_loss(self.expert_batch(self.disc_batch_size),
                                                   self.agent_batch(self.disc_batch_size), None),
                           self.disc_update_steps if n_steps is None else n_steps)
        stats = history[-1] if history else {}
        self.disc_history.append(stats)
        return stats

    def update_reward_model(self) -> dict[str, float]:
        return self.train_disc()
