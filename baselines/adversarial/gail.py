"""GAIL (Ho & Ermon, 2016): a state-action discriminator ``D(s, a)`` against an SB3 generator.

``logit = r_theta(s, a)``, trained with binary cross-entropy (expert = 1); the generator's
reward is ``-log(1 - D(s, a)) = softplus(logit)``. The action of generator samples is the applied
(projected) one.

Example:
    >>> from baselines.adversarial import GAIL
    >>> gail = GAIL("M+B", "acil/maze2d-expert-v0", seed=0, log_dir="runs/gail")  # doctest: +SKIP
    >>> gail.learn(50_000)                                                        # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from baselines.adversarial.common import AdversarialTrainer, BasicRewardNet, RewardNet


class GAIL(AdversarialTrainer):
    """GAIL with a :class:`BasicRewardNet` on ``(s, a)``.

    Args:
        env, demonstrations, seed: as :class:`~baselines.adversarial.common.AdversarialTrainer`.
        disc_hidden: hidden widths of the default discriminator.
        Others: as :class:`~baselines.adversarial.common.AdversarialTrainer`.
    """

    def __init__(self, env: Any, demonstrations: Any, *,
                 disc_hidden: Sequence[int] = (256, 256), **settings: Any) -> None:
        self.disc_hidden = tuple(disc_hidden)
        super().__init__(env, demonstrations, **settings)

    def default_reward_net(self, observation_space, action_space) -> RewardNet:
        return BasicRewardNet(observation_space, action_space, hidden=self.disc_hidden,
                              use_state=True, use_action=True, use_next_state=False)

    def logits_expert_is_high(self, state, action, next_state, done, log_policy_act_prob=None):
        return self.reward_net(state, action, next_state, done)
