"""D4RL's waypoint expert for Maze2d-Medium, and the collection of its demonstrations.

The controller is D4RL's ``WaypointController`` (``d4rl/pointmaze/waypoint_controller.py``):

1. **Plan** on the cell grid: the shortest 4-connected path of empty cells from the ball's cell to
   the goal cell. D4RL greedily rolls out Q-values from 50 iterations of Q-iteration with
   discount 0.99; on this grid (every start is at most 50 cells from the goal) that greedy rollout
   is a shortest path, so we compute the same path by breadth-first search (exact, no iteration
   cap; ties broken in the order up, down, left, right). ``tests/test_maze_expert.py`` checks the
   equivalence against a Q-iteration.
2. **Follow** the centres of the path's cells: the current waypoint is replaced by the next one
   once the ball is within ``waypoint_radius`` (0.1) of it. D4RL's extra condition, a
   displacement per step below 0.1, always holds here (speed <= 5.23, 0.01 s per step). The last
   waypoint is the goal position itself, and whenever the ball is in the goal cell the
   controller aims at the goal position.
3. **Act** with a PD law: ``clip(p_gain * (waypoint - pos) - d_gain * vel, -1, 1)``, D4RL's gains
   ``p_gain = 10``, ``d_gain = 1``. PointMaze has D4RL's point mass (same gear 100, mass, damping,
   timestep, velocity clip, see :mod:`acgym.envs.maze`), so D4RL's gains apply unchanged; the
   numbers measured with them are in ``docs/maze.md``.

Two robustness rules that D4RL lacks (they only fire when the ball leaves its planned corridor):
the path is re-planned from the ball's cell when that cell is neither the current waypoint's
cell nor the previous one's, and the expert starts a new episode by itself when the goal moves or
the ball jumps (a reset), so forgetting :meth:`MazeExpert.reset` is harmless.

Example:
    >>> from acgym.envs.maze import Maze2dEnv
    >>> env, expert = Maze2dEnv(), MazeExpert()
    >>> obs, _ = env.reset(seed=0)
    >>> action, _ = expert.predict(obs)
    >>> action.shape, action.dtype
    ((2,), dtype('float32'))
"""

from __future__ import annotations

import shlex
import sys
from collections import deque
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from acgym.datasets import Dataset, DatasetMetadata, Trajectory, save_hdf5, save_minari
from acgym.envs.maze import MEDIUM_MAZE, Cell, Maze2dEnv, MazeGeometry
from acgym.errors import ExpertError

#: Gymnasium id of the Maze2d env (registered by ``import acgym``).
MAZE2D_ENV_ID = "ACIL/Maze2d-v0"
#: Id of the shipped Maze2d expert dataset.
MAZE2D_DATASET_ID = "acil/maze2d-expert-v0"


def bfs_distances(geometry: MazeGeometry, goal_cell: Sequence[int]) -> np.ndarray:
    """Grid distance (in cells, 4-connected) from every cell to ``goal_cell``.

    Args:
        geometry: the maze.
        goal_cell: ``(row, col)`` of an empty cell.

    Returns:
        ``(rows, cols)`` int64; ``-1`` for walls and cells that cannot reach the goal.
    """
    goal = (int(goal_cell[0]), int(goal_cell[1]))
    if not geometry.is_free(goal):
        raise ExpertError(f"goal cell {goal} is a wall or outside the maze")
    dist = np.full(geometry.shape, -1, dtype=np.int64)
    dist[goal] = 0
    queue = deque([goal])
    while queue:
        cell = queue.popleft()
        for nxt in geometry.neighbours(cell):
            if dist[nxt] < 0:
                dist[nxt] = dist[cell] + 1
                queue.append(nxt)
    return dist


def shortest_path(
    geometry: MazeGeometry, start_cell: Sequence[int], goal_cell: Sequence[int]
) -> list[Cell]:
    """Cells of a shortest 4-connected path, start excluded, goal included.

    Ties between equally short paths are broken in the neighbour order up, down, left, right.

    Raises:
        ExpertError: ``start_cell`` is a wall or cannot reach the goal.
    """
    dist = bfs_distances(geometry, goal_cell)
    cell = (int(start_cell[0]), int(start_cell[1]))
    if not geometry.is_free(cell) or dist[cell] < 0:
        raise ExpertError(f"no path from cell {cell} to the goal cell {tuple(goal_cell)}")
    path: list[Cell] = []
    while dist[cell] > 0:
        cell = next(n for n in geometry.neighbours(cell) if dist[n] == dist[cell] - 1)
        path.append(cell)
    return path


class MazeExpert:
    """D4RL's waypoint controller for :class:`~acgym.envs.maze.Maze2dEnv` (SB3-style API).

    Stateful (the waypoint index), so it acts on one env at a time: ``predict`` takes a ``(6,)``
    observation or a ``(1, 6)`` batch. It outputs actions of the *unconstrained* action space.

    Args:
        geometry: maze geometry (default: the medium maze).
        p_gain: proportional gain on ``waypoint - pos`` (D4RL: 10).
        d_gain: damping gain on the velocity (D4RL: 1, written ``d_gain=-1`` there).
        waypoint_radius: distance at which a waypoint counts as reached (D4RL: 0.1).
    """

    def __init__(
        self,
        geometry: MazeGeometry = MEDIUM_MAZE,
        p_gain: float = 10.0,
        d_gain: float = 1.0,
        waypoint_radius: float = 0.1,
    ) -> None:
        if not waypoint_radius > 0:
            raise ValueError(f"waypoint_radius must be > 0, got {waypoint_radius}")
        self.geometry = geometry
        self.p_gain = float(p_gain)
        self.d_gain = float(d_gain)
        self.waypoint_radius = float(waypoint_radius)
        self.reset()

    def reset(self) -> None:
        """Forget the plan (call at the start of every episode)."""
        self._path: list[Cell] = []
        self._start: Cell | None = None
        self._index = 0
        self._goal: np.ndarray | None = None
        self._last_pos: np.ndarray | None = None

    @property
    def waypoint_cells(self) -> list[Cell]:
        """Cells of the current plan (start excluded, goal cell last); empty before acting."""
        return list(self._path)

    def current_waypoint(self, obs: np.ndarray) -> np.ndarray:
        """``(2,)`` position the controller steers to for ``obs`` (without advancing the plan)."""
        obs = self._check_obs(obs)
        self._update(obs, advance=False)
        return self._target(obs)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """Action for one observation (SB3's ``predict`` signature).

        Args:
            observation: ``(6,)`` or ``(1, 6)`` ``[x, y, vx, vy, goal_x, goal_y]``.
            state: ignored (SB3 recurrent state).
            episode_start: ``(1,)`` bools; a True resets the plan (SB3's evaluation loop).
            deterministic: ignored; the controller is deterministic.

        Returns:
            ``(action, None)``, ``action`` float32 ``(2,)`` (or ``(1, 2)`` for a batch input).
        """
        del state, deterministic
        batched = np.ndim(observation) == 2
        if episode_start is not None and bool(np.any(episode_start)):
            self.reset()
        obs = self._check_obs(observation)
        self._update(obs, advance=True)
        target = self._target(obs)
        action = np.clip(self.p_gain * (target - obs[:2]) - self.d_gain * obs[2:4], -1.0, 1.0)
        self._last_pos = obs[:2].copy()
        action = action.astype(np.float32)
        return (action[None] if batched else action), None

    __call__ = predict

    # ---------------------------------------------------------------- internals
    def _check_obs(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, dtype=np.float64)
        if obs.ndim == 2 and obs.shape[0] == 1:
            obs = obs[0]
        if obs.shape != (6,):
            raise ExpertError(
                "MazeExpert is stateful and acts on one env: it needs a (6,) or (1, 6) "
                f"observation, got shape {np.shape(observation)}"
            )
        if not np.all(np.isfinite(obs)):
            raise ExpertError(f"MazeExpert got a non-finite observation {obs}")
        return obs

    def _plan(self, obs: np.ndarray) -> None:
        cell = tuple(int(v) for v in self.geometry.xy_to_cell(obs[:2]))
        goal_cell = tuple(int(v) for v in self.geometry.xy_to_cell(obs[4:6]))
        self._path = [] if cell == goal_cell else shortest_path(self.geometry, cell, goal_cell)
        self._start = cell
        self._index = 0
        self._goal = obs[4:6].copy()

    def _update(self, obs: np.ndarray, advance: bool) -> None:
        pos = obs[:2]
        new_episode = (
            self._goal is None
            or not np.allclose(self._goal, obs[4:6])
            or (self._last_pos is not None and np.linalg.norm(pos - self._last_pos) > 0.5)
        )
        if new_episode:
            self._plan(obs)
            return
        if self._index >= len(self._path):
            return
        cell = tuple(int(v) for v in self.geometry.xy_to_cell(pos))
        allowed = {self._path[self._index]}
        allowed.add(self._path[self._index - 1] if self._index > 0 else self._start)
        if cell not in allowed:  # knocked off the corridor: plan again from here
            self._plan(obs)
            return
        if (
            advance
            and self._index < len(self._path) - 1
            and np.linalg.norm(pos - self.geometry.cell_to_xy(self._path[self._index]))
            < self.waypoint_radius
        ):
            self._index += 1

    def _target(self, obs: np.ndarray) -> np.ndarray:
        goal = obs[4:6]
        cell = tuple(int(v) for v in self.geometry.xy_to_cell(obs[:2]))
        goal_cell = tuple(int(v) for v in self.geometry.xy_to_cell(goal))
        if cell == goal_cell or self._index >= len(self._path) - 1:
            return goal.copy()
        return self.geometry.cell_to_xy(self._path[self._index])


# --------------------------------------------------------------------------- collection
def run_expert_episode(
    env: Maze2dEnv, expert: MazeExpert, seed: int | None = None
) -> tuple[Trajectory, bool]:
    """Roll the expert out for one episode.

    Args:
        env: the maze env (its ``max_episode_steps`` caps the episode).
        expert: the controller (reset here).
        seed: ``env.reset(seed=...)``, recorded in the trajectory.

    Returns:
        ``(trajectory, success)``: ``obs (T + 1, 6)``, ``acts (T, 2)`` float32, ``rews (T,)``,
        ``infos["success"] (T,)``, ``terminal`` True when the goal was reached.
    """
    obs, _ = env.reset(seed=seed)
    expert.reset()
    observations, actions, rewards, successes = [obs], [], [], []
    terminated = truncated = False
    while not (terminated or truncated):
        action, _ = expert.predict(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        successes.append(info["success"])
    traj = Trajectory(
        obs=np.array(observations),
        acts=np.array(actions, dtype=np.float32),
        rews=np.array(rewards, dtype=np.float64),
        infos={"success": np.array(successes, dtype=bool)},
        terminal=bool(terminated),
        seed=seed,
    )
    return traj, bool(successes[-1])


def collect_maze_demos(
    n: int = 100,
    seed: int = 0,
    out: str | Path | None = None,
    *,
    dataset_id: str = MAZE2D_DATASET_ID,
    max_episode_steps: int = 600,
    overwrite: bool = False,
    command: str | None = None,
) -> Dataset:
    """Collect ``n`` successful expert demonstrations of Maze2d-Medium.

    Episode ``i`` resets with a seed drawn from ``np.random.default_rng(seed)`` (recorded in the
    trajectory, so ``env.reset(seed=traj.seed)`` reproduces its start). Episodes that miss the
    goal within ``max_episode_steps`` are dropped and counted in ``metadata.extra``; more than
    ``n`` of them raise :class:`ExpertError`.

    Args:
        n: number of demonstrations.
        seed: master seed.
        out: None (keep in memory), a Minari dataset root (the dataset goes to
            ``<out>/<dataset_id>``), or a ``.hdf5`` / ``.h5`` file (plain layout).
        dataset_id: Minari id used when ``out`` is a root.
        max_episode_steps: episode cap (D4RL: 600).
        overwrite: replace an existing output.
        command: the command line recorded in the metadata (default: this call).

    Returns:
        The :class:`~acgym.datasets.Dataset` (with ``path`` set when written).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive int, got {n!r}")
    env = Maze2dEnv(max_episode_steps=max_episode_steps)
    expert = MazeExpert()
    rng = np.random.default_rng(seed)
    trajs: list[Trajectory] = []
    failures = 0
    try:
        while len(trajs) < n:
            traj, success = run_expert_episode(env, expert, seed=int(rng.integers(2**31 - 1)))
            if success:
                trajs.append(traj)
                continue
            failures += 1
            if failures > n:
                raise ExpertError(
                    f"the maze expert failed {failures} episodes while collecting {n} demos; "
                    "check the env and the controller gains"
                )
    finally:
        env.close()
    lengths = [len(t) for t in trajs]
    if command is None:
        command = f"collect_maze_demos(n={n}, seed={seed}, max_episode_steps={max_episode_steps})"
    metadata = DatasetMetadata(
        env_id=MAZE2D_ENV_ID,
        task=None,
        kind="expert",
        expert_return=float(np.mean([t.episode_return for t in trajs])),
        command=command,
        description=(
            f"{n} demonstrations of D4RL's waypoint controller on Maze2d-Medium from random start "
            "cells to the fixed goal cell (6, 6); every demo reaches the goal (return 1)."
        ),
        extra={
            "algorithm": "D4RL waypoint controller (BFS grid planner + PD)",
            "p_gain": expert.p_gain,
            "d_gain": expert.d_gain,
            "waypoint_radius": expert.waypoint_radius,
            "seed": int(seed),
            "max_episode_steps": int(max_episode_steps),
            "goal_cell": list(env.goal_cell),
            "failed_episodes_dropped": failures,
            "success_rate": n / (n + failures),
            "mean_length": float(np.mean(lengths)),
            "total_steps": int(np.sum(lengths)),
        },
    )
    dataset = Dataset(tuple(trajs), metadata, env.observation_space, env.action_space)
    if out is None:
        return dataset
    out = Path(out)
    if out.suffix in (".hdf5", ".h5"):
        written = save_hdf5(dataset, out, overwrite=overwrite)
        return replace(dataset, path=written)
    written = save_minari(dataset, dataset_id, root=out, overwrite=overwrite)
    return replace(dataset, dataset_id=dataset_id, path=written / "data")


def command_line() -> str:
    """The current process's command line, shell-quoted (for ``DatasetMetadata.command``)."""
    return " ".join(shlex.quote(a) for a in [Path(sys.argv[0]).name, *sys.argv[1:]])
