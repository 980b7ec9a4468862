"""SAIL (Liu et al., 2020): state alignment imitation learning, in its observation-only form.

Two alignments, both on states z-normalised by the experts' statistics:

* **Local**: a beta-VAE ``g(s)`` trained on expert ``(s, s')`` predicts the expert's next state;
  an inverse dynamics model ``h(s, s')`` (:class:`~baselines.bco.InverseDynamicsModel`), refit
  on the learner's *own* transitions (applied, projected actions), turns it into a policy prior
  ``N(h(s, g(s)), sigma_p^2)``.
* **Global**: a WGAN-GP critic ``f(s)`` separates expert states from the learner's; the reward
  is ``reward_scale * (f(s') - mean_{s_e} f(s_e))`` (the expert mean cached per critic update).

The generator is SB3 PPO (:class:`SAILPPO`) whose policy loss is mostly the scaled KL to the prior
plus a small clipped-surrogate term (``ppo_coef``). Before PPO starts the learner takes
``random_steps`` uniformly random actions (the IDM's first data), fits the IDM, and pretrains the
policy mean on the prior (SAIL's ``pretrain_policy``); the policy is then frozen (value function
only) for the first ``freeze_policy_steps`` PPO steps. Both warm-ups default to 2,000 steps, 4%
of the paper's 50K budget (SAIL's code freezes for 20 x 2048 steps). The authors' code pretrains
``h`` on expert actions; here ``h`` never sees them, so SAIL learns from observations only.

The best checkpoint is a PPO save: ``PPO.load("best_model.zip")`` restores the policy (with its
observation normaliser) and nothing else is needed to run it.

Example:
    >>> from baselines.sail import SAIL
    >>> sail = SAIL("M+B", "acil/maze2d-expert-v0", seed=0)   # doctest: +SKIP
    >>> sail.learn(50_000)                                    # doctest: +SKIP
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from torch.nn import functional as F

from baselines.adversarial.common import RewardVecEnvWrapper, gradient_penalty
from baselines.bco import InverseDynamicsModel
from baselines.common import normalizer_kwargs, optimize
from baselines.envs import make_vec_env
from baselines.learner import Learner
from baselines.sail_models import NextStateVAE, StateCritic
from baselines.sail_ppo import SAILPPO
from baselines.settings import at_least, check_sb3_kwargs, non_negative, positive

#: Default random warm-up and frozen-policy steps (each 4% of the paper's 50K budget).
DEFAULT_WARMUP_STEPS = 2000

#: PPO defaults of the SAIL generator (SAIL's code: 2048-step batches, minibatch 128, 10 epochs).
SAIL_PPO_DEFAULTS: dict[str, Any] = {"n_steps": 1024, "batch_size": 128, "n_epochs": 10,
                                     "learning_rate": 3e-4, "gamma": 0.99, "gae_lambda": 0.95,
                                     "ent_coef": 0.0, "clip_range": 0.2}


# --------------------------------------------------------------------------- learner
class SAIL(Learner):
    """SAIL from observations with an SB3 PPO generator in the constrained env.

    ``learn(total_timesteps)`` warms up once (random steps, model fits, policy pretraining),
    then runs SAIL iterations (one PPO rollout and update, an IDM refit, critic steps) while a
    whole rollout fits; the callback is called once per iteration.

    Args:
        env: an ACIL task id or label, a registered Gymnasium id or an env instance (behind
            its constraint wrapper).
        demonstrations: expert or surrogate demos; only their states are used.
        seed: seeds the env, nets and batches.
        constraint: a constraint to enforce on ``env`` (``ActionConstraintWrapper``).
        gen_kwargs: :class:`SAILPPO` kwargs over :data:`SAIL_PPO_DEFAULTS`.
        policy_kwargs: PPO policy kwargs (default ``[64, 64]`` Tanh, the demo-statistics
            observation normaliser, ``log_std_init = log(prior_std)``).
        n_envs: parallel envs (1 with an env instance).
        prior_std: ``sigma_p`` of the policy prior (action units).
        ppo_coef: weight of PPO's clipped surrogate in the policy loss.
        random_steps: uniformly random env steps before PPO (IDM warm-up; default 2,000, 4% of
            the paper's 50K budget).
        freeze_policy_steps: PPO env steps with the policy frozen (default: 2,000, at least one
            rollout).
        vae_hidden, vae_latent, vae_beta: the beta-VAE (SAIL: 128, 128, 0.005).
        vae_steps, vae_lr: its Adam steps (batch ``batch_size``) and learning rate.
        idm_hidden, idm_lr: the IDM.
        idm_warmup_steps: IDM Adam steps after the random warm-up.
        idm_steps: IDM Adam steps after every PPO iteration, on all the learner's data.
        pretrain_policy_steps: Adam steps regressing the policy mean on the prior (expert
            states) after the warm-up.
        critic_hidden, critic_lr, critic_betas: the WGAN critic and its Adam.
        critic_steps: critic steps per PPO iteration (SAIL: 30).
        gp_coef: gradient-penalty weight (SAIL: 1).
        reward_scale: the reward's coefficient (SAIL: 0.1).
        batch_size: batch of the VAE, IDM and policy pretraining steps.
        log_dir: folder for ``progress.csv`` and TensorBoard events.
        log_formats: SB3 logger formats.
        device: torch device.
        verbose: 1 also prints the logger's table.

    Raises:
        DatasetError: demos that do not fit the env.
        SettingsError: bad settings.
    """

    callback_unit = "iteration"

    def __init__(
        self,
        env: Any,
        demonstrations: Any,
        *,
        seed: int = 0,
        constraint: Any = None,
        gen_kwargs: dict[str, Any] | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        n_envs: int = 1,
        prior_std: float = math.sqrt(0.005),
        ppo_coef: float = 1e-3,
        random_steps: int = DEFAULT_WARMUP_STEPS,
        freeze_policy_steps: int | None = None,
        vae_hidden: int = 128,
        vae_latent: int = 128,
        vae_beta: float = 0.005,
        vae_steps: int = 3000,
        vae_lr: float = 1e-3,
        idm_hidden: Sequence[int] = (256, 256),
        idm_lr: float = 1e-3,
        idm_warmup_steps: int = 1000,
        idm_steps: int = 200,
        pretrain_policy_steps: int = 1000,
        critic_hidden: Sequence[int] = (256, 256, 256),
        critic_lr: float = 3e-4,
        critic_betas: tuple[float, float] = (0.5, 0.99),
        critic_steps: int = 30,
        gp_coef: float = 1.0,
        reward_scale: float = 0.1,
        batch_size: int = 256,
        log_dir: str | os.PathLike | None = None,
        log_formats: Sequence[str] = ("csv", "tensorboard"),
        device: str | th.device = "auto",
        verbose: int = 0,
    ) -> None:
        at_least("SAIL", 1, n_envs=n_envs, batch_size=batch_size, vae_hidden=vae_hidden,
                 vae_latent=vae_latent)
        at_least("SAIL", 0, vae_steps=vae_steps, idm_warmup_steps=idm_warmup_steps,
                 idm_steps=idm_steps, critic_steps=critic_steps,
                 pretrain_policy_steps=pretrain_policy_steps, random_steps=random_steps)
        if freeze_policy_steps is not None:
            at_least("SAIL", 0, freeze_policy_steps=freeze_policy_steps)
        positive("SAIL", prior_std=prior_std, vae_lr=vae_lr, idm_lr=idm_lr,
                 critic_lr=critic_lr)
        non_negative("SAIL", ppo_coef=ppo_coef, gp_coef=gp_coef, vae_beta=vae_beta,
                     reward_scale=reward_scale)
        check_sb3_kwargs("SAIL", SAILPPO, gen_kwargs, policy_kwargs,
                         managed=("prior_std", "ppo_coef"))
        self._setup(env, seed=seed, constraint=constraint, device=device, log_dir=log_dir,
                    log_formats=log_formats, verbose=verbose)
        venv = make_vec_env(self.env_source, n_envs=int(n_envs), seed=self.seed)
        self._set_demonstrations(demonstrations, venv.observation_space, venv.action_space,
                                 check_action_bounds=False)
        self._e_obs = th.as_tensor(np.asarray(self.demos.obs), dtype=th.float32,
                                   device=self.device)
        self._e_next = th.as_tensor(np.asarray(self.demos.next_obs), dtype=th.float32,
                                    device=self.device)
        obs_dim = int(np.prod(self.observation_space.shape))

        self.vae = NextStateVAE(obs_dim, vae_hidden, vae_latent).to(self.device)
        self.vae.set_statistics(self.demos.obs, self.demos.next_obs)
        self.vae_optimizer = th.optim.Adam(self.vae.parameters(), lr=vae_lr)
        self.vae_beta, self.vae_steps = float(vae_beta), int(vae_steps)
        self.idm = InverseDynamicsModel(self.observation_space, self.action_space,
                                        idm_hidden).to(self.device)
        self.idm_optimizer = th.optim.Adam(self.idm.parameters(), lr=idm_lr)
        self.idm_warmup_steps, self.idm_steps = int(idm_warmup_steps), int(idm_steps)
        self.critic = StateCritic(obs_dim, critic_hidden).to(self.device)
        self.critic.set_statistics(self.demos.obs)
        self.critic_optimizer = th.optim.Adam(self.critic.parameters(), lr=critic_lr,
                                              betas=tuple(critic_betas))
        self.critic_steps, self.gp_coef = int(critic_steps), float(gp_coef)
        self.reward_scale = float(reward_scale)
        self.batch_size = int(batch_size)
        self.pretrain_policy_steps = int(pretrain_policy_steps)
        self._expert_f_mean: float | None = None  # None: critic untrained, reward 0

        kwargs = dict(SAIL_PPO_DEFAULTS)
        kwargs.update(gen_kwargs or {})
        pk: dict[str, Any] = {"net_arch": [64, 64], "log_std_init": math.log(prior_std)}
        pk.update(normalizer_kwargs(self.demos.obs))
        pk.update(policy_kwargs or {})
        self.agent = RewardVecEnvWrapper(venv, self.reward_fn, buffer_size=None)
        self.ppo = SAILPPO("MlpPolicy", self.agent, policy_kwargs=pk, seed=self.seed,
                           device=self.device, verbose=0, prior_std=prior_std,
                           ppo_coef=ppo_coef, **kwargs)
        self.ppo.set_logger(self.logger)
        self.rollout = int(self.ppo.n_steps * self.ppo.n_envs)
        self.random_steps = int(random_steps)
        self.freeze_policy_steps = (max(self.rollout, DEFAULT_WARMUP_STEPS)
                                    if freeze_policy_steps is None else int(freeze_policy_steps))
        self.iterations = 0
        self.warmed_up = False
        self.history: dict[str, list[dict[str, float]]] = {"vae": [], "idm": [], "critic": []}
        self._t0: float | None = None

    # ----------------------------------------------------------------- reward and prior
    def reward_fn(self, obs: np.ndarray, acts: np.ndarray, next_obs: np.ndarray,
                  dones: np.ndarray) -> np.ndarray:
        """``reward_scale * (f(s') - mean_e f)`` for ``(n, ...)`` arrays -> ``(n,)`` (zeros
        before the critic's first update)."""
        if self._expert_f_mean is None:
            return np.zeros(len(obs), dtype=np.float32)
        with th.no_grad():
            f = self.critic(th.as_tensor(next_obs, dtype=th.float32, device=self.device))
        return (self.reward_scale * (f.cpu().numpy() - self._expert_f_mean)).astype(np.float32)

    def prior_mean(self, obs: th.Tensor) -> th.Tensor:
        """``h(s, g(s))`` of ``obs (B, obs_dim)`` -> ``(B, act_dim)`` (no gradient)."""
        obs = obs.float()
        with th.no_grad():
            return self.idm(obs, self.vae(obs))

    # ----------------------------------------------------------------- models
    def _expert_batch(self, n: int) -> tuple[th.Tensor, th.Tensor]:
        idx = th.randint(0, len(self._e_obs), (n,), generator=self.torch_gen).to(self.device)
        return self._e_obs[idx], self._e_next[idx]

    def fit_vae(self, n_steps: int | None = None) -> dict[str, float]:
        """Adam steps of the beta-VAE on expert ``(s, s')``; returns the step errors (MSE of
        the normalised step, latent mean) on all expert pairs before and after."""
        before = self.vae.step_error(self._e_obs, self._e_next)

        def loss_fn():
            loss, _ = self.vae.loss(*self._expert_batch(self.batch_size), self.vae_beta,
                                    self.torch_gen)
            return loss, {}

        optimize(self.vae, self.vae_optimizer, loss_fn,
                 self.vae_steps if n_steps is None else n_steps)
        stats = {"vae_error_before": before,
                 "vae_error": self.vae.step_error(self._e_obs, self._e_next)}
        self.history["vae"].append(stats)
        return stats

    def idm_error(self, data: dict[str, np.ndarray] | None = None) -> float:
        """IDM mean squared error on the learner's transitions (default all of them)."""
        data = data or self.agent.everything()
        return self.idm.error(*(th.as_tensor(data[k], dtype=th.float32, device=self.device)
                                for k in ("obs", "next_obs", "acts")))

    def fit_idm(self, n_steps: int | None = None) -> dict[str, float]:
        """Refit the IDM (warm start) on all the learner's transitions (applied actions)."""
        data = self.agent.everything()
        self.idm.set_statistics(data["obs"], data["next_obs"])
        before = self.idm_error(data)
        obs, nxt, acts = (th.as_tensor(data[k], dtype=th.float32, device=self.device)
                          for k in ("obs", "next_obs", "acts"))

        def sample():
            idx = th.randint(0, len(obs), (min(self.batch_size, len(obs)),),
                             generator=self.torch_gen).to(self.device)
            return obs[idx], nxt[idx], acts[idx]

        self.idm.fit(self.idm_optimizer, sample, self.idm_steps if n_steps is None else n_steps)
        stats = {"idm_error_before": before, "idm_error": self.idm_error(data),
                 "idm_samples": float(len(obs))}
        self.history["idm"].append(stats)
        return stats

    def critic_gap(self, agent_obs: np.ndarray | None = None) -> float:
        """``mean f(expert states) - mean f(agent states)`` (the critic's Wasserstein
        estimate; default agent states: the newest rollout)."""
        if agent_obs is None:
            agent_obs = self.agent.newest(self.rollout)["next_obs"]
        with th.no_grad():
            fa = self.critic(th.as_tensor(agent_obs, dtype=th.float32, device=self.device))
            fe = self.critic(self._e_obs)
        return float(fe.mean() - fa.mean())

    def train_critic(self, n_steps: int | None = None) -> dict[str, float]:
        """WGAN-GP steps on expert states vs the newest rollout's states; caches the expert
        mean of ``f`` for the reward. Returns the gap before/after and the last loss."""
        agent = th.as_tensor(self.agent.newest(self.rollout)["next_obs"], dtype=th.float32,
                             device=self.device)
        before = self.critic_gap(agent.cpu().numpy())
        za = self.critic.normalise(agent)

        def loss_fn():
            ze = self.critic.normalise(self._expert_batch(len(za))[0])
            loss = (self.critic.forward_normalised(za).mean()
                    - self.critic.forward_normalised(ze).mean())
            if self.gp_coef > 0:
                loss = loss + self.gp_coef * gradient_penalty(self.critic.forward_normalised,
                                                              ze, za, self.torch_gen)
            return loss, {"critic_loss": float(loss.detach())}

        history = optimize(self.critic, self.critic_optimizer, loss_fn,
                           self.critic_steps if n_steps is None else n_steps)
        with th.no_grad():
            self._expert_f_mean = float(self.critic(self._e_obs).mean())
        stats = {"critic_gap_before": before, "critic_gap": self.critic_gap(agent.cpu().numpy()),
                 "critic_loss": history[-1]["critic_loss"] if history else 0.0}
        self.history["critic"].append(stats)
        return stats

    def pretrain_policy(self, n_steps: int | None = None, lr: float = 1e-3) -> float:
        """Regress the policy mean on the prior ``h(s_e, g(s_e))`` at expert states (SAIL's
        ``pretrain_policy``); returns the final mean squared error."""
        policy = self.ppo.policy
        params = [p for n, p in policy.named_parameters()
                  if not n.startswith(("value_net", "mlp_extractor.value_net", "log_std"))]
        opt = th.optim.Adam(params, lr=lr)
        loss = th.zeros(())
        policy.set_training_mode(True)
        for _ in range(self.pretrain_policy_steps if n_steps is None else int(n_steps)):
            s, _ = self._expert_batch(self.batch_size)
            mean = policy.get_distribution(s).distribution.mean
            loss = F.mse_loss(mean, self.prior_mean(s))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        policy.set_training_mode(False)
        return float(loss.detach())

    def collect_random(self, n_steps: int, cap: int | None = None) -> int:
        """``n_steps`` env steps (never beyond ``cap`` env steps in all) of uniformly random
        actions; returns the steps taken."""
        n_envs = self.agent.num_envs
        if cap is not None:
            n_steps = min(int(n_steps), int(cap) - self.env_steps)
        n = int(n_steps) // n_envs
        if n <= 0:
            return 0
        self.agent.reset()
        low, high = self.action_space.low, self.action_space.high
        for _ in range(n):
            acts = self.rng.uniform(low, high, size=(n_envs, *self.action_space.shape))
            self.agent.step(acts.astype(np.float32))
        return n * n_envs

    def warm_up(self, cap: int | None = None) -> dict[str, float]:
        """VAE fit, random steps (never beyond ``cap`` env steps), IDM fit, policy pretraining
        (once)."""
        stats = dict(self.fit_vae())
        if self.collect_random(self.random_steps, cap) > 0:
            stats.update(self.fit_idm(self.idm_warmup_steps))
            self.ppo.prior_mean_fn = self.prior_mean
            stats["pretrain_mse"] = self.pretrain_policy()
        self.warmed_up = True
        return stats

    # ----------------------------------------------------------------- protocol
    @property
    def num_timesteps(self) -> int:
        """Env steps taken so far (random warm-up and PPO; evaluation excluded)."""
        return self.agent.env_steps

    @property
    def checkpoint(self) -> PPO:
        """The PPO generator (saved by :meth:`save_policy` with its SB3 ``save``)."""
        return self.ppo

    def step(self) -> dict[str, float]:
        """One SAIL iteration: a PPO rollout and update, IDM refit, critic update."""
        ppo_steps = self.env_steps - min(self.random_steps, self.env_steps)
        self.ppo.freeze_policy = ppo_steps < self.freeze_policy_steps
        self.ppo.learn(total_timesteps=self.rollout, reset_num_timesteps=False,
                       progress_bar=False, log_interval=10**9)
        stats = {**self.fit_idm(), **self.train_critic()}
        if self.ppo.prior_mean_fn is None:
            self.ppo.prior_mean_fn = self.prior_mean
        self.iterations += 1
        return stats

    def _learn(self, target: int, callback: Any) -> None:
        self._t0 = time.time() if self._t0 is None else self._t0
        if not self.warmed_up:
            stats = self.warm_up(cap=target)
            for key, value in stats.items():
                self.logger.record(f"sail/{key}", value)
        while self.env_steps + self.rollout <= target:
            stats = self.step()
            for key, value in stats.items():
                self.logger.record(f"sail/{key}", value)
            true = self.agent.episode_true_returns[-20:]
            if true:
                self.logger.record("rollout/true_ep_rew_mean", float(np.mean(true)))
            self.logger.record("time/env_steps", self.env_steps)
            self.logger.record("time/iterations", self.iterations)
            self.logger.record("time/fps", self.env_steps / max(time.time() - self._t0, 1e-9))
            keep_going = callback.on_step()
            self._dump_logs(self.env_steps)
            if not keep_going:
                break

    @classmethod
    def _load_checkpoint(cls, path: str, device: Any) -> PPO:
        """A saved SAIL checkpoint as an SB3 ``PPO`` (has ``predict``)."""
        return PPO.load(path, device=device)

    def set_logger(self, logger) -> None:
        """Record to ``logger`` (the generator too)."""
        self.logger = logger
        self.ppo.set_logger(logger)

    def get_env(self) -> RewardVecEnvWrapper:
        """The generator's (reward-wrapped) VecEnv."""
        return self.agent

    def _device_holders(self) -> list[Any]:
        return [self.ppo, self.ppo.rollout_buffer]

    def _set_device(self, device) -> None:
        super()._set_device(device)
        self._e_obs, self._e_next = self._e_obs.to(device), self._e_next.to(device)
