"""The learned fall risk: labels, the classifier on a known rule, the planner's cost, DTWIL."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from acgym.constraints import Box
from acgym.datasets import Trajectory
from acgym.errors import ACILError
from surrogate.config import make_config
from surrogate.episode import fit_fall_risk as _fit_fall_risk
from surrogate.models import FallRiskModel, fall_labels
from surrogate.planning.alignment import AlignmentObjective, PlannerConfig


def _episode(length: int, terminal: bool, start: float = 0.0) -> Trajectory:
    """``obs[t] = [start + t, 0]``; ``length`` actions."""
    obs = np.stack([start + np.arange(length + 1.0), np.zeros(length + 1)], axis=1)
    return Trajectory(obs=obs, acts=np.zeros((length, 1)), terminal=terminal)


def test_labels_mark_the_last_k_states_of_a_terminated_episode_and_drop_an_unknown_future():
    states, labels = fall_labels([_episode(10, True), _episode(10, False, start=100.0)], 3)
    # terminated: all 11 states, the last 4 (3, 2, 1, 0 steps left) labelled 1
    np.testing.assert_array_equal(states[:11, 0], np.arange(11.0))
    np.testing.assert_array_equal(labels[:11], [0] * 7 + [1] * 4)
    # truncated: the 7 states with more than 3 steps left, all 0; the last 4 are left out
    np.testing.assert_array_equal(states[11:, 0], 100.0 + np.arange(7.0))
    np.testing.assert_array_equal(labels[11:], np.zeros(7))
    with pytest.raises(ACILError, match="fall_risk_within"):
        fall_labels([_episode(10, True)], 0)


def test_the_classifier_learns_how_close_a_fall_is():
    # the "height" obs[0] falls by 1 per step and the episode terminates when it reaches 0, so
    # a termination within 20 steps means a height of at most 20
    episodes = []
    for start in (60.0, 80.0, 100.0, 120.0):
        obs = np.stack([start - np.arange(start + 1), np.ones(int(start) + 1)], axis=1)
        episodes.append(Trajectory(obs=obs, acts=np.zeros((int(start), 1)), terminal=True))
    risk = FallRiskModel(2, within=20, hidden=32, seed=0)
    report = risk.fit(episodes, epochs=200, lr=3e-3, seed=0)
    assert report.positives > 0 and report.negatives > report.positives
    p = risk.probability(torch.tensor([[2.0, 1.0], [10.0, 1.0], [50.0, 1.0], [90.0, 1.0]]))
    assert p.shape == (4,)
    assert float(p[0]) > 0.9 and float(p[1]) > 0.8
    assert float(p[2]) < 0.1 and float(p[3]) < 0.1
    assert report.val_accuracy > 0.9
    with pytest.raises(ACILError, match=r"\(\.\.\., 2\)"):
        risk.probability(torch.zeros(3, 5))


class _Integrator:
    ensemble_size, obs_dim = 2, 2
    device = torch.device("cpu")

    def step(self, obs, act, generator=None, deterministic=False):
        return obs + act


def test_the_planner_adds_the_weighted_risk_of_every_predicted_state():
    def risk(states):  # 1 where the first coordinate is above 0.15, else 0
        return (states[..., 0] > 0.15).float()

    samples = torch.zeros(2, 4, 2)
    samples[0, :, 0] = 0.0     # stays at 0: no risk
    samples[1, :, 0] = 0.1     # s_1..s_4 = 0.1, 0.2, 0.3, 0.4: three risky states

    def costs(weight):
        cfg = PlannerConfig(horizon=4, population=2, elites=1, erc_beta=0.0,
                            fall_risk_weight=weight)
        objective = AlignmentObjective(_Integrator(), Box(2, 1.0), cfg, fall_risk=risk)
        objective.samples_are_feasible = True
        objective.reset_step(torch.zeros(2), torch.zeros(5, 2), None)
        return objective(samples, redraw=None)[0]

    torch.testing.assert_close(costs(2.5) - costs(0.0), torch.tensor([0.0, 7.5]),
                               check_dtype=False)
    with pytest.raises(ACILError, match="fall_risk_weight"):
        AlignmentObjective(_Integrator(), Box(2, 1.0),
                           PlannerConfig(horizon=4, population=2, elites=1, fall_risk_weight=-1.0))


def test_dtwil_fits_the_risk_only_when_asked_and_once_something_has_fallen():
    off = make_config("ACIL/Hopper-HB-v0", "quick", planner={"fall_risk_weight": 0.0})
    on = make_config("ACIL/Hopper-HB-v0", "quick", planner={"fall_risk_weight": 5.0,
                                                            "fall_risk_within": 3})
    assert make_config("ACIL/Hopper-HB-v0", "quick").planner.fall_risk_weight == 10.0
    fell = [_episode(30, False), _episode(12, True, start=5.0)]
    assert _fit_fall_risk(off, fell, torch.device("cpu"), seed=0) is None
    assert _fit_fall_risk(on, [_episode(30, False)], torch.device("cpu"), seed=0) is None
    probability = _fit_fall_risk(on, fell, torch.device("cpu"), seed=0)
    assert probability(torch.zeros(7, 2)).shape == (7,)


def test_load_rollouts_reads_a_checkpoint_in_order_and_names_a_folder_without_one(tmp_path):
    from surrogate.checkpoint import load_rollouts
    from surrogate.checkpoint import save_npz as _save_npz
    from surrogate.checkpoint import trajs_to_arrays as _trajs_to_arrays

    episodes = [_episode(5, True), _episode(3, False, start=7.0)]
    (tmp_path / "dtwil").mkdir()
    _save_npz(tmp_path / "dtwil" / "rollouts.npz", _trajs_to_arrays(dict(enumerate(episodes))))
    for folder in (tmp_path, tmp_path / "dtwil"):
        loaded = load_rollouts(folder)
        assert [len(t.acts) for t in loaded] == [5, 3]
        assert [t.terminal for t in loaded] == [True, False]
        np.testing.assert_array_equal(loaded[1].obs, episodes[1].obs)
    with pytest.raises(ACILError, match="no DTWIL rollouts"):
        load_rollouts(tmp_path / "missing")


def test_probability_is_the_sigmoid_of_the_logits_on_any_batch_shape():
    risk = FallRiskModel(5, seed=3)
    with torch.no_grad():
        risk.in_mean.normal_()
        risk.in_std.uniform_(0.5, 2.0)
    states = torch.randn(8, 11, 5)[:, 1:]  # a non-contiguous slice, as the planner passes
    expected = torch.sigmoid(risk.logits(states)).detach()
    got = risk.probability(states)
    assert got.shape == (8, 10)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-6)
