"""GAIfO (Torabi et al., 2018): GAIL from observations, a state-transition discriminator
``D(s, s')``.

The same machinery as :class:`~baselines.adversarial.gail.GAIL` with
``use_action=False, use_next_state=True``: expert actions are never read, so GAIfO learns from
state-only (or infeasible-action) demonstrations alike.
"""

from __future__ import annotations

from baselines.adversarial.common import BasicRewardNet, RewardNet
from baselines.adversarial.gail import GAIL


class GAIfO(GAIL):
    """GAIL with a discriminator on ``(s, s')``.

    Args: as :class:`~baselines.adversarial.gail.GAIL`.
    """

    uses_expert_actions = False

    def default_reward_net(self, observation_space, action_space) -> RewardNet:
        return BasicRewardNet(observation_space, action_space, hidden=self.disc_hidden,
                              use_state=True, use_action=False, use_next_state=True)
