"""OPOLO (Zhu et al., 2020): off-policy learning from observations, on an SB3 TD3 generator.

* **Reward**: a state-transition discriminator ``D(s, s')`` (``[256, 256]`` tanh, inputs
  z-normalised by the experts' statistics), binary cross-entropy (expert = 1) with an entropy
  bonus (0.001) and a gradient penalty (10), updated every ``disc_update_every`` env steps
  (10 Adam steps); the reward ``-log(1 - D) = softplus(logit)`` is recomputed on every replay
  batch (:class:`~baselines.offpolicy.RelabelingReplayBuffer`).
* **Critic** (:class:`OPOLOTD3`): TD3's clipped double-Q regression with the ``(1 - done)``
  mask the authors' code lacks, plus the DICE-style term
  ``2 alpha (1 - gamma) E_replay[min_i Q_i(s, pi(s))]`` (replay states stand in for the initial
  states, as in the authors' code).
* **Actor**: ``-2 alpha (1 - gamma) E[min_i Q_i(s, pi(s))] + lambda E_expert ||pi(s_e) -
  IDM(s_e, s'_e)||^2``: inverse-action regularisation with an inverse dynamics model
  (:class:`~baselines.bco.InverseDynamicsModel`, ``[256, 256]``) fit on the learner's replay
  data (applied, projected actions): pretrained when learning starts, then 50 steps every 500
  env steps.

Defaults (the authors'): ``alpha = 0.1``, ``lambda = 0.1`` (their Hopper: 0.01 / 0.01), lr
3e-4, batch 100, one update per env step, policy delay 2, Gaussian exploration 0.1, actor and
critics ``[400, 300]``. Their 10K random warm-up would be 20% of a 50K budget; here it is 2K.

Example:
    >>> from baselines.opolo import OPOLO
    >>> opolo = OPOLO("M+B", "acil/maze2d-expert-v0", seed=0)   # doctest: +SKIP
    >>> opolo.learn(50_000)                                     # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import TD3
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.utils import polyak_update
from torch import nn
from torch.nn import functional as F

from baselines.adversarial.common import bce_disc_loss, gradient_penalty, mlp
from baselines.bco import InverseDynamicsModel
from baselines.common import Standardizer, optimize
from baselines.offpolicy import Batch, OffPolicyImitation, RelabelingReplayBuffer
from baselines.settings import at_least, non_negative, positive

#: TD3 defaults of OPOLO's generator (``action_noise`` is added as Gaussian noise of
#: :attr:`OPOLO.exploration_noise`).
OPOLO_TD3_DEFAULTS: dict[str, Any] = {"learning_rate": 3e-4, "batch_size": 100,
                                      "learning_starts": 2000, "train_freq": 1,
                                      "gradient_steps": 1, "policy_delay": 2, "tau": 0.005,
                                      "gamma": 0.99, "buffer_size": 10**6}


class TransitionDiscriminator(nn.Module):
    """``D(s, s')`` logits: an MLP on ``[(s - mean) / std, (s' - mean) / std]``.

    Args:
        obs_dim: observation size.
        hidden: hidden widths (OPOLO: ``(256, 256)``).
        activation: hidden activation (OPOLO: tanh).
    """

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (256, 256),
                 activation: type[nn.Module] = nn.Tanh) -> None:
        super().__init__()
        self.net = mlp(2 * obs_dim, hidden, 1, activation=activation)
        self.obs_norm = Standardizer(obs_dim)

    def set_statistics(self, obs: np.ndarray) -> None:
        """Normalise by the mean / std of ``obs (N, obs_dim)``."""
        self.obs_norm.set_statistics(obs)

    def inputs(self, obs: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        """The normalised input ``(B, 2 obs_dim)``."""
        return th.cat([self.obs_norm(obs), self.obs_norm(next_obs)], dim=1)

    def logits(self, z: th.Tensor) -> th.Tensor:
        """Logits ``(B,)`` of normalised inputs ``z (B, 2 obs_dim)``."""
        return self.net(z).squeeze(-1)

    def forward(self, obs: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        """Logits ``(B,)``, high for expert-like transitions."""
        return self.logits(self.inputs(obs, next_obs))


class OPOLOTD3(TD3):
    """SB3 TD3 with OPOLO's critic and actor losses.

    :attr:`expert_sampler` (set by :class:`OPOLO`) returns ``(s_e (B, obs_dim), a_inv (B,
    act_dim))`` with ``a_inv`` the IDM's inverse actions scaled to ``[-1, 1]``; while it is None
    the actor has no inverse-action term. Saved and loaded as any TD3 (``TD3.load``).

    Args:
        dice_alpha: ``alpha`` of the DICE term (OPOLO: 0.1).
        idm_coef: ``lambda`` of the inverse-action term (OPOLO: 0.1).
        Others: as SB3 ``TD3``.
    """

    def __init__(self, *args, dice_alpha: float = 0.1, idm_coef: float = 0.1, **kwargs) -> None:
        non_negative("OPOLOTD3", dice_alpha=dice_alpha, idm_coef=idm_coef)
        self.dice_alpha, self.idm_coef = float(dice_alpha), float(idm_coef)
        self.expert_sampler: Callable[[], tuple[th.Tensor, th.Tensor]] | None = None
        super().__init__(*args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "expert_sampler"]

    def critic_targets(self, data) -> th.Tensor:
        """``r + gamma (1 - done) min_i Q'_i(s', pi'(s') + clipped noise)``, ``(B, 1)``."""
        with th.no_grad():
            noise = data.actions.clone().normal_(0, self.target_policy_noise)
            noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
            next_actions = (self.actor_target(data.next_observations) + noise).clamp(-1, 1)
            next_q = th.cat(self.critic_target(data.next_observations, next_actions), dim=1)
            next_q = next_q.min(dim=1, keepdim=True)[0]
            return data.rewards + (1 - data.dones) * self.gamma * next_q

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        dice = 2.0 * self.dice_alpha * (1.0 - self.gamma)
        logs: dict[str, list[float]] = {"critic_loss": [], "actor_loss": [], "dice_q": [],
                                        "idm_reg": []}
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            target = self.critic_targets(data)
            td = sum(F.mse_loss(q, target) for q in self.critic(data.observations,
                                                                 data.actions))
            with th.no_grad():
                pi_actions = self.actor(data.observations)
            q_pi = th.cat(self.critic(data.observations, pi_actions), dim=1).min(dim=1)[0]
            critic_loss = 0.5 * td + dice * q_pi.mean()
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()
            logs["critic_loss"].append(float(critic_loss.detach()))
            logs["dice_q"].append(float(q_pi.mean().detach()))

            if self._n_updates % self.policy_delay == 0:
                q_pi = th.cat(self.critic(data.observations, self.actor(data.observations)),
                              dim=1).min(dim=1)[0]
                actor_loss = -dice * q_pi.mean()
                if self.expert_sampler is not None and self.idm_coef > 0:
                    s_e, a_inv = self.expert_sampler()
                    reg = F.mse_loss(self.actor(s_e), a_inv)
                    actor_loss = actor_loss + self.idm_coef * reg
                    logs["idm_reg"].append(float(reg.detach()))
                self.actor.optimizer.zero_grad()
                actor_loss.backward()
                self.actor.optimizer.step()
                logs["actor_loss"].append(float(actor_loss.detach()))
                polyak_update(self.critic.parameters(), self.critic_target.parameters(),
                              self.tau)
                polyak_update(self.actor.parameters(), self.actor_target.parameters(),
                              self.tau)
                polyak_update(self.critic_batch_norm_stats,
                              self.critic_batch_norm_stats_target, 1.0)
                polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target,
                              1.0)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in logs.items():
            if values:
                self.logger.record(f"train/{key}", float(np.mean(values)))


class OPOLO(OffPolicyImitation):
    """OPOLO with an SB3 TD3 generator (:class:`OPOLOTD3`) in the task's constrained env.

    Args:
        env: an ACIL task id or label, a registered Gymnasium id or an env instance.
        demonstrations: expert or surrogate demos; only their states are used.
        dice_alpha: ``alpha`` (default 0.1).
        idm_coef: ``lambda`` (default 0.1).
        exploration_noise: std of the Gaussian exploration noise (scaled actions).
        disc_hidden, disc_lr: the discriminator ``D(s, s')`` and its Adam learning rate.
        disc_update_every: env steps between discriminator updates (OPOLO: 500).
        disc_update_steps: Adam steps per update (OPOLO: 10).
        disc_batch_size: expert and learner samples per step.
        gp_coef: gradient-penalty weight (OPOLO: 10).
        disc_ent_coef: entropy bonus of the discriminator loss (OPOLO: 0.001).
        idm_hidden, idm_lr: the IDM.
        idm_warmup_steps: IDM Adam steps when learning starts (OPOLO: 2500).
        idm_update_every: env steps between IDM refits (OPOLO: 500).
        idm_update_steps: Adam steps per refit (OPOLO: 50).
        idm_batch_size: IDM batch (and expert batch of the inverse-action term: the TD3 batch).
        Others: as :class:`~baselines.offpolicy.OffPolicyImitation` (``gen_kwargs`` over
            :data:`OPOLO_TD3_DEFAULTS`).
    """

    algo_class = OPOLOTD3
    algo_defaults = OPOLO_TD3_DEFAULTS
    default_net_arch = [400, 300]
    managed_gen_kwargs = ("dice_alpha", "idm_coef")

    def __init__(self, env: Any, demonstrations: Any, *, dice_alpha: float = 0.1,
                 idm_coef: float = 0.1, exploration_noise: float = 0.1,
                 disc_hidden: Sequence[int] = (256, 256), disc_lr: float = 3e-4,
                 disc_update_every: int = 500, disc_update_steps: int = 10,
                 disc_batch_size: int = 100, gp_coef: float = 10.0,
                 disc_ent_coef: float = 1e-3, idm_hidden: Sequence[int] = (256, 256),
                 idm_lr: float = 3e-4, idm_warmup_steps: int = 2500,
                 idm_update_every: int = 500, idm_update_steps: int = 50,
                 idm_batch_size: int = 100, **settings: Any) -> None:
        at_least("OPOLO", 1, disc_update_every=disc_update_every,
                 disc_update_steps=disc_update_steps, disc_batch_size=disc_batch_size,
                 idm_update_every=idm_update_every, idm_batch_size=idm_batch_size)
        at_least("OPOLO", 0, idm_warmup_steps=idm_warmup_steps,
                 idm_update_steps=idm_update_steps)
        non_negative("OPOLO", dice_alpha=dice_alpha, idm_coef=idm_coef,
                     exploration_noise=exploration_noise, gp_coef=gp_coef,
                     disc_ent_coef=disc_ent_coef)
        positive("OPOLO", disc_lr=disc_lr, idm_lr=idm_lr)
        self.dice_alpha, self.idm_coef = float(dice_alpha), float(idm_coef)
        self.exploration_noise = float(exploration_noise)
        super().__init__(env, demonstrations, **settings)
        obs_dim = int(np.prod(self.observation_space.shape))
        self.disc = TransitionDiscriminator(obs_dim, disc_hidden).to(self.device)
        self.disc.set_statistics(self.demos.obs)
        self.disc_optimizer = th.optim.Adam(self.disc.parameters(), lr=disc_lr)
        self.disc_update_every, self.disc_update_steps = int(disc_update_every), int(
            disc_update_steps)
        self.disc_batch_size, self.gp_coef = int(disc_batch_size), float(gp_coef)
        self.disc_ent_coef = float(disc_ent_coef)
        self.idm = InverseDynamicsModel(self.observation_space, self.action_space,
                                        idm_hidden).to(self.device)
        self.idm_optimizer = th.optim.Adam(self.idm.parameters(), lr=idm_lr)
        self.idm_warmup_steps, self.idm_update_every = int(idm_warmup_steps), int(
            idm_update_every)
        self.idm_update_steps, self.idm_batch_size = int(idm_update_steps), int(idm_batch_size)
        self.idm_ready = False
        low = th.as_tensor(self.action_space.low, dtype=th.float32, device=self.device)
        high = th.as_tensor(self.action_space.high, dtype=th.float32, device=self.device)
        self._act_low, self._act_span = low, high - low
        self.history: dict[str, list[dict[str, float]]] = {"disc": [], "idm": []}

    def make_algo(self, venv, policy_kwargs, kwargs):
        n = int(np.prod(venv.action_space.shape))
        kwargs.setdefault("action_noise", NormalActionNoise(
            np.zeros(n), self.exploration_noise * np.ones(n)) if self.exploration_noise > 0
            else None)
        return OPOLOTD3("MlpPolicy", venv, policy_kwargs=policy_kwargs,
                        replay_buffer_class=RelabelingReplayBuffer, seed=self.seed,
                        device=self.device, verbose=0, dice_alpha=self.dice_alpha,
                        idm_coef=self.idm_coef, **kwargs)

    @classmethod
    def _load_checkpoint(cls, path: str, device) -> TD3:
        """A saved OPOLO checkpoint as an SB3 ``TD3`` (has ``predict``)."""
        return TD3.load(path, device=device)

    def _after_load(self) -> None:
        super()._after_load()
        if self.idm_ready:
            self.algo.expert_sampler = self.inverse_actions

    # ----------------------------------------------------------------- reward
    def reward(self, batch: Batch) -> th.Tensor:
        """``-log(1 - D(s, s')) = softplus(logit)``, ``(B,)``."""
        return F.softplus(self.disc(batch["obs"], batch["next_obs"]))

    def disc_stats(self, n: int = 1000) -> dict[str, float]:
        """Discriminator loss (BCE) and accuracies on fresh batches, without updating."""
        with th.no_grad():
            return bce_disc_loss(self.disc(*self._pair(self.expert_batch(n))),
                                 self.disc(*self._pair(self.agent_batch(n))))[1]

    @staticmethod
    def _pair(batch: Batch) -> tuple[th.Tensor, th.Tensor]:
        return batch["obs"], batch["next_obs"]

    def train_disc(self, n_steps: int | None = None) -> dict[str, float]:
        """Discriminator Adam steps: BCE - entropy bonus + gradient penalty."""

        def loss_fn():
            ze = self.disc.inputs(*self._pair(self.expert_batch(self.disc_batch_size)))
            za = self.disc.inputs(*self._pair(self.agent_batch(self.disc_batch_size)))
            le, la = self.disc.logits(ze), self.disc.logits(za)
            bce, _ = bce_disc_loss(le, la)
            logits = th.cat([le, la])
            entropy = F.binary_cross_entropy_with_logits(logits, th.sigmoid(logits))
            loss = bce - self.disc_ent_coef * entropy
            if self.gp_coef > 0:
                loss = loss + self.gp_coef * gradient_penalty(self.disc.logits, ze, za,
                                                              self.torch_gen)
            return loss, {"disc_train_loss": float(loss.detach())}

        history = optimize(self.disc, self.disc_optimizer, loss_fn,
                           self.disc_update_steps if n_steps is None else n_steps)
        stats = {"disc_train_loss": history[-1]["disc_train_loss"] if history else 0.0,
                 **self.disc_stats(self.disc_batch_size)}
        self.history["disc"].append(stats)
        return stats

    # ----------------------------------------------------------------- IDM
    def idm_error(self, n: int = 1000) -> float:
        """IDM mean squared error on ``n`` replay transitions (applied actions)."""
        b = self.agent_batch(n)
        return self.idm.error(b["obs"], b["next_obs"], b["acts"])

    def fit_idm(self, n_steps: int | None = None) -> dict[str, float]:
        """IDM Adam steps on replay batches (statistics set from the buffer at the first fit).
        """
        if not self.idm_ready:
            n = self.buffer.size()
            b = self.agent_batch(min(n, 10_000))
            self.idm.set_statistics(b["obs"].cpu().numpy(), b["next_obs"].cpu().numpy())
        before = self.idm_error()

        def sample():
            b = self.agent_batch(self.idm_batch_size)
            return b["obs"], b["next_obs"], b["acts"]

        self.idm.fit(self.idm_optimizer, sample,
                     self.idm_update_steps if n_steps is None else n_steps)
        if not self.idm_ready:
            self.idm_ready = True
            self.algo.expert_sampler = self.inverse_actions
        stats = {"idm_error_before": before, "idm_error": self.idm_error()}
        self.history["idm"].append(stats)
        return stats

    def inverse_actions(self, n: int | None = None) -> tuple[th.Tensor, th.Tensor]:
        """``(s_e (n, obs_dim), IDM(s_e, s'_e) scaled to [-1, 1] (n, act_dim))`` of expert
        transitions drawn uniformly (default ``n``: the TD3 batch)."""
        b = self.expert_batch(self.algo.batch_size if n is None else int(n))
        with th.no_grad():
            a = self.idm(b["obs"], b["next_obs"])
        return b["obs"], (2.0 * (a - self._act_low) / self._act_span - 1.0).clamp(-1, 1)

    def on_step(self, step: int) -> dict[str, float] | None:
        if step < self.algo.learning_starts or self.buffer.size() == 0:
            return None
        stats: dict[str, float] = {}
        if not self.idm_ready:
            stats.update(self.fit_idm(self.idm_warmup_steps))
        elif step % self.idm_update_every == 0:
            stats.update(self.fit_idm())
        if step % self.disc_update_every == 0 or not self.history["disc"]:
            stats.update(self.train_disc())
        return stats or None
