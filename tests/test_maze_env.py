"""Maze2dEnv: D4RL maze2d-medium protocol on PointMaze, flat observations, geometry."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

from acgym.envs.maze import (
    D4RL_MEDIUM_GOAL_CELL,
    MEDIUM_MAZE,
    MEDIUM_MAZE_MAP,
    SUCCESS_RADIUS,
    Maze2dEnv,
)
from acgym.errors import InvalidActionError

# D4RL's maze2d-medium string (d4rl/pointmaze/maze_model.py): '#' wall, 'O' empty, 'G' goal.
D4RL_MEDIUM = "########\\#OO##OO#\\#OO#OOO#\\##OOO###\\#OO#OOO#\\#O#OO#O#\\#OOO#OG#\\########"


@pytest.fixture(scope="module")
def env():
    e = Maze2dEnv()
    yield e
    e.close()


def test_layout_and_goal_match_d4rl_and_gymnasium_robotics():
    from gymnasium_robotics.envs.maze.maps import MEDIUM_MAZE as GR_MEDIUM

    rows = D4RL_MEDIUM.split("\\")
    d4rl = np.array([[1 if ch == "#" else 0 for ch in row] for row in rows])
    goal = [(r, c) for r, row in enumerate(rows) for c, ch in enumerate(row) if ch == "G"]
    np.testing.assert_array_equal(np.array(MEDIUM_MAZE_MAP), d4rl)
    np.testing.assert_array_equal(np.array(GR_MEDIUM), d4rl)
    assert goal == [D4RL_MEDIUM_GOAL_CELL] == [(6, 6)]


def test_check_env_passes():
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")  # unbounded obs, as PointMaze
        warnings.filterwarnings("ignore", message=".*alternative render modes.*")
        check_env(Maze2dEnv(max_episode_steps=20), skip_render_check=True)


def test_spaces_and_reset_layout(env):
    assert env.observation_space == gym.spaces.Box(-np.inf, np.inf, (6,), np.float64)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert env.dt == pytest.approx(0.01)
    obs, info = env.reset(seed=3)
    assert obs.shape == (6,) and obs.dtype == np.float64
    assert info["success"] is False and info["goal_cell"] == (6, 6)
    start = info["reset_cell"]
    assert start != (6, 6) and MEDIUM_MAZE.is_free(start)
    # position noise is at most 0.25 per axis around the cell centres; velocity starts at 0
    assert np.all(np.abs(obs[:2] - env.cell_to_xy(start)) <= 0.25)
    assert np.all(np.abs(obs[4:6] - env.cell_to_xy((6, 6))) <= 0.25)
    np.testing.assert_array_equal(obs[2:4], 0.0)
    np.testing.assert_array_equal(obs[4:6], env.goal)
    assert env.reset_cell == start


def test_same_seed_same_initial_obs():
    a, b = Maze2dEnv(), Maze2dEnv()
    np.testing.assert_array_equal(a.reset(seed=7)[0], b.reset(seed=7)[0])
    np.testing.assert_array_equal(a.reset()[0], b.reset()[0])  # the stream continues alike
    assert not np.array_equal(a.reset(seed=8)[0], b.reset(seed=9)[0])


def test_start_cells_cover_every_empty_cell_but_the_goal(env):
    env.reset(seed=0)
    counts: dict = {}
    for _ in range(1000):
        cell = env.reset()[1]["reset_cell"]
        counts[cell] = counts.get(cell, 0) + 1
    expected = set(MEDIUM_MAZE.empty_cells) - {(6, 6)}
    assert set(counts) == expected and len(expected) == 25
    assert min(counts.values()) > 15  # uniform: 40 expected per cell


def test_reset_options_override_and_reject_bad_cells(env):
    obs, info = env.reset(seed=0, options={"reset_cell": (1, 1), "goal_cell": (3, 3)})
    assert info["reset_cell"] == (1, 1) and info["goal_cell"] == (3, 3)
    assert tuple(env.xy_to_cell(obs[:2])) == (1, 1)
    assert tuple(env.xy_to_cell(obs[4:6])) == (3, 3)
    assert env.reset(seed=0)[1]["goal_cell"] == (6, 6)  # the override lasts one episode
    with pytest.raises(ValueError, match="wall"):
        env.reset(options={"reset_cell": (0, 0)})
    with pytest.raises(ValueError, match="differ"):
        env.reset(options={"reset_cell": (6, 6)})
    with pytest.raises(ValueError, match="accept"):
        env.reset(options={"start": (1, 1)})
    with pytest.raises(ValueError, match="pair of ints"):
        env.reset(options={"reset_cell": (1.5, 1)})


@pytest.mark.parametrize(
    "action",
    [
        np.array([np.nan, 0.0]),
        np.array([0.0, np.inf]),
        np.zeros(3),
        np.zeros((1, 2)),
        "left",
    ],
)
def test_invalid_actions_raise(env, action):
    env.reset(seed=0)
    with pytest.raises(InvalidActionError):
        env.step(action)


def test_step_before_reset_raises():
    with pytest.raises(gym.error.ResetNeeded):
        Maze2dEnv().step(np.zeros(2, dtype=np.float32))


def test_truncates_at_the_step_cap():
    env = Maze2dEnv(max_episode_steps=5)
    env.reset(seed=0)
    flags = [env.step(np.zeros(2, dtype=np.float32))[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]
    assert Maze2dEnv().max_episode_steps == 600


def test_reaching_the_goal_terminates_with_reward_one():
    env = Maze2dEnv()
    obs, _ = env.reset(seed=0, options={"reset_cell": (6, 5)})
    rewards = []
    for _ in range(200):
        action = np.clip(10 * (obs[4:6] - obs[:2]) - obs[2:4], -1, 1).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        if terminated:
            break
    assert terminated and not truncated and info["success"]
    assert rewards[-1] == 1.0 and sum(rewards) == 1.0  # the return is the success indicator
    assert np.linalg.norm(obs[:2] - obs[4:6]) <= SUCCESS_RADIUS


def test_velocity_is_clipped_near_five():
    env = Maze2dEnv()
    env.reset(seed=0, options={"reset_cell": (6, 1)})
    speeds = [env.step(np.array([1.0, 0.0], np.float32))[0][2] for _ in range(25)]
    assert 5.0 < max(speeds) < 5.3  # clipped to 5 before each step, plus one step of force
    # out-of-box actions are clipped by PointMaze, not rejected
    a = Maze2dEnv()
    b = Maze2dEnv()
    a.reset(seed=1)
    b.reset(seed=1)
    np.testing.assert_array_equal(
        a.step(np.array([7.0, -3.0]))[0], b.step(np.array([1.0, -1.0]))[0]
    )


def test_geometry_matches_pointmaze(env):
    maze = env._maze_env.maze
    for r in range(8):
        for c in range(8):
            np.testing.assert_allclose(env.cell_to_xy((r, c)), maze.cell_rowcol_to_xy([r, c]))
            centre = env.cell_to_xy((r, c))
            assert tuple(env.xy_to_cell(centre + 0.49)) == (r, c)
            assert tuple(env.xy_to_cell(centre)) == tuple(maze.cell_xy_to_rowcol(centre))
    rects = env.wall_rectangles()
    assert rects.shape == (int(env.maze_map.sum()), 4)
    for cell in MEDIUM_MAZE.empty_cells:  # no free cell centre lies in a wall
        x, y = env.cell_to_xy(cell)
        inside = (rects[:, 0] < x) & (x < rects[:, 2]) & (rects[:, 1] < y) & (y < rects[:, 3])
        assert not inside.any()
    assert env.cell_size == 1.0 and MEDIUM_MAZE.extent == (-4.0, 4.0, -4.0, 4.0)
    np.testing.assert_array_equal(
        env.xy_to_cell(np.array([[2.5, -2.5], [-2.5, 2.5]])), [[6, 6], [1, 1]]
    )


def test_constructor_rejects_bad_arguments():
    with pytest.raises(ValueError, match="max_episode_steps"):
        Maze2dEnv(max_episode_steps=0)
    with pytest.raises(ValueError, match="goal_cell"):
        Maze2dEnv(goal_cell=(0, 0))
    with pytest.raises(ValueError, match="position_noise_range"):
        Maze2dEnv(position_noise_range=0.6)


def test_zero_noise_puts_start_and_goal_on_cell_centres():
    env = Maze2dEnv(position_noise_range=0.0)
    obs, info = env.reset(seed=5)
    np.testing.assert_allclose(obs[:2], env.cell_to_xy(info["reset_cell"]))
    np.testing.assert_allclose(obs[4:6], env.cell_to_xy((6, 6)))
