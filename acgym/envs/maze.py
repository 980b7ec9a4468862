"""Maze2d-Medium: the D4RL ``maze2d-medium`` protocol on gymnasium-robotics' ``PointMaze``.

:class:`Maze2dEnv` wraps ``gymnasium_robotics.envs.maze.point_maze.PointMazeEnv`` (the env behind
``PointMaze_Medium-v3``) and gives it the protocol of D4RL's ``maze2d-medium-v1``, the source of
the paper's Maze tasks:

* fixed goal cell ``(row 6, col 6)`` (the ``G`` of D4RL's medium maze string), random start cell
  drawn uniformly from the empty cells other than the goal cell, both with PointMaze's uniform
  in-cell position noise (``+-0.25`` by default);
* flat observation ``[x, y, vx, vy, goal_x, goal_y]`` (``Box(-inf, inf, (6,), float64)``);
* action ``Box(-1, 1, (2,), float32)``: the force on the ball along x and y;
* sparse reward (``1.0`` when the ball is within 0.45 of the goal, else ``0.0``); the episode
  terminates on that step, so an episode's return is its success indicator;
* ``truncated`` after ``max_episode_steps`` (600, D4RL's cap) steps, inside the env (no
  ``TimeLimit`` needed).

Dynamics, checked against both sources: MuJoCo timestep 0.01 s with ``frame_skip=1`` (control at
100 Hz; PointMaze's docstring says 10 Hz, which is wrong), the action is clipped to ``[-1, 1]`` and
multiplied by the actuator gear 100 (N) on a ball of mass 4.19 kg (radius 0.1, density 1000) with
joint damping 1; before every step the joint velocities are clipped to ``+-5``, so an observed
velocity can reach about ``5.23`` (the force of the step comes after the clip). D4RL's
``maze2d`` uses the same model, gear, timestep and clip, so D4RL's controller gains carry over.
Differences from D4RL kept from PointMaze: in-cell noise ``+-0.25`` (D4RL ``+-0.1``, plus a
``N(0, 0.1)`` initial velocity), noise on the goal position too (D4RL's goal sits at the cell
centre), success radius 0.45 (D4RL's sparse reward uses 0.5), and a centred frame: cell
``(r, c)`` has its centre at ``x = c + 0.5 - 4``, ``y = 4 - r - 0.5``.

Example:
    >>> env = Maze2dEnv()
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["goal_cell"], tuple(env.xy_to_cell(obs[4:6]).tolist())
    ((6,), (6, 6), (6, 6))
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from acgym.validation import as_action

#: D4RL's ``maze2d-medium`` layout (``1`` = wall, ``0`` = empty), rows from the top (row 0 is the
#: largest y). Identical to ``gymnasium_robotics.envs.maze.maps.MEDIUM_MAZE``.
MEDIUM_MAZE_MAP: tuple[tuple[int, ...], ...] = (
    (1, 1, 1, 1, 1, 1, 1, 1),
    (1, 0, 0, 1, 1, 0, 0, 1),
    (1, 0, 0, 1, 0, 0, 0, 1),
    (1, 1, 0, 0, 0, 1, 1, 1),
    (1, 0, 0, 1, 0, 0, 0, 1),
    (1, 0, 1, 0, 0, 1, 0, 1),
    (1, 0, 0, 0, 1, 0, 0, 1),
    (1, 1, 1, 1, 1, 1, 1, 1),
)

#: The goal cell ``(row, col)`` of D4RL's ``maze2d-medium`` (the ``G`` in its maze string).
D4RL_MEDIUM_GOAL_CELL: tuple[int, int] = (6, 6)

#: Distance to the goal at which PointMaze counts success (and terminates, and rewards 1).
SUCCESS_RADIUS: float = 0.45

#: PointMaze clips the ball's joint velocities to this bound before each step.
VELOCITY_CLIP: float = 5.0

#: Observation layout: index of each named entry.
OBS_INDEX: dict[str, int] = {"x": 0, "y": 1, "vx": 2, "vy": 3, "goal_x": 4, "goal_y": 5}

Cell = tuple[int, int]


@dataclass(frozen=True, eq=False)
class MazeGeometry:
    """Cell grid of a PointMaze map and the conversions between cells and positions.

    The frame is gymnasium-robotics': the maze is centred on the origin, column ``c`` grows with
    x and row ``r`` grows with -y. Cell ``(r, c)`` covers ``[x_c - s/2, x_c + s/2] x
    [y_r - s/2, y_r + s/2]`` around its centre ``x_c = (c + 0.5) s - W s / 2``,
    ``y_r = H s / 2 - (r + 0.5) s`` (``s`` the cell size, ``H x W`` the map shape).

    Args:
        maze_map: ``(H, W)`` integers, ``1`` for a wall, ``0`` for an empty cell.
        cell_size: side of a cell (PointMaze's ``maze_size_scaling``, 1.0).
    """

    maze_map: np.ndarray
    cell_size: float = 1.0
    _free: frozenset = field(init=False, repr=False)

    def __post_init__(self) -> None:
        arr = np.array(self.maze_map, dtype=np.int8)
        if arr.ndim != 2 or arr.size == 0 or not np.isin(arr, (0, 1)).all():
            raise ValueError(
                f"MazeGeometry needs a non-empty 2-D map of 0 (empty) and 1 (wall), got "
                f"{np.asarray(self.maze_map)!r}"
            )
        if not self.cell_size > 0:
            raise ValueError(f"MazeGeometry needs cell_size > 0, got {self.cell_size}")
        arr.setflags(write=False)
        object.__setattr__(self, "maze_map", arr)
        free = frozenset((int(r), int(c)) for r, c in zip(*np.nonzero(arr == 0)))
        object.__setattr__(self, "_free", free)

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the map."""
        return self.maze_map.shape  # type: ignore[return-value]

    @property
    def empty_cells(self) -> list[Cell]:
        """Every empty cell ``(row, col)``, in row-major order."""
        return sorted(self._free)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the whole map, walls included."""
        rows, cols = self.shape
        half_w, half_h = cols * self.cell_size / 2, rows * self.cell_size / 2
        return (-half_w, half_w, -half_h, half_h)

    def is_free(self, cell: Sequence[int]) -> bool:
        """Whether ``cell`` ``(row, col)`` lies in the map and is not a wall."""
        return (int(cell[0]), int(cell[1])) in self._free

    def cell_to_xy(self, cell: Sequence[int] | np.ndarray) -> np.ndarray:
        """Centre of a cell.

        Args:
            cell: ``(2,)`` ``(row, col)``, or ``(..., 2)`` of them.

        Returns:
            ``(2,)`` (or ``(..., 2)``) float64 ``(x, y)``.
        """
        rc = np.asarray(cell, dtype=np.float64)
        rows, cols = self.shape
        x = (rc[..., 1] + 0.5) * self.cell_size - cols * self.cell_size / 2
        y = rows * self.cell_size / 2 - (rc[..., 0] + 0.5) * self.cell_size
        return np.stack([x, y], axis=-1)

    def xy_to_cell(self, xy: Sequence[float] | np.ndarray) -> np.ndarray:
        """Cell that contains a position (no bounds check: it may lie outside the map).

        Args:
            xy: ``(2,)`` ``(x, y)``, or ``(..., 2)`` of them.

        Returns:
            ``(2,)`` (or ``(..., 2)``) int64 ``(row, col)``.
        """
        p = np.asarray(xy, dtype=np.float64)
        rows, cols = self.shape
        row = np.floor((rows * self.cell_size / 2 - p[..., 1]) / self.cell_size)
        col = np.floor((p[..., 0] + cols * self.cell_size / 2) / self.cell_size)
        return np.stack([row, col], axis=-1).astype(np.int64)

    def wall_rectangles(self) -> np.ndarray:
        """Axis-aligned rectangles of the wall cells (for plots and collision checks).

        Returns:
            ``(K, 4)`` float64 ``[x_min, y_min, x_max, y_max]``, one row per wall cell,
            row-major.
        """
        walls = np.argwhere(self.maze_map == 1)
        centres = self.cell_to_xy(walls).reshape(-1, 2)
        half = self.cell_size / 2
        return np.concatenate([centres - half, centres + half], axis=1)

    def neighbours(self, cell: Sequence[int]) -> list[Cell]:
        """Empty 4-neighbours of ``cell``, in the order up (row - 1), down, left, right."""
        r, c = int(cell[0]), int(cell[1])
        steps = ((-1, 0), (1, 0), (0, -1), (0, 1))
        return [(r + dr, c + dc) for dr, dc in steps if (r + dr, c + dc) in self._free]


#: Geometry of the medium maze (cell size 1).
MEDIUM_MAZE = MazeGeometry(np.array(MEDIUM_MAZE_MAP))


class Maze2dEnv(gym.Env[np.ndarray, np.ndarray]):
    """PointMaze-Medium with D4RL's ``maze2d-medium`` protocol and a flat observation.

    Observation ``(6,)`` float64: ``[x, y, vx, vy, goal_x, goal_y]`` (see :data:`OBS_INDEX`).
    Action ``(2,)`` float32 in ``[-1, 1]``: force along x and y (finite actions outside the box
    are clipped by PointMaze; NaN, inf or a wrong shape raise
    :class:`~acgym.errors.InvalidActionError`).
    Reward ``1.0`` on the step that brings the ball within :data:`SUCCESS_RADIUS` of the goal
    (which terminates the episode), else ``0.0``. ``truncated`` after ``max_episode_steps``
    steps. ``info["success"]`` on reset and every step.

    ``reset(options=...)`` accepts ``"goal_cell"`` and ``"reset_cell"`` (``(row, col)`` of empty
    cells, different from each other) to override the fixed goal cell and the random start
    cell. All randomness (start cell, both position noises) comes from ``self.np_random``, so
    the same seed gives the same initial observation.

    Args:
        max_episode_steps: steps before ``truncated`` (D4RL: 600).
        goal_cell: default goal cell ``(row, col)`` (D4RL: ``(6, 6)``).
        position_noise_range: half-width of the uniform in-cell noise added to the start and goal
            positions, in cell sizes (PointMaze: 0.25).
        render_mode: passed to PointMaze (``"human"``, ``"rgb_array"``, ``"depth_array"``).
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 100}

    def __init__(
        self,
        max_episode_steps: int = 600,
        goal_cell: Sequence[int] = D4RL_MEDIUM_GOAL_CELL,
        position_noise_range: float = 0.25,
        render_mode: str | None = None,
    ) -> None:
        from gymnasium_robotics.envs.maze.point_maze import PointMazeEnv

        if isinstance(max_episode_steps, bool) or not isinstance(
            max_episode_steps, (int, np.integer)
        ):
            raise TypeError(f"max_episode_steps must be an int, got {max_episode_steps!r}")
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        if not 0 <= position_noise_range < 0.5:
            raise ValueError(
                f"position_noise_range must be in [0, 0.5) (a fraction of a cell), got "
                f"{position_noise_range}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.geometry = MEDIUM_MAZE
        self.max_episode_steps = int(max_episode_steps)
        self.goal_cell: Cell = self._check_cell(goal_cell, "goal_cell")
        self.render_mode = render_mode
        self._maze_env = PointMazeEnv(
            maze_map=[list(row) for row in MEDIUM_MAZE_MAP],
            render_mode=render_mode,
            reward_type="sparse",
            continuing_task=False,
        )
        # PointMaze writes its maze XML to a temporary file that it never deletes; the model is
        # in memory now, so remove it (one leaked file per env otherwise).
        with contextlib.suppress(OSError):
            os.remove(self._maze_env.tmp_xml_file_path)
        # PointMazeEnv forwards unknown kwargs to MujocoEnv too, so set the noise afterwards.
        self._maze_env.position_noise_range = float(position_noise_range)
        self.position_noise_range = float(position_noise_range)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._elapsed_steps: int | None = None
        self._reset_cell: Cell | None = None
        self._episode_goal_cell: Cell = self.goal_cell

    # ----------------------------------------------------------------- geometry
    @property
    def cell_size(self) -> float:
        """Side of a maze cell (1.0)."""
        return self.geometry.cell_size

    @property
    def maze_map(self) -> np.ndarray:
        """``(8, 8)`` int8 map, ``1`` = wall (read-only)."""
        return self.geometry.maze_map

    def cell_to_xy(self, cell: Sequence[int] | np.ndarray) -> np.ndarray:
        """Centre ``(x, y)`` of cell ``(row, col)``; see :meth:`MazeGeometry.cell_to_xy`."""
        return self.geometry.cell_to_xy(cell)

    def xy_to_cell(self, xy: Sequence[float] | np.ndarray) -> np.ndarray:
        """Cell ``(row, col)`` containing ``(x, y)``; see :meth:`MazeGeometry.xy_to_cell`."""
        return self.geometry.xy_to_cell(xy)

    def wall_rectangles(self) -> np.ndarray:
        """``(K, 4)`` wall rectangles ``[x_min, y_min, x_max, y_max]``."""
        return self.geometry.wall_rectangles()

    @property
    def goal(self) -> np.ndarray:
        """``(2,)`` goal position of the current episode (after reset)."""
        return np.array(self._maze_env.goal, dtype=np.float64)

    @property
    def dt(self) -> float:
        """Seconds of simulated time per step (0.01)."""
        return float(self._maze_env.point_env.dt)

    @property
    def reset_cell(self) -> Cell | None:
        """Start cell of the current episode (``None`` before the first reset)."""
        return self._reset_cell

    # ---------------------------------------------------------------- gym API
    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: goal in the goal cell, ball in a random other empty cell.

        Args:
            seed: seeds ``self.np_random``, the only source of randomness.
            options: optional ``"goal_cell"`` / ``"reset_cell"`` ``(row, col)`` overrides.

        Returns:
            ``obs`` ``(6,)`` and ``info`` with ``success`` (always False), ``goal_cell`` and
            ``reset_cell``.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"goal_cell", "reset_cell"}
        if unknown:
            raise ValueError(
                "Maze2dEnv.reset options accept 'goal_cell' and 'reset_cell', got "
                f"{sorted(unknown)}"
            )
        goal_cell = options.get("goal_cell")
        goal_cell = (
            self.goal_cell if goal_cell is None else self._check_cell(goal_cell, "goal_cell")
        )
        reset_cell = options.get("reset_cell")
        if reset_cell is None:
            candidates = [c for c in self.geometry.empty_cells if c != goal_cell]
            reset_cell = candidates[int(self.np_random.integers(len(candidates)))]
        else:
            reset_cell = self._check_cell(reset_cell, "reset_cell")
            if reset_cell == goal_cell:
                raise ValueError(
                    f"reset_cell must differ from goal_cell, both are {goal_cell}: the episode "
                    "would start at the goal"
                )
        # One generator for everything: PointMaze draws its position noise from ours.
        self._maze_env.np_random = self.np_random
        obs_dict, _ = self._maze_env.reset(
            options={"goal_cell": np.array(goal_cell), "reset_cell": np.array(reset_cell)}
        )
        self._elapsed_steps = 0
        self._reset_cell = reset_cell
        self._episode_goal_cell = goal_cell
        obs = self._flatten(obs_dict)
        success = bool(np.linalg.norm(obs[:2] - obs[4:]) <= SUCCESS_RADIUS)
        return obs, {"success": success, "goal_cell": goal_cell, "reset_cell": reset_cell}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply a force for one 0.01 s step.

        Args:
            action: ``(2,)`` force in ``[-1, 1]`` (clipped by PointMaze if outside).

        Returns:
            ``obs (6,)``, ``reward`` (0 or 1), ``terminated`` (goal reached), ``truncated``
            (step cap reached), ``info`` with ``success``.

        Raises:
            InvalidActionError: the action is not a finite ``(2,)`` array.
            gymnasium.error.ResetNeeded: ``step`` before the first ``reset``.
        """
        if self._elapsed_steps is None:
            raise gym.error.ResetNeeded("Maze2dEnv.step called before reset()")
        act = self._check_action(action)
        obs_dict, reward, terminated, _, info = self._maze_env.step(act)
        self._elapsed_steps += 1
        truncated = self._elapsed_steps >= self.max_episode_steps
        return (
            self._flatten(obs_dict),
            float(reward),
            bool(terminated),
            bool(truncated),
            {"success": bool(info["success"])},
        )

    def render(self):
        """Render through PointMaze (needs ``render_mode`` at construction)."""
        return self._maze_env.render()

    def close(self) -> None:
        """Close PointMaze's MuJoCo env (and its viewer, if any)."""
        self._maze_env.close()

    # ---------------------------------------------------------------- helpers
    @staticmethod
    def _flatten(obs_dict: Mapping[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([obs_dict["observation"], obs_dict["desired_goal"]]).astype(
            np.float64
        )

    def _check_cell(self, cell: Any, name: str) -> Cell:
        try:
            arr = np.asarray(cell)
            ok = arr.shape == (2,) and np.issubdtype(arr.dtype, np.integer)
        except Exception:  # noqa: BLE001 - anything unparsable is reported below
            ok = False
        if not ok:
            raise ValueError(f"{name} must be a (row, col) pair of ints, got {cell!r}")
        rc = (int(arr[0]), int(arr[1]))
        if not self.geometry.is_free(rc):
            raise ValueError(
                f"{name} {rc} is a wall or outside the {self.geometry.shape} map; empty cells: "
                f"{self.geometry.empty_cells}"
            )
        return rc

    @staticmethod
    def _check_action(action: Any) -> np.ndarray:
        return as_action(action, 2, "Maze2dEnv")
