"""Reward / discriminator nets and their losses (plus the policy log-prob AIRL needs).

:class:`RewardNet` and its subclasses map ``(s, a, s', done)`` batches to logits; the losses
(:func:`bce_disc_loss`, :func:`gradient_penalty`) train them; :func:`policy_log_prob` evaluates
``log pi(a | s)`` of an SB3 policy for AIRL's discriminator.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn
from torch.nn import functional as F

from acgym.errors import ACILError
from baselines.common import Standardizer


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

    The other arguments are those of :class:`RewardNet`.

    Args:
        hidden: hidden layer widths (default ``(256, 256)``).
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
    The other arguments are those of :class:`RewardNet` (``use_next_state`` / ``use_done``
    must be False: ``g`` is a function of ``(s, a)`` only).

    Args:
        discount: ``gamma`` of the shaping (use the generator's).
        hidden: hidden widths of ``g``.
        potential_hidden: hidden widths of ``h``.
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

