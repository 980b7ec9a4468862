"""baselines.evaluation: returns, success, d_dtw and projection rate from real rollouts."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import acgym.datasets as d
from acgym.errors import UnknownTaskError
from baselines.evaluation import EvalResult, episode_end, evaluate_policy

torch.set_num_threads(1)


class ConstantPolicy:
    """SB3-style policy that always proposes the same action."""

    def __init__(self, action):
        self.action = np.asarray(action, dtype=np.float32)

    def predict(self, obs, deterministic=True):
        return self.action.copy(), None


@pytest.fixture(scope="module")
def maze():
    return d.load("acil/maze2d-expert-v0")


def test_constant_policies_on_maze(maze):
    # zero action: feasible, never projected, never reaches the goal in 150 steps
    zero = evaluate_policy(ConstantPolicy([0.0, 0.0]), "M+B", n_episodes=2, seed=5,
                           expert_trajectories=maze, max_steps=150)
    assert zero.returns.shape == (2,) and zero.lengths.tolist() == [150, 150]
    assert zero.projection_rate == 0.0
    np.testing.assert_array_equal(zero.successes, [0.0, 0.0])
    assert zero.d_dtw.shape == (2,) and np.all(zero.d_dtw > 0)
    assert [r.shape for r in zero.rollouts] == [(151, 6), (151, 6)]
    # the ball stays where it started: the rollout is its first state repeated
    assert np.allclose(zero.rollouts[0][:, :2], zero.rollouts[0][0, :2], atol=1e-6)
    # a saturated action is infeasible for |a_i| <= 0.1: every step is projected
    full = evaluate_policy(ConstantPolicy([1.0, -1.0]), "ACIL/Maze2d-MB-v0", n_episodes=2,
                           seed=5, max_steps=50)
    assert full.projection_rate == 1.0 and full.d_dtw is None
    # same seeds, same initial states
    np.testing.assert_array_equal(full.rollouts[0][0], zero.rollouts[0][0])
    assert not np.array_equal(zero.rollouts[0][0], zero.rollouts[1][0])
    s = zero.summary()
    assert s["success_mean"] == 0.0 and s["projection_rate"] == 0.0 and s["n_episodes"] == 2
    assert s["d_dtw_mean"] == pytest.approx(float(np.mean(zero.d_dtw)))


def test_projected_expert_reaches_goal(maze):
    from acgym.experts.maze_expert import MazeExpert  # stateful: reset by episode_start

    res = evaluate_policy(MazeExpert(), "M+B", n_episodes=2, seed=0,
                          expert_trajectories=maze)
    assert 0.5 < res.projection_rate <= 1.0  # the expert mostly saturates
    assert res.successes.sum() >= 1 and res.returns.sum() == res.successes.sum()
    assert res.score == float(np.mean(res.successes))
    # reaching the goal is closer to the demos than standing still
    zero = evaluate_policy(ConstantPolicy([0.0, 0.0]), "M+B", n_episodes=2, seed=0,
                           expert_trajectories=maze)
    assert np.mean(res.d_dtw) < np.mean(zero.d_dtw)


def test_episode_ends_name_the_envs_own_reasons():
    # a held-still Hopper falls (terminated, no boolean info of its own); a step limit stops
    res = evaluate_policy(ConstantPolicy([0.0, 0.0, 0.0]), "H+B", n_episodes=2, seed=3)
    assert res.ends == ["terminated", "terminated"] and res.lengths.max() < 1000
    assert res.end_counts() == {"terminated": 2}
    stopped = evaluate_policy(ConstantPolicy([0.0, 0.0, 0.0]), "H+B", n_episodes=1, max_steps=5)
    assert stopped.ends == ["max_steps"]
    # the reasons are the boolean info entries that are true on the last step, sorted
    info = {"arm_contact": True, "joint_limit": np.bool_(True), "success": False,
            "wiped_fraction": 0.4, "TimeLimit.truncated": True, "acgym": {"projected": True}}
    assert episode_end(True, False, info) == "terminated: arm_contact, joint_limit"
    assert episode_end(True, False, {"success": True}) == "terminated: success"
    assert episode_end(False, True, info) == "truncated"
    res = EvalResult(returns=np.zeros(3), lengths=np.ones(3, dtype=int), successes=None,
                     d_dtw=None, projection_rate=0.0,
                     ends=["truncated", "terminated: success", "truncated"])
    assert list(res.end_counts().items()) == [("truncated", 2), ("terminated: success", 1)]


def test_no_success_key_gives_none():
    res = evaluate_policy(ConstantPolicy([0.0, 0.0, 0.0]), "H+B", n_episodes=1, max_steps=5)
    assert res.successes is None and res.score == float(res.returns[0])
    assert np.isnan(res.summary()["success_mean"])


def test_wipe_scores_the_return_although_it_reports_success():
    # the paper's Wipe column is the return; Wipe's info["success"] (a clean table) is kept
    res = evaluate_policy(ConstantPolicy(np.zeros(6)), "W+B", n_episodes=1, max_steps=5)
    assert res.successes is not None and res.score_metric == "return"
    assert res.score == float(res.returns[0]) and res.summary()["score"] == res.score


def test_an_env_outside_the_benchmark_scores_success_where_it_reports_it():
    res = EvalResult(returns=np.array([3.0, 5.0]), lengths=np.array([1, 1]),
                     successes=np.array([0.0, 1.0]), d_dtw=None, projection_rate=0.0)
    assert res.score_metric is None and res.score == 0.5
    res.score_metric = "return"
    assert res.score == 4.0


def test_errors(maze):
    with pytest.raises(TypeError, match="predict"):
        evaluate_policy(object(), "M+B")
    with pytest.raises(UnknownTaskError, match="unknown task"):
        evaluate_policy(ConstantPolicy([0.0, 0.0]), "X+Y")
    with pytest.raises(ValueError, match="n_episodes must be >= 1"):
        evaluate_policy(ConstantPolicy([0.0, 0.0]), "M+B", n_episodes=0)
