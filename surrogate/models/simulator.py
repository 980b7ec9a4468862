"""The real simulator as a planner's dynamics model: DTWIL's MPC with *perfect* dynamics.

Each class has the ensemble's ``step(obs, act)`` interface (one "member"), so
:class:`~surrogate.planning.alignment.AlignmentController` can plan through the simulator
itself. It tells whether an alignment failure is the learned model's or the objective's
(``scripts/oracle_alignment.py``). Slow: a Python loop over the candidates.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from acgym.envs.maze import VELOCITY_CLIP


class _MujocoStepModel:
    """A MuJoCo model in the dynamics ensemble's interface (one "member"): each row's state is
    written into ``MjData``, stepped ``frame_skip`` times and read back. Subclasses map
    observations to and from the simulator state."""

    ensemble_size = 1
    device = torch.device("cpu")

    def __init__(self, model, frame_skip: int):
        self.model, self.data, self.frame_skip = model, mujoco.MjData(model), frame_skip

    def _write(self, state: np.ndarray, action: np.ndarray) -> None:
        raise NotImplementedError

    def _read(self, out: np.ndarray) -> None:
        raise NotImplementedError

    def step(self, obs: torch.Tensor, act: torch.Tensor, generator=None) -> torch.Tensor:
        """``(..., obs_dim), (..., A)`` -> next observations ``(..., obs_dim)``."""
        states = obs.reshape(-1, obs.shape[-1]).double().numpy()
        actions = act.reshape(-1, act.shape[-1]).double().numpy()
        out = states.copy()
        for i in range(len(states)):
            self._write(states[i], actions[i])
            mujoco.mj_forward(self.model, self.data)
            for _ in range(self.frame_skip):
                mujoco.mj_step(self.model, self.data)
            self._read(out[i])
        return torch.as_tensor(out, dtype=torch.float32).reshape(obs.shape)


class SimulatorModel(_MujocoStepModel):
    """Hopper / HalfCheetah: observation ``qpos[1:]`` then ``qvel`` (clipped to
    ``velocity_clip`` where the env clips it); the unobserved x position is set to 0."""

    def __init__(self, base_env, velocity_clip: float | None):
        super().__init__(base_env.model, base_env.frame_skip)
        self.obs_dim = base_env.observation_space.shape[0]
        self.velocity_clip = velocity_clip
        self._k = self.model.nq - 1  # x position is not observed

    def _write(self, state: np.ndarray, action: np.ndarray) -> None:
        d, k = self.data, self._k
        d.qpos[0], d.qpos[1:], d.qvel[:] = 0.0, state[:k], state[k:]
        d.ctrl[:] = action

    def _read(self, out: np.ndarray) -> None:
        d, k = self.data, self._k
        qvel = d.qvel if self.velocity_clip is None else np.clip(d.qvel, -self.velocity_clip,
                                                                 self.velocity_clip)
        out[:k], out[k:] = d.qpos[1:], qvel


class MazeSimulatorModel(_MujocoStepModel):
    """PointMaze: observation ``[x, y, vx, vy, gx, gy]`` is ``qpos``, ``qvel`` and the fixed
    goal; velocities are clipped to +-5 before each step as PointMaze does, and the ball
    collides with the walls."""

    def __init__(self, maze_env):
        point_env = maze_env._maze_env.point_env
        super().__init__(point_env.model, point_env.frame_skip)
        self.obs_dim = 6

    def _write(self, state: np.ndarray, action: np.ndarray) -> None:
        d = self.data
        d.qpos[:2] = state[:2]
        d.qvel[:2] = np.clip(state[2:4], -VELOCITY_CLIP, VELOCITY_CLIP)
        d.ctrl[:] = np.clip(action, -1.0, 1.0)

    def _read(self, out: np.ndarray) -> None:
        out[:2], out[2:4] = self.data.qpos[:2], self.data.qvel[:2]


def policy_rollout_candidates(policy, model, constraint, horizon: int):
    """``candidate_fn`` for :class:`~surrogate.planning.alignment.AlignmentController`: the SB3
    ``policy`` rolled out for ``horizon`` steps through ``model`` from the real state, each
    action projected at the predicted state it is applied at; ``(1, horizon, A)``."""

    def candidates(obs: np.ndarray, t_pg: int) -> torch.Tensor:
        s = torch.as_tensor(obs, dtype=torch.float32)[None]
        acts = []
        for _ in range(horizon):
            a = policy.predict(s.numpy(), deterministic=True)[0]
            a = constraint.project(s.double().numpy() if constraint.needs_obs else None, a)
            a = torch.as_tensor(a, dtype=torch.float32)
            acts.append(a[0])
            s = model.step(s, a)
        return torch.stack(acts)[None]

    return candidates
