"""Observations from quick random-policy rollouts (tests, benchmarks, sanity checks)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


def random_rollout_observations(env_id: str, n: int = 10_000, seed: int = 0) -> np.ndarray:
    """``(n, obs_dim)`` observations visited by a bang-bang random policy, with resets.

    Bang-bang actions (random sign, magnitude 0.3-1) make the joints spin fast, so the
    velocity-weighted constraints see a wide range of weights.
    """
    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = []
    while len(out) < n:
        out.append(np.asarray(obs, dtype=np.float64))
        action = rng.choice([-1.0, 1.0], size=env.action_space.shape) * rng.uniform(0.3, 1.0)
        obs, _, terminated, truncated, _ = env.step(action.astype(np.float32))
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    return np.stack(out)
