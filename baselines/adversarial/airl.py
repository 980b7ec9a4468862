"""AIRL (Fu et al., 2018): a discriminator with the structure
``D = exp(f) / (exp(f) + pi(a | s))``.

``f(s, a, s') = g(s, a) + gamma * (1 - done) * h(s') - h(s)`` (:class:`ShapedRewardNet`), so the
logit is ``f - log pi(a | s)`` under the current generator policy. The generator's reward is
``f`` itself (as ``imitation``; the entropy term is left to the RL algorithm) or, with
``reward_includes_log_pi=True``, AIRL's ``log D - log(1 - D) = f - log pi``. After training
``g`` is the disentangled reward (``reward_test``).

``log pi`` of a generator sample is taken at the applied (projected) action: the density the
policy gives the action that was executed, not the density of the projected distribution.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th

from acgym.errors import ACILError
from baselines.adversarial.common import (
    AdversarialTrainer,
    RewardNet,
    ShapedRewardNet,
    policy_log_prob,
)
from baselines.settings import SettingsError


class AIRL(AdversarialTrainer):
    """AIRL with a shaped reward net.

    Args:
        disc_hidden: hidden widths of ``g`` and ``h`` of the default reward net.
        use_action: whether ``g`` reads the action (``False``: a state-only reward ``g(s)``).
        reward_includes_log_pi: give the generator ``f - log pi`` instead of ``f``.
        Others: as :class:`~baselines.adversarial.common.AdversarialTrainer`.
    """

    needs_log_prob = True

    def __init__(self, env: Any, demonstrations: Any, *,
                 disc_hidden: Sequence[int] = (256, 256), use_action: bool = True,
                 reward_includes_log_pi: bool = False, **settings: Any) -> None:
        self.disc_hidden = tuple(disc_hidden)
        self.use_action = bool(use_action)
        self.uses_expert_actions = self.use_action
        self.reward_includes_log_pi = bool(reward_includes_log_pi)
        given = settings.get("reward_net")
        if given is not None and not isinstance(given, ShapedRewardNet):
            raise SettingsError(
                f"AIRL: reward_net must be a ShapedRewardNet (g + gamma h(s') - h(s)), got "
                f"{type(given).__name__}"
            )
        super().__init__(env, demonstrations, **settings)

    def default_reward_net(self, observation_space, action_space) -> RewardNet:
        gamma = 0.99
        return ShapedRewardNet(observation_space, action_space, discount=gamma,
                               use_action=self.use_action, hidden=self.disc_hidden,
                               potential_hidden=self.disc_hidden)

    def _make_generator(self, gen_algo, gen_kwargs, policy_kwargs, venv):
        algo = super()._make_generator(gen_algo, gen_kwargs, policy_kwargs, venv)
        # the shaping uses the generator's discount
        if hasattr(self, "reward_net") and isinstance(self.reward_net, ShapedRewardNet):
            self.reward_net.discount = float(algo.gamma)
        return algo

    def logits_expert_is_high(self, state, action, next_state, done, log_policy_act_prob=None):
        if log_policy_act_prob is None:
            raise ACILError("AIRL's logits need log pi(a|s); pass log_policy_act_prob")
        return self.reward_net(state, action, next_state, done) - log_policy_act_prob

    def _learned_reward(self, state, action, next_state, done) -> th.Tensor:
        f = self.reward_net(state, action, next_state, done)
        if self.reward_includes_log_pi:
            f = f - policy_log_prob(self.gen_algo.policy, state, action)
        return f

    def reward_test(self, obs: np.ndarray, acts: np.ndarray) -> np.ndarray:
        """The disentangled reward ``g(s, a)``: ``(n, obs_dim), (n, act_dim)`` -> ``(n,)``."""
        s = th.as_tensor(np.asarray(obs), dtype=th.float32, device=self.device)
        a = th.as_tensor(np.asarray(acts), dtype=th.float32, device=self.device)
        with th.no_grad():
            return self.reward_net.g(s, a).cpu().numpy()
