"""SAIL's generator: SB3 PPO whose policy loss is the scaled KL to a state-alignment prior.

:class:`SAILPPO` adds a small clipped-surrogate term (``ppo_coef``) and can freeze the policy
(value function only) for SAIL's warm-up; the learner (:class:`~baselines.sail.SAIL`) sets its
prior mean function.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch as th
from stable_baselines3 import PPO
from torch.nn import functional as F

from baselines.settings import non_negative, positive


class SAILPPO(PPO):
    """SB3 PPO with SAIL's policy loss.

    Per minibatch::

        loss = prior_loss + ppo_coef * clipped_surrogate + vf_coef * value_loss
        prior_loss = mean_B sum_A [ sigma^2 + (mu - mu_p(s))^2 - 2 sigma_p^2 log sigma ]
                   = 2 sigma_p^2 KL(N(mu, sigma^2) || N(mu_p, sigma_p^2)) + const

    (SAIL's ``meta_ppo_step`` with ``lam2 = 2 sigma_p^2``, ``lam1 = ppo_coef``), where ``mu_p``
    is :attr:`prior_mean_fn` (set by :class:`~baselines.sail.SAIL`; plain PPO while it is
    None). With :attr:`freeze_policy` only the value function learns. Saved and loaded as any
    PPO (``PPO.load`` restores the policy; the prior is not saved).

    Args:
        prior_std: ``sigma_p`` in action units (default ``sqrt(0.005)``, SAIL's ``lam2=0.01``).
        ppo_coef: weight of the clipped surrogate (SAIL: 0.001).
        Others: as SB3 ``PPO``.
    """

    def __init__(self, *args, prior_std: float = math.sqrt(0.005), ppo_coef: float = 1e-3,
                 **kwargs) -> None:
        positive("SAILPPO", prior_std=prior_std)
        non_negative("SAILPPO", ppo_coef=ppo_coef)
        self.prior_std = float(prior_std)
        self.ppo_coef = float(ppo_coef)
        self.prior_mean_fn: Callable[[th.Tensor], th.Tensor] | None = None
        self.freeze_policy = False
        super().__init__(*args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "prior_mean_fn"]

    def train(self) -> None:
        """One PPO update on the rollout buffer with SAIL's loss."""
        if self.prior_mean_fn is None and not self.freeze_policy:
            return super().train()
        policy = self.policy
        policy.set_training_mode(True)
        self._update_learning_rate(policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)
        two_var = 2.0 * self.prior_std ** 2
        logs: dict[str, list[float]] = {"value_loss": [], "prior_loss": [], "surrogate": [],
                                        "prior_mse": [], "std": []}
        for _ in range(self.n_epochs):
            for data in self.rollout_buffer.get(self.batch_size):
                obs = data.observations
                features = policy.extract_features(obs)
                latent_pi, latent_vf = policy.mlp_extractor(features)
                values = policy.value_net(latent_vf).flatten()
                value_loss = F.mse_loss(data.returns, values)
                loss = self.vf_coef * value_loss
                if not self.freeze_policy:
                    dist = policy._get_action_dist_from_latent(latent_pi)
                    log_prob = dist.log_prob(data.actions)
                    adv = data.advantages
                    if self.normalize_advantage and len(adv) > 1:
                        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                    ratio = th.exp(log_prob - data.old_log_prob)
                    surrogate = -th.min(adv * ratio,
                                        adv * th.clamp(ratio, 1 - clip_range, 1 + clip_range)
                                        ).mean()
                    mean, std = dist.distribution.mean, dist.distribution.stddev
                    with th.no_grad():
                        prior_mu = self.prior_mean_fn(obs)
                    sq = (mean - prior_mu) ** 2
                    prior_loss = (std ** 2 + sq - two_var * th.log(std)).sum(-1).mean()
                    loss = loss + prior_loss + self.ppo_coef * surrogate
                    logs["prior_loss"].append(float(prior_loss.detach()))
                    logs["surrogate"].append(float(surrogate.detach()))
                    logs["prior_mse"].append(float(sq.mean().detach()))
                    logs["std"].append(float(std.mean().detach()))
                logs["value_loss"].append(float(value_loss.detach()))
                policy.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                th.nn.utils.clip_grad_norm_(policy.parameters(), self.max_grad_norm)
                policy.optimizer.step()
        self._n_updates += self.n_epochs
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/value_loss", float(np.mean(logs["value_loss"])))
        self.logger.record("train/policy_frozen", float(self.freeze_policy))
        for key in ("prior_loss", "surrogate", "prior_mse", "std"):
            if logs[key]:
                self.logger.record(f"sail/{key}", float(np.mean(logs[key])))
        return None

