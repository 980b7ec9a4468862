"""One alignment episode in the real env, and the resets and fall risk it needs.

* :func:`reset_to_expert_start`: start the env at a demo's first state (restored from the
  observation where the env allows, else reset by the demo's seed);
* :func:`align_episode`: roll the MPC controller out for one episode and record the surrogate;
* :func:`fit_fall_risk`: the learned fall risk the planner reads, refit every iteration.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from acgym.datasets import Trajectory
from acgym.errors import ACILError
from surrogate.models import FallRiskModel
from surrogate.planning.alignment import AlignmentController
from surrogate.profiling import TIMER


def supports_initial_state(env: gym.Env) -> bool:
    """Whether ``env`` can be reset to a given observation
    (``reset(options={"initial_state": obs0})``), as its constraint wrapper says; False for
    an env without one."""
    try:
        return bool(env.get_wrapper_attr("supports_initial_state"))
    except AttributeError:
        return False


def reset_to_expert_start(env: gym.Env, expert: Trajectory, seed: int) -> np.ndarray:
    """Reset ``env`` to the expert's initial state: from its observation where the simulator
    allows (Maze2d, Hopper, HalfCheetah), else by the demonstration's reset seed (Wipe, a
    user's env).

    Which of the two is decided before resetting (:func:`supports_initial_state`), so that no
    reset fails half-way (Gymnasium's passive env checker records the first reset, failed or
    not, and its first ``step`` check breaks on a failed one).

    Args:
        env: the constrained env.
        expert: the demonstration; ``expert.obs[0]`` is ``(obs_dim,)``.
        seed: the reset seed where the env is restored from the observation.

    Returns:
        the first observation ``(obs_dim,)``, equal to ``expert.obs[0]`` to 1e-6.

    Raises:
        ACILError: the env cannot be restored from an observation and the demonstration has
            no reset seed, or its seed does not reproduce its first observation.
    """
    if supports_initial_state(env):
        with TIMER.phase("env/reset"):
            obs, _ = env.reset(seed=seed, options={"initial_state": expert.obs[0]})
        return obs
    if expert.seed is None:
        raise ACILError(f"{type(env.unwrapped).__name__} cannot be reset to an observation and "
                        "the demonstration records no reset seed; use demonstrations collected "
                        "with their seeds (acil experts collect, or Trajectory(seed=...))")
    with TIMER.phase("env/reset"):
        obs, _ = env.reset(seed=expert.seed)
    if not np.allclose(obs, expert.obs[0], atol=1e-6):
        raise ACILError(f"reset(seed={expert.seed}) does not reproduce the expert's initial "
                        "observation; the demonstration and the environment do not match")
    return obs


def align_episode(env: gym.Env, controller: AlignmentController, expert: Trajectory,
                  max_steps: int, seed: int, progress=None) -> tuple[Trajectory, dict]:
    """Run one alignment episode from the expert's initial state; returns the surrogate and
    a summary (steps, return, final progression, why it ended)."""
    obs = reset_to_expert_start(env, expert, seed)
    observations, actions, rewards = [obs], [], []
    terminated = truncated = False
    reason = "cap"
    for _ in range(max_steps):
        action = controller.act(obs)
        with TIMER.phase("env/step"):
            obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(info["acgym"]["applied_action"])
        rewards.append(float(reward))
        if progress is not None:
            progress.update(1)
        if terminated or truncated:
            reason = "terminated" if terminated else "truncated"
            break
        if controller.done:
            reason = "expert consumed"
            break
    traj = Trajectory(obs=np.asarray(observations, dtype=np.float64),
                      acts=np.asarray(actions, dtype=np.float64),
                      rews=np.asarray(rewards, dtype=np.float64), terminal=bool(terminated))
    summary = {"steps": len(actions), "return": float(np.sum(rewards)), "t_pg": controller.t_pg,
               "expert_len": len(expert.acts), "end": reason}
    return traj, summary


def fit_fall_risk(config, data: list[Trajectory], device, seed: int):
    """``FallRiskModel.probability`` fitted on the expert demos and every rollout so far, or
    None when the planner does not use it or no episode has terminated yet (nothing to learn
    a fall from). Refitted from scratch each iteration, so a resumed run is unchanged."""
    if config.planner.fall_risk_weight <= 0 or not any(t.terminal for t in data):
        return None
    risk = FallRiskModel(len(data[0].obs[0]), within=config.planner.fall_risk_within,
                         device=device, seed=seed)
    risk.fit(data, seed=seed)
    return risk.probability
