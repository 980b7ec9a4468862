"""MazeExpert: D4RL's waypoint controller (planner, PD law, API) and demo collection."""

from __future__ import annotations

import numpy as np
import pytest

from acgym.datasets import load
from acgym.envs.maze import MEDIUM_MAZE, Maze2dEnv
from acgym.errors import ExpertError
from acgym.experts.maze_expert import (
    MazeExpert,
    bfs_distances,
    collect_maze_demos,
    run_expert_episode,
    shortest_path,
)

GOAL = (6, 6)


def q_iteration(geometry, goal, n_iters=50, gamma=0.99):
    """D4RL's grid Q-iteration: reward 1 for being at the goal, actions stay/up/down/left/right."""
    moves = [(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)]
    rows, cols = geometry.shape
    q = np.zeros((rows, cols, len(moves)))
    for _ in range(n_iters):
        v = q.max(axis=2)
        new = np.zeros_like(q)
        for r, c in geometry.empty_cells:
            for a, (dr, dc) in enumerate(moves):
                nxt = (r + dr, c + dc) if geometry.is_free((r + dr, c + dc)) else (r, c)
                new[r, c, a] = float(nxt == goal) + gamma * v[nxt]
        q = new
    return q, moves


def test_bfs_path_is_what_d4rl_q_iteration_rolls_out():
    q, moves = q_iteration(MEDIUM_MAZE, GOAL)
    dist = bfs_distances(MEDIUM_MAZE, GOAL)
    for start in MEDIUM_MAZE.empty_cells:
        # greedy rollout of the Q-values, as D4RL's _new_target does
        cell, rollout = start, []
        for _ in range(100):
            if cell == GOAL:
                break
            dr, dc = moves[int(np.argmax(q[cell]))]
            cell = (cell[0] + dr, cell[1] + dc)
            rollout.append(cell)
        path = shortest_path(MEDIUM_MAZE, start, GOAL)
        assert len(rollout) == len(path) == dist[start], start
        assert (path[-1] if path else start) == GOAL
        for a, b in zip([start, *path[:-1]], path):  # consecutive cells are neighbours
            assert b in MEDIUM_MAZE.neighbours(a)
    assert dist.max() < 50  # so 50 Q-iterations suffice everywhere
    with pytest.raises(ExpertError):
        shortest_path(MEDIUM_MAZE, (0, 0), GOAL)


def test_action_is_the_clipped_pd_law():
    expert = MazeExpert()
    # ball at the centre of (4, 4), moving; the path from (4, 4) goes through (4, 5)
    obs = np.array([0.5, -0.5, 0.3, -0.2, 2.5, -2.5])
    waypoint = expert.current_waypoint(obs)
    assert tuple(MEDIUM_MAZE.xy_to_cell(waypoint)) == expert.waypoint_cells[0] == (4, 5)
    action, state = expert.predict(obs)
    expected = np.clip(10 * (waypoint - obs[:2]) - 1 * obs[2:4], -1, 1)
    np.testing.assert_allclose(action, expected, rtol=1e-6)
    assert state is None and action.dtype == np.float32
    # 0.11 from the (4, 5) centre (1.5, -0.5): not reached yet, and the law is unsaturated
    expert.reset()
    expert.predict(np.array([0.95, -0.5, 0.0, 0.0, 2.5, -2.5]))
    act, _ = expert.predict(np.array([1.4, -0.45, 0.02, 0.01, 2.5, -2.5]))
    np.testing.assert_allclose(act, [0.98, -0.51], rtol=1e-5)


def test_aims_at_the_goal_position_inside_the_goal_cell():
    expert = MazeExpert()
    obs = np.array([2.2, -2.2, 0.0, 0.0, 2.6, -2.4])
    np.testing.assert_allclose(expert.current_waypoint(obs), obs[4:6])


def test_predict_shapes_and_errors():
    expert = MazeExpert()
    obs = Maze2dEnv().reset(seed=0)[0]
    assert expert.predict(obs)[0].shape == (2,)
    assert expert.predict(obs[None], episode_start=np.array([True]))[0].shape == (1, 2)
    with pytest.raises(ExpertError, match="one env"):
        expert.predict(np.stack([obs, obs]))
    with pytest.raises(ExpertError, match="non-finite"):
        expert.predict(np.full(6, np.nan))


def test_expert_reaches_the_goal_from_random_starts():
    env, expert = Maze2dEnv(), MazeExpert()
    results = [run_expert_episode(env, expert, seed=s) for s in range(12)]
    assert all(success for _, success in results)
    lengths = [len(t) for t, _ in results]
    assert all(t.terminal and t.episode_return == 1.0 for t, _ in results)
    assert 50 < np.mean(lengths) < 300  # D4RL-like (the paper: about 185 steps per demo)


def test_expert_replans_without_reset_and_when_knocked_off():
    env, expert = Maze2dEnv(), MazeExpert()
    run_expert_episode(env, expert, seed=1)
    obs, _ = env.reset(seed=2)  # no expert.reset(): the jump to a new start is detected
    for _ in range(600):
        obs, _, terminated, truncated, _ = env.step(expert.predict(obs)[0])
        if terminated or truncated:
            break
    assert terminated
    # teleport the ball mid-episode into another corridor: it plans again from there
    obs, _ = env.reset(seed=3, options={"reset_cell": (1, 1)})
    expert.reset()
    expert.predict(obs)
    moved = obs.copy()
    moved[:2] = MEDIUM_MAZE.cell_to_xy((2, 5)) + 0.05
    expert.predict(moved)
    assert expert.waypoint_cells == shortest_path(MEDIUM_MAZE, (2, 5), GOAL)


def test_tiny_collect_is_reproducible_and_matches_the_shipped_dataset(tmp_path):
    ds = collect_maze_demos(3, seed=0, out=tmp_path / "maze.hdf5")
    back = load(tmp_path / "maze.hdf5")
    shipped = load("acil/maze2d-expert-v0")  # collected with seed 0: same first episodes
    for mine, disk, ref in zip(ds.trajectories, back.trajectories, shipped.trajectories):
        np.testing.assert_array_equal(mine.obs, disk.obs)
        # MuJoCo is deterministic per build; allow last-bit differences across platforms
        np.testing.assert_allclose(mine.obs, ref.obs, rtol=0, atol=1e-8)
        np.testing.assert_allclose(mine.acts, ref.acts, rtol=0, atol=1e-6)
        assert mine.seed == ref.seed and mine.terminal
    assert back.metadata.env_id == "ACIL/Maze2d-v0" and back.metadata.kind == "expert"
    assert back.metadata.expert_return == 1.0 and back.metadata.task is None
    assert "collect_maze_demos(n=3, seed=0" in back.metadata.command
    minari_ds = collect_maze_demos(2, seed=5, out=tmp_path / "root")
    assert minari_ds.dataset_id == "acil/maze2d-expert-v0"
    assert len(load("acil/maze2d-expert-v0", root=tmp_path / "root")) == 2
    with pytest.raises(FileExistsError):
        collect_maze_demos(2, seed=5, out=tmp_path / "root")
    with pytest.raises(ValueError, match="positive"):
        collect_maze_demos(0)
