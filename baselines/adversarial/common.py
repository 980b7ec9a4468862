"""Re-exports of the shared adversarial machinery (as ``imitation.algorithms.adversarial.common``).

The machinery lives in modules with one job each:

* :mod:`baselines.adversarial.reward_wrapper`: :class:`RewardVecEnvWrapper` (the env side of
  the :class:`RewardFn` seam) and its transition buffer;
* :mod:`baselines.adversarial.networks`: the reward / discriminator nets and their losses;
* :mod:`baselines.adversarial.trainer`: :class:`AdversarialTrainer`, the round loop that GAIL,
  GAIfO and AIRL subclass.
"""

from baselines.adversarial.networks import (
    BasicRewardNet,
    RewardNet,
    ShapedRewardNet,
    bce_disc_loss,
    gradient_penalty,
    mlp,
    policy_log_prob,
)
from baselines.adversarial.reward_wrapper import RewardFn, RewardVecEnvWrapper
from baselines.adversarial.trainer import (
    GEN_DEFAULTS,
    GENERATORS,
    AdversarialTrainer,
    resolve_generator,
)

__all__ = [
    "GENERATORS",
    "GEN_DEFAULTS",
    "AdversarialTrainer",
    "BasicRewardNet",
    "RewardFn",
    "RewardNet",
    "RewardVecEnvWrapper",
    "ShapedRewardNet",
    "bce_disc_loss",
    "gradient_penalty",
    "mlp",
    "policy_log_prob",
    "resolve_generator",
]
