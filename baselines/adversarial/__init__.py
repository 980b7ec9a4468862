"""Adversarial imitation: shared machinery and the GAIL, GAIfO and AIRL learners."""

from baselines.adversarial.airl import AIRL
from baselines.adversarial.common import (
    AdversarialTrainer,
    BasicRewardNet,
    RewardFn,
    RewardNet,
    RewardVecEnvWrapper,
    ShapedRewardNet,
)
from baselines.adversarial.gaifo import GAIfO
from baselines.adversarial.gail import GAIL

__all__ = [
    "AIRL",
    "AdversarialTrainer",
    "BasicRewardNet",
    "GAIL",
    "GAIfO",
    "RewardFn",
    "RewardNet",
    "RewardVecEnvWrapper",
    "ShapedRewardNet",
]
