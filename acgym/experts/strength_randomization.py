"""Actuator-strength randomisation for training experts whose gait survives weaker motors.

SAC experts trained on the plain MuJoCo envs often rely on saturated torques (26 % of our first
Hopper expert's actions violate H+B), so once their actions are projected onto a constrained
set the gait collapses. The paper's experts do not behave like that (its projected BC keeps the
hopper up). Training with a randomly weakened actuator in every episode, a standard
domain-randomisation device, gives an expert that still acts on the *unconstrained* action
space ``[-1, 1]^n`` of the base env but does not depend on the last bit of torque.

Example:
    >>> import gymnasium as gym
    >>> env = ActuatorStrengthRandomization(gym.make("Hopper-v5"), low=0.75, high=1.0, seed=0)
    >>> _ = env.reset(seed=0); 0.75 <= env.strength <= 1.0
    True
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from acgym.errors import ExpertError


class ActuatorStrengthRandomization(gym.ActionWrapper):
    """Scale every action by a strength ``k ~ U[low, high]`` drawn at each reset.

    The policy sees neither ``k`` nor the scaled action; the base env receives ``k * action``
    (equivalent to scaling the motors' gear). ``info["actuator_strength"]`` reports ``k``.
    """

    def __init__(self, env: gym.Env, low: float, high: float = 1.0, seed: int | None = None):
        super().__init__(env)
        if not (np.isfinite(low) and np.isfinite(high) and 0.0 < low <= high):
            raise ExpertError(
                f"actuator strength range must satisfy 0 < low <= high, got [{low}, {high}]"
            )
        self.low, self.high = float(low), float(high)
        self._rng = np.random.default_rng(seed)
        self.strength = 1.0

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.strength = float(self._rng.uniform(self.low, self.high))
        obs, info = self.env.reset(seed=seed, options=options)
        info["actuator_strength"] = self.strength
        return obs, info

    def action(self, action):
        return self.strength * np.asarray(action, dtype=np.float64)
