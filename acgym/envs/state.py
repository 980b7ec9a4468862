"""Start an episode from a given observation (DTWIL starts each alignment at the expert's s_0).

``env.reset(seed=..., options={"initial_state": obs0})`` on any ACIL task (through the
constraint wrapper) resets the base env and then sets its simulator state so that the first
observation equals ``obs0``:

- Maze2d: start and goal cells from ``obs0``, then the ball's position and velocity and the goal.
- Hopper / HalfCheetah (gymnasium MuJoCo v5): ``qpos = [x = 0, obs[:k]]``, ``qvel = obs[k:]``;
  the x position is not observed and is irrelevant to the dynamics. Hopper's observed
  velocities are clipped to +-10, so a clipped state is restored at the clip.
- Wipe: robosuite's full state (marker positions, contacts) is not in the observation; reset it
  with the demonstration's seed instead.

:func:`supports_initial_state` says beforehand whether an env can be restored this way (the
constraint wrapper exposes it as ``env.get_wrapper_attr("supports_initial_state")``), so a
caller chooses between the two resets without a reset that fails half-way: a failed first
``reset`` leaves Gymnasium's passive env checker without the data it compares the first
``step`` with.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from acgym.errors import ACILError

RESTORE_TOL = 1e-6


def _restore_maze(env: gym.Env, base, obs0: np.ndarray, seed, options) -> np.ndarray:
    opts = dict(options)
    opts["reset_cell"] = tuple(int(v) for v in base.xy_to_cell(obs0[:2]))
    opts["goal_cell"] = tuple(int(v) for v in base.xy_to_cell(obs0[4:6]))
    env.reset(seed=seed, options=opts)
    maze = base._maze_env
    maze.goal = np.array(obs0[4:6], dtype=np.float64)
    maze.point_env.set_state(np.array(obs0[:2], dtype=np.float64),
                             np.array(obs0[2:4], dtype=np.float64))
    return base._flatten(maze._get_obs(maze.point_env._get_obs()[0]))


def _restore_mujoco(env: gym.Env, base, obs0: np.ndarray, seed, options) -> np.ndarray:
    env.reset(seed=seed, options=options or None)
    nq = base.model.nq
    k = nq - 1  # v5 Hopper/HalfCheetah exclude the x position from the observation
    if obs0.shape != (k + base.model.nv,):
        raise ACILError(f"initial_state of shape {obs0.shape} does not fit {type(base).__name__} "
                        f"(expected ({k + base.model.nv},))")
    qpos = np.concatenate([[0.0], obs0[:k]])
    qvel = np.array(obs0[k:], dtype=np.float64)
    base.set_state(qpos, qvel)
    return base._get_obs()


def _restorer(base: gym.Env):
    """The restore function for the unwrapped env ``base``, or None when there is none."""
    from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
    from gymnasium.envs.mujoco.hopper_v5 import HopperEnv

    from acgym.envs.maze import Maze2dEnv

    if isinstance(base, Maze2dEnv):
        return _restore_maze
    if isinstance(base, (HopperEnv, HalfCheetahEnv)):
        return _restore_mujoco
    return None


def supports_initial_state(env: gym.Env) -> bool:
    """Whether :func:`reset_to_observation` can start ``env`` (any wrapping) at a given
    observation: True for Maze2d, Hopper and HalfCheetah, False for Wipe. Resets nothing."""
    return _restorer(env.unwrapped) is not None


def reset_to_observation(env: gym.Env, obs0, seed: int | None = None,
                         options: dict[str, Any] | None = None):
    """Reset ``env`` (the env under the constraint wrapper) so that it starts at ``obs0``.

    Returns:
        ``(obs, info)`` like ``reset``; ``obs`` equals ``obs0`` to 1e-6.

    Raises:
        ACILError: the env cannot be set to an arbitrary state, or the restore missed.
    """
    obs0 = np.asarray(obs0, dtype=np.float64)
    base = env.unwrapped
    options = {k: v for k, v in (options or {}).items() if k != "initial_state"}
    restore = _restorer(base)
    if restore is None:  # raised before anything is reset
        raise ACILError(
            f"{type(base).__name__} cannot be reset to an arbitrary observation "
            "(supports_initial_state is False); reset it with the demonstration's seed instead"
        )
    obs = restore(env, base, obs0, seed, options)
    if not np.allclose(obs, obs0, atol=RESTORE_TOL, rtol=0):
        worst = int(np.argmax(np.abs(obs - obs0)))
        raise ACILError(f"restoring the initial state missed observation entry {worst}: "
                        f"wanted {obs0[worst]}, got {obs[worst]}")
    return obs, {"restored_initial_state": True}
