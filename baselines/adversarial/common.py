"""Shared adversarial machinery (as ``imitation.algorithms.adversarial.common``).

An :class:`AdversarialTrainer` holds

* an SB3 generator (PPO by default, SAC as an option) that acts in the task's constrained env
  (projection wrapper), so every executed action is feasible;
* a reward net (:class:`RewardNet`) read by the discriminator;
* a :class:`RewardVecEnvWrapper` that replaces the env reward by the learned one (the true
  reward stays in ``info["original_env_rew"]``) and buffers the generator's transitions
  ``(s, a_applied, s', done)`` for the discriminator;
* the expert transitions (demonstrations).

Training alternates rounds: the generator learns for ``gen_train_timesteps`` env steps on the
current learned reward, then the discriminator takes ``n_disc_updates_per_round`` Adam steps on
binary cross-entropy between expert batches (label 1) and the newest generator samples
(label 0). Subclasses (GAIL, GAIfO, AIRL) supply only the discriminator logits
(:meth:`AdversarialTrainer.logits_expert_is_high`) and the reward net.

The action the discriminator sees for generator samples is the *applied* action
(``info["acgym"]["applied_action"]``, after projection), the action the simulator executed.
"""

from __future__ import annotations

import inspect
import os
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from torch import nn
from torch.nn import functional as F

from acgym.errors import ACILError
from baselines.common import Standardizer, normalizer_kwargs
from baselines.envs import make_vec_env
from baselines.learner import Learner
from baselines.settings import SettingsError, at_least, check_sb3_kwargs, positive

GENERATORS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}

#: Generator defaults (on top of SB3's) chosen for a 50K-step budget.
GEN_DEFAULTS: dict[str, dict[str, Any]] = {
    "ppo": {"n_steps": 1024, "batch_size": 64, "n_epochs": 10, "learning_rate": 3e-4,
            "gamma": 0.99, "gae_lambda": 0.95, "ent_coef": 0.0},
    "sac": {"learning_starts": 1000, "batch_size": 256, "learning_rate": 3e-4,
            "buffer_size": 100_000},
}


# --------------------------------------------------------------------------- reward fn seam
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
    (``n_envs`` per ``step``). Pickled, it keeps only the buffered transitions.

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


# --------------------------------------------------------------------------- reward nets
def mlp(in_dim: int, hidden: Sequence[int], out_dim: int = 1,
        activation: type[nn.Module] = nn.ReLU) -> nn.Sequential:
    """A plain MLP ``(B, in_dim) -> (B, out_dim)``."""
    layers: list[nn.Module] = []
    last = in_dim
    for h in hidden:
        layers += [nn.Linear(last, int(h)), activation()]
        last = int(h)
    layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


class RewardNet(nn.Module):
    """Base of the reward nets: which inputs, and their normalisation.

    Observations are z-normalised by fixed statistics (the experts' by default, set by the
    trainer with :meth:`set_obs_statistics`); actions enter as they are (they lie in a box).

    Args:
        observation_space: ``Box (obs_dim,)``.
        action_space: ``Box (act_dim,)``.
        use_state, use_action, use_next_state, use_done: the inputs read.
    """

    def __init__(self, observation_space: gym.spaces.Box, action_space: gym.spaces.Box, *,
                 use_state: bool = True, use_action: bool = True, use_next_state: bool = False,
                 use_done: bool = False) -> None:
        super().__init__()
        if not (use_state or use_action or use_next_state or use_done):
            raise ValueError("a reward net needs at least one input (use_state, use_action, ...)")
        self.observation_space = observation_space
        self.action_space = action_space
        self.use_state, self.use_action = use_state, use_action
        self.use_next_state, self.use_done = use_next_state, use_done
        self.obs_dim = int(np.prod(observation_space.shape))
        self.act_dim = int(np.prod(action_space.shape))
        self.obs_norm = Standardizer(self.obs_dim)

    @property
    def in_dim(self) -> int:
        """Width of the concatenated input."""
        return (self.obs_dim * (int(self.use_state) + int(self.use_next_state))
                + self.act_dim * int(self.use_action) + int(self.use_done))

    def set_obs_statistics(self, obs: np.ndarray) -> None:
        """Normalise observations by the mean/std of ``obs (N, obs_dim)``."""
        self.obs_norm.set_statistics(obs)

    def norm(self, obs: th.Tensor) -> th.Tensor:
        """``(B, obs_dim)`` -> normalised, clipped to ``[-10, 10]``."""
        return self.obs_norm(obs)

    def inputs(self, state: th.Tensor, action: th.Tensor, next_state: th.Tensor,
               done: th.Tensor) -> th.Tensor:
        """The concatenated input ``(B, in_dim)`` of the selected parts."""
        parts = []
        if self.use_state:
            parts.append(self.norm(state))
        if self.use_action:
            parts.append(action)
        if self.use_next_state:
            parts.append(self.norm(next_state))
        if self.use_done:
            parts.append(done.float().reshape(-1, 1))
        return th.cat(parts, dim=1)

    def forward(self, state: th.Tensor, action: th.Tensor, next_state: th.Tensor,
                done: th.Tensor) -> th.Tensor:
        """Reward ``(B,)`` of ``state (B, obs_dim)``, ``action (B, act_dim)``,
        ``next_state (B, obs_dim)``, ``done (B,)``."""
        raise NotImplementedError


class BasicRewardNet(RewardNet):
    """An MLP of the selected inputs: ``r(s, a, s', d)``.

    Args:
        hidden: hidden layer widths (default ``(256, 256)``).
        Others: as :class:`RewardNet`.
    """

    def __init__(self, observation_space, action_space, *, hidden: Sequence[int] = (256, 256),
                 **kwargs) -> None:
        super().__init__(observation_space, action_space, **kwargs)
        self.mlp = mlp(self.in_dim, hidden)

    def forward(self, state, action, next_state, done):
        return self.mlp(self.inputs(state, action, next_state, done)).squeeze(-1)


class ShapedRewardNet(RewardNet):
    """AIRL's reward ``f = g(s[, a]) + gamma * (1 - done) * h(s') - h(s)``.

    ``g`` reads the state (and the action when ``use_action``); ``h`` is a state potential.

    Args:
        discount: ``gamma`` of the shaping (use the generator's).
        hidden: hidden widths of ``g``; ``potential_hidden`` of ``h``.
        Others: as :class:`RewardNet` (``use_next_state`` / ``use_done`` must be False:
            ``g`` is a function of ``(s, a)`` only).
    """

    def __init__(self, observation_space, action_space, *, discount: float = 0.99,
                 use_action: bool = True, hidden: Sequence[int] = (256, 256),
                 potential_hidden: Sequence[int] = (256, 256)) -> None:
        super().__init__(observation_space, action_space, use_state=True, use_action=use_action)
        self.discount = float(discount)
        self.base = mlp(self.in_dim, hidden)
        self.potential = mlp(self.obs_dim, potential_hidden)

    def g(self, state, action):
        """Base reward ``(B,)``."""
        return self.base(self.inputs(state, action, state, th.zeros(len(state)))).squeeze(-1)

    def h(self, state):
        """Potential ``(B,)``."""
        return self.potential(self.norm(state)).squeeze(-1)

    def forward(self, state, action, next_state, done):
        not_done = 1.0 - done.float()
        return self.g(state, action) + self.discount * not_done * self.h(next_state) - self.h(
            state)


# --------------------------------------------------------------------------- losses
def gradient_penalty(fn: Callable[[th.Tensor], th.Tensor], real: th.Tensor, fake: th.Tensor,
                     generator: th.Generator | None = None) -> th.Tensor:
    """WGAN-GP penalty ``E[(||grad_x fn(x)|| - 1)^2]`` on random interpolates.

    Args:
        fn: ``(B, D) -> (B,)`` (or ``(B, 1)``).
        real: ``(B, D)``; fake: ``(B, D)`` (same shape).
        generator: torch generator of the interpolation weights.
    """
    alpha = th.rand(len(real), 1, generator=generator).to(real.device)
    x = (alpha * real + (1.0 - alpha) * fake).detach().requires_grad_(True)
    out = fn(x)
    grad = th.autograd.grad(out.sum(), x, create_graph=True)[0]
    return ((grad.norm(2, dim=1) - 1.0) ** 2).mean()


def bce_disc_loss(logits_expert: th.Tensor, logits_gen: th.Tensor
                  ) -> tuple[th.Tensor, dict[str, float]]:
    """A discriminator's binary cross-entropy (expert = 1, generator = 0) and its statistics.

    Args:
        logits_expert: ``(B_e,)``, high for expert-like samples; logits_gen: ``(B_g,)``.

    Returns:
        The loss (mean over both batches) and ``disc_loss``, ``disc_acc`` (mean of the two
        class accuracies), ``disc_acc_expert``, ``disc_acc_gen``, ``disc_entropy`` (the mean
        Bernoulli entropy of the predictions).
    """
    logits = th.cat([logits_expert, logits_gen])
    labels = th.cat([th.ones_like(logits_expert), th.zeros_like(logits_gen)])
    loss = F.binary_cross_entropy_with_logits(logits, labels)
    with th.no_grad():
        acc_e = float((logits_expert > 0).float().mean())
        acc_g = float((logits_gen < 0).float().mean())
        stats = {"disc_loss": float(loss.detach()), "disc_acc": (acc_e + acc_g) / 2,
                 "disc_acc_expert": acc_e, "disc_acc_gen": acc_g,
                 "disc_entropy": float(F.binary_cross_entropy_with_logits(
                     logits, th.sigmoid(logits)))}
    return loss, stats


# --------------------------------------------------------------------------- log pi
def policy_log_prob(policy: nn.Module, obs: th.Tensor, acts: th.Tensor) -> th.Tensor:
    """``log pi(a | s)`` of an SB3 policy: ``obs (B, obs_dim)``, ``acts (B, act_dim)`` -> ``(B,)``.

    Works for ``ActorCriticPolicy`` (PPO) and SAC's policy (squashed Gaussian; actions are
    scaled to ``[-1, 1]`` and kept just inside it).
    """
    if isinstance(policy, ActorCriticPolicy):
        return policy.get_distribution(obs).log_prob(acts)
    actor = getattr(policy, "actor", None)
    if actor is None or not hasattr(actor, "get_action_dist_params"):
        raise ACILError(f"cannot compute log pi(a|s) for a {type(policy).__name__}; "
                        "use a PPO or SAC generator")
    low = th.as_tensor(policy.action_space.low, device=obs.device)
    high = th.as_tensor(policy.action_space.high, device=obs.device)
    scaled = (2.0 * (acts - low) / (high - low) - 1.0).clamp(-1 + 1e-6, 1 - 1e-6)
    mean, log_std, kwargs = actor.get_action_dist_params(obs)
    dist = actor.action_dist.proba_distribution(mean, log_std, **kwargs)
    return dist.log_prob(scaled)


# --------------------------------------------------------------------------- trainer
class _StopAtCap(BaseCallback):
    """Stops an off-policy ``learn`` that would pass the env-step cap.

    SB3 collects ``train_freq`` steps before each update without looking at its budget; this
    stops a collection that reaches ``cap`` before its end (that step is then neither stored
    nor trained on, as SB3 does when a callback stops it). A collection that ends at ``cap``
    is left to finish, so the last step is stored and trained on.
    """

    def __init__(self, venv: RewardVecEnvWrapper, cap: int) -> None:
        super().__init__()
        self.venv, self.cap = venv, cap

    def _on_step(self) -> bool:
        if self.venv.env_steps < self.cap:
            return True
        from stable_baselines3.common.utils import should_collect_more_steps

        return not should_collect_more_steps(self.locals["train_freq"],
                                             self.locals["num_collected_steps"],
                                             self.locals["num_collected_episodes"])


class AdversarialTrainer(Learner):
    """Base of GAIL, GAIfO and AIRL: an SB3 generator against a discriminator.

    ``learn(total_timesteps)`` runs rounds (``gen_train_timesteps`` generator env steps, then
    ``n_disc_updates_per_round`` discriminator steps) while a whole round fits; the callback is
    called once per round.

    Args:
        env: an ACIL task id or label, a registered Gymnasium id or an env instance; the
            generator acts in it behind the constraint wrapper (projection).
        demonstrations: expert or surrogate demos (``Dataset``, trajectories, ``Transitions``,
            an id or a path). Their actions are read only by discriminators that use actions.
        seed: seeds the envs, generator, discriminator and batches.
        constraint: a constraint to enforce on ``env`` (``ActionConstraintWrapper``).
        reward_net: the discriminator's net (default from :meth:`default_reward_net`).
        gen_algo: ``"ppo"`` (default), ``"sac"``, an SB3 algorithm class, or a built algorithm
            (its env is replaced by the reward-wrapped one).
        gen_kwargs: kwargs of the generator class, over :data:`GEN_DEFAULTS`.
        policy_kwargs: generator policy kwargs (default: net ``[64, 64]`` and an observation
            normaliser fit on the demos).
        n_envs: parallel envs (``DummyVecEnv``; 1 with an env instance).
        gen_train_timesteps: env steps per round (default: PPO ``n_steps * n_envs``, SAC 1000).
        n_disc_updates_per_round: discriminator steps per round.
        demo_batch_size: expert samples (and as many generator samples) per discriminator step.
        disc_lr: discriminator Adam learning rate.
        gen_replay_buffer_capacity: newest generator transitions the discriminator draws from
            (default ``gen_train_timesteps``).
        log_dir: folder for ``progress.csv`` and TensorBoard events (None: nothing written).
        log_formats: SB3 logger formats.
        device: torch device.
        verbose: 1 also prints the logger's table.

    Raises:
        DatasetError: demos that do not fit the env's spaces.
        SettingsError: bad settings (``UnknownSettingError``: an unknown keyword, also inside
            ``gen_kwargs`` / ``policy_kwargs``).
    """

    #: Whether :meth:`logits_expert_is_high` needs ``log pi(a|s)`` (AIRL).
    needs_log_prob = False
    callback_unit = "round"

    def __init__(
        self,
        env: Any,
        demonstrations: Any,
        *,
        seed: int = 0,
        constraint: Any = None,
        reward_net: RewardNet | None = None,
        gen_algo: str | type[BaseAlgorithm] | BaseAlgorithm = "ppo",
        gen_kwargs: dict[str, Any] | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        n_envs: int = 1,
        gen_train_timesteps: int | None = None,
        n_disc_updates_per_round: int = 4,
        demo_batch_size: int = 256,
        disc_lr: float = 3e-4,
        gen_replay_buffer_capacity: int | None = None,
        log_dir: str | os.PathLike | None = None,
        log_formats: Sequence[str] = ("csv", "tensorboard"),
        device: str | th.device = "auto",
        verbose: int = 0,
    ) -> None:
        owner = type(self).__name__
        at_least(owner, 1, n_envs=n_envs, n_disc_updates_per_round=n_disc_updates_per_round,
                 demo_batch_size=demo_batch_size)
        positive(owner, disc_lr=disc_lr)
        if gen_train_timesteps is not None:
            at_least(owner, 1, gen_train_timesteps=gen_train_timesteps)
        if gen_replay_buffer_capacity is not None:
            at_least(owner, 1, gen_replay_buffer_capacity=gen_replay_buffer_capacity)
        generator = resolve_generator(owner, gen_algo)
        if generator is not None:
            check_sb3_kwargs(owner, generator[0], gen_kwargs, policy_kwargs)
        self._setup(env, seed=seed, constraint=constraint, device=device, log_dir=log_dir,
                    log_formats=log_formats, verbose=verbose)
        venv = make_vec_env(self.env_source, n_envs=int(n_envs), seed=self.seed)
        self._set_demonstrations(demonstrations, venv.observation_space, venv.action_space,
                                 check_action_bounds=True)
        self._demo_t = {k: th.as_tensor(np.asarray(getattr(self.demos, k)),
                                        dtype=th.float32, device=self.device)
                        for k in ("obs", "acts", "next_obs", "dones")}
        self.demo_batch_size = int(demo_batch_size)
        self.n_disc_updates_per_round = int(n_disc_updates_per_round)

        self.reward_net = (reward_net if reward_net is not None
                           else self.default_reward_net(self.observation_space,
                                                        self.action_space))
        self.reward_net.set_obs_statistics(self.demos.obs)
        self.reward_net.to(self.device)
        self.disc_optimizer = th.optim.Adam(self.reward_net.parameters(), lr=disc_lr)

        self.gen_algo = self._make_generator(gen_algo, gen_kwargs, policy_kwargs, venv)
        if gen_train_timesteps is None:
            if isinstance(self.gen_algo, OnPolicyAlgorithm):
                gen_train_timesteps = self.gen_algo.n_steps * self.gen_algo.n_envs
            else:
                gen_train_timesteps = 1000
        self.gen_train_timesteps = int(gen_train_timesteps)
        capacity = gen_replay_buffer_capacity or self.gen_train_timesteps
        self.venv_wrapped = RewardVecEnvWrapper(venv, self.reward_fn, buffer_size=capacity)
        self.gen_algo.set_env(self.venv_wrapped)
        self.gen_algo.set_logger(self.logger)
        self.rounds = 0
        self.disc_history: list[dict[str, float]] = []
        self._t0: float | None = None

    # ----------------------------------------------------------------- construction
    def default_reward_net(self, observation_space, action_space) -> RewardNet:
        """The discriminator net when none is given (subclasses choose the inputs)."""
        raise NotImplementedError

    def _make_generator(self, gen_algo, gen_kwargs, policy_kwargs, venv) -> BaseAlgorithm:
        if isinstance(gen_algo, BaseAlgorithm):
            return gen_algo
        cls, defaults = resolve_generator(type(self).__name__, gen_algo)
        defaults.update(gen_kwargs or {})
        pk = {"net_arch": [64, 64] if cls is not SAC else [256, 256]}
        pk.update(normalizer_kwargs(self.demos.obs))
        pk.update(policy_kwargs or {})
        return cls("MlpPolicy", venv, policy_kwargs=pk, seed=self.seed, device=self.device,
                   verbose=0, **defaults)

    # ----------------------------------------------------------------- discriminator
    def logits_expert_is_high(self, state: th.Tensor, action: th.Tensor,
                              next_state: th.Tensor, done: th.Tensor,
                              log_policy_act_prob: th.Tensor | None) -> th.Tensor:
        """Discriminator logits ``(B,)``, high for expert-like samples (subclasses)."""
        raise NotImplementedError

    def _learned_reward(self, state, action, next_state, done) -> th.Tensor:
        """The generator's reward ``(B,)`` (default: ``-log(1 - D) = softplus(logit)``)."""
        log_pi = None
        if self.needs_log_prob:
            log_pi = policy_log_prob(self.gen_algo.policy, state, action)
        return F.softplus(self.logits_expert_is_high(state, action, next_state, done, log_pi))

    def reward_fn(self, obs: np.ndarray, acts: np.ndarray, next_obs: np.ndarray,
                  dones: np.ndarray) -> np.ndarray:
        """The :class:`RewardFn` given to the env wrapper: ``(n, ...)`` -> ``(n,)``."""
        t = [th.as_tensor(np.asarray(x), dtype=th.float32, device=self.device)
             for x in (obs, acts, next_obs, dones)]
        self.reward_net.eval()
        with th.no_grad():
            out = self._learned_reward(*t)
        return out.cpu().numpy()

    def _batch(self, n: int) -> tuple[dict[str, th.Tensor], dict[str, th.Tensor]]:
        idx = th.as_tensor(self.rng.integers(0, len(self.demos), size=n), device=self.device)
        expert = {k: v[idx] for k, v in self._demo_t.items()}
        gen_np = self.venv_wrapped.sample(n, self.rng)
        gen = {k: th.as_tensor(v, dtype=th.float32, device=self.device)
               for k, v in gen_np.items()}
        return expert, gen

    def disc_logits(self, batch: dict[str, th.Tensor]) -> th.Tensor:
        """Logits ``(B,)`` of a batch dict with ``obs, acts, next_obs, dones``."""
        log_pi = None
        if self.needs_log_prob:
            with th.no_grad():
                log_pi = policy_log_prob(self.gen_algo.policy, batch["obs"], batch["acts"])
        return self.logits_expert_is_high(batch["obs"], batch["acts"], batch["next_obs"],
                                          batch["dones"], log_pi)

    def disc_stats(self, n: int | None = None) -> dict[str, float]:
        """Discriminator loss and accuracies on a fresh batch, without updating.

        Args:
            n: expert (and generator) samples (default ``demo_batch_size``).
        """
        expert, gen = self._batch(n or self.demo_batch_size)
        self.reward_net.eval()
        with th.no_grad():
            return self._loss_and_stats(expert, gen)[1]

    def _loss_and_stats(self, expert, gen) -> tuple[th.Tensor, dict[str, float]]:
        return bce_disc_loss(self.disc_logits(expert), self.disc_logits(gen))

    def train_disc(self) -> dict[str, float]:
        """One discriminator Adam step on expert vs newest generator samples.

        Returns:
            ``disc_loss``, ``disc_acc`` (mean of the two class accuracies),
            ``disc_acc_expert``, ``disc_acc_gen``, ``disc_entropy`` (before the step).
        """
        expert, gen = self._batch(self.demo_batch_size)
        self.reward_net.train()
        loss, stats = self._loss_and_stats(expert, gen)
        self.disc_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.disc_optimizer.step()
        self.disc_history.append(stats)
        return stats

    # ----------------------------------------------------------------- generator
    @property
    def num_timesteps(self) -> int:
        """Env steps taken by the generator so far (evaluation excluded)."""
        return self.venv_wrapped.env_steps

    def _round_size(self, target: int) -> int:
        remaining = target - self.env_steps
        if isinstance(self.gen_algo, OnPolicyAlgorithm):
            rollout = self.gen_algo.n_steps * self.gen_algo.n_envs
            size = max(rollout, self.gen_train_timesteps // rollout * rollout)
            while size > remaining and size > rollout:
                size -= rollout
            return size if size <= remaining else 0
        n_envs = self.gen_algo.n_envs
        return min(self.gen_train_timesteps, remaining) // n_envs * n_envs

    def train_gen(self, n_steps: int, target: int | None = None) -> None:
        """Generator ``learn`` for ``n_steps`` env steps on the current learned reward (an
        off-policy generator stops at ``target`` env steps, default ``env_steps + n_steps``)."""
        cap = self.env_steps + int(n_steps) if target is None else int(target)
        callback = None if isinstance(self.gen_algo, OnPolicyAlgorithm) else _StopAtCap(
            self.venv_wrapped, cap)
        # log_interval: the trainer dumps the logger once per round itself
        self.gen_algo.learn(total_timesteps=n_steps, reset_num_timesteps=False,
                            callback=callback, progress_bar=False, log_interval=10**9)

    # ----------------------------------------------------------------- protocol
    @property
    def checkpoint(self) -> BaseAlgorithm:
        """The generator (saved by :meth:`save_policy` with its SB3 ``save``)."""
        return self.gen_algo

    def _learn(self, target: int, callback: Any) -> None:
        self._t0 = time.time() if self._t0 is None else self._t0
        while True:
            n = self._round_size(target)
            if n <= 0:
                break
            self.train_gen(n, target)
            for _ in range(self.n_disc_updates_per_round):
                stats = self.train_disc()
            self.rounds += 1
            for key, value in stats.items():
                self.logger.record(f"disc/{key}", value)
            true = self.venv_wrapped.episode_true_returns[-20:]
            if true:
                self.logger.record("rollout/true_ep_rew_mean", float(np.mean(true)))
            infos = list(self.gen_algo.ep_info_buffer or [])
            if infos:
                self.logger.record("rollout/ep_len_mean", float(np.mean([e["l"] for e in infos])))
            self.logger.record("time/env_steps", self.env_steps)
            self.logger.record("time/rounds", self.rounds)
            self.logger.record("time/fps", self.env_steps / max(time.time() - self._t0, 1e-9))
            keep_going = callback.on_step()
            self._dump_logs(self.env_steps)
            if not keep_going:
                break

    def set_logger(self, logger) -> None:
        """Record to ``logger`` (the generator too)."""
        self.logger = logger
        self.gen_algo.set_logger(logger)

    def get_env(self) -> RewardVecEnvWrapper:
        """The generator's (reward-wrapped) VecEnv."""
        return self.venv_wrapped

    def _device_holders(self) -> list[Any]:
        return [self.gen_algo, getattr(self.gen_algo, "replay_buffer", None),
                getattr(self.gen_algo, "rollout_buffer", None)]

    def _set_device(self, device) -> None:
        super()._set_device(device)
        self._demo_t = {k: v.to(device) for k, v in self._demo_t.items()}

    @classmethod
    def _load_checkpoint(cls, path: str, device: Any) -> BaseAlgorithm:
        """The saved generator, loaded with its own SB3 class (``PPO.load``, ``SAC.load``)."""
        from stable_baselines3.common.save_util import load_from_zip_file

        data, _, _ = load_from_zip_file(path, device=device, load_data=True)
        policy_class = (data or {}).get("policy_class")
        algo = PPO if isinstance(policy_class, type) and issubclass(
            policy_class, ActorCriticPolicy) else SAC
        return algo.load(path, device=device)


def resolve_generator(owner: str, gen_algo: Any) -> tuple[type[BaseAlgorithm], dict] | None:
    """``(class, defaults)`` of a generator given by name or class (None for an instance).

    Raises:
        SettingsError: an unknown name or a wrong type.
    """
    if isinstance(gen_algo, BaseAlgorithm):
        return None
    if isinstance(gen_algo, str):
        key = gen_algo.lower()
        if key not in GENERATORS:
            raise SettingsError(
                f"{owner}: unknown generator {gen_algo!r}; gen_algo must be one of "
                f"{sorted(GENERATORS)}, an SB3 algorithm class or an instance")
        return GENERATORS[key], dict(GEN_DEFAULTS[key])
    if isinstance(gen_algo, type) and issubclass(gen_algo, BaseAlgorithm):
        key = next((k for k, c in GENERATORS.items() if issubclass(gen_algo, c)), "")
        return gen_algo, dict(GEN_DEFAULTS.get(key, {}))
    raise SettingsError(f"{owner}: gen_algo must be 'ppo', 'sac', an SB3 class or an instance, "
                        f"got {gen_algo!r}")
