"""Tests of acgym.dtw's MinMaxNormalizer and the d_dtw metric."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from acgym.dtw import (
    MinMaxNormalizer,
    d_dtw,
    d_dtw_rollouts,
    dtw,
    dtw_to_demos,
    expert_floor,
    metric_normalizer,
)
from acgym.errors import InvalidActionError


def demos(seed=0, lengths=(30, 25, 35), d=4):
    rng = np.random.default_rng(seed)
    out = []
    for T in lengths:
        t = np.linspace(0, 1, T)[:, None]
        out.append(
            np.sin(3 * t + rng.normal(size=(1, d))) * rng.uniform(1, 5, size=d)
            + 0.05 * rng.normal(size=(T, d))
        )
    return out


# ---------------------------------------------------------------------------------------------
# MinMaxNormalizer


def test_fit_maps_expert_range_to_unit_interval():
    x = np.array([[0.0, -2.0, 5.0], [4.0, 2.0, 5.0], [2.0, 0.0, 5.0]])
    norm = MinMaxNormalizer.fit(x)
    z = norm.transform(x)
    np.testing.assert_array_equal(norm.low, [0.0, -2.0, 5.0])
    np.testing.assert_array_equal(norm.high, [4.0, 2.0, 5.0])
    np.testing.assert_allclose(z[:, :2], [[0.0, 0.0], [1.0, 1.0], [0.5, 0.5]])
    # the zero-range dimension maps to 0 for any finite input, without NaN
    assert np.all(z[:, 2] == 0.0)
    z_out = norm.transform(np.array([[8.0, 6.0, -100.0]]))
    np.testing.assert_allclose(z_out, [[2.0, 2.0, 0.0]])  # outside the range: not clipped
    assert not np.isnan(z_out).any()


def test_fit_on_several_trajectories_equals_concatenation():
    trajs = demos()
    a = MinMaxNormalizer.fit(trajs)
    b = MinMaxNormalizer.fit(np.concatenate(trajs))
    np.testing.assert_array_equal(a.low, b.low)
    np.testing.assert_array_equal(a.high, b.high)
    stacked = np.stack([t[:20] for t in trajs])  # (N, T, d)
    c = MinMaxNormalizer.fit(stacked)
    np.testing.assert_array_equal(c.low, np.concatenate([t[:20] for t in trajs]).min(0))


def test_torch_transform_matches_numpy_and_keeps_dtype_device():
    x = np.array([[0.0, 1.0, 3.0], [2.0, 1.0, 7.0]])
    norm = MinMaxNormalizer.fit(x)
    q = np.random.default_rng(0).normal(size=(5, 4, 3))
    z_np = norm.transform(q)
    z_t = norm(torch.tensor(q))
    assert isinstance(z_t, torch.Tensor) and z_t.dtype == torch.float64
    np.testing.assert_allclose(z_t.numpy(), z_np)
    z32 = norm(torch.tensor(q, dtype=torch.float32))
    assert z32.dtype == torch.float32
    np.testing.assert_allclose(z32.numpy(), z_np, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(norm.inverse_transform(z_np)[..., [0, 2]], q[..., [0, 2]])
    np.testing.assert_allclose(
        norm.inverse_transform(torch.tensor(z_np)).numpy()[..., 0], q[..., 0]
    )


def test_normalizer_errors():
    with pytest.raises(InvalidActionError, match="high must be >= low"):
        MinMaxNormalizer([0.0, 1.0], [1.0, 0.0])
    with pytest.raises(InvalidActionError, match="same shape"):
        MinMaxNormalizer([0.0], [1.0, 2.0])
    with pytest.raises(InvalidActionError, match="finite"):
        MinMaxNormalizer.fit(np.array([[0.0, np.nan]]))
    with pytest.raises(InvalidActionError, match="different state dimensions"):
        MinMaxNormalizer.fit([np.zeros((3, 2)), np.zeros((3, 3))])
    with pytest.raises(InvalidActionError, match="states must be"):
        MinMaxNormalizer.fit([])
    norm = MinMaxNormalizer.fit(np.zeros((3, 2)))
    with pytest.raises(InvalidActionError, match=r"\(\.\.\., 2\)"):
        norm.transform(np.zeros((4, 3)))
    with pytest.raises(InvalidActionError, match=r"\(\.\.\., 2\)"):
        norm.transform(torch.zeros(4, 3))
    assert "zero_range_dims=2" in repr(norm)


# ---------------------------------------------------------------------------------------------
# d_dtw


def manual_d_dtw(rollout, experts, idx=None):
    sel = (lambda x: x) if idx is None else (lambda x: x[:, idx])
    allx = np.concatenate([sel(e) for e in experts])
    lo, hi = allx.min(0), allx.max(0)
    span = np.where(hi > lo, hi - lo, 1.0)
    keep = hi > lo

    def nz(x):
        return np.where(keep, (sel(x) - lo) / span, 0.0)

    return min(dtw(nz(rollout), nz(e)) for e in experts)


def test_d_dtw_is_dtw_to_nearest_demo_on_normalised_states():
    experts = demos()
    rollout = demos(seed=1, lengths=(28,))[0]
    got = d_dtw(rollout, experts)
    assert got == pytest.approx(manual_d_dtw(rollout, experts), rel=1e-12)
    each = dtw_to_demos(rollout, experts)
    assert each.shape == (3,) and got == each.min()


def test_d_dtw_of_a_demo_against_itself_is_zero_and_not_per_step_by_default():
    experts = demos()
    assert d_dtw(experts[1], experts) == 0.0
    rollout = experts[0] + 0.1
    raw = d_dtw(rollout, experts[:1])
    per = d_dtw(rollout, experts[:1], per_step=True)
    assert per == pytest.approx(raw / len(experts[0]))


def test_d_dtw_is_invariant_to_rescaling_a_dimension():
    """Normalisation by the expert range: units of a state entry do not matter."""
    experts = demos()
    rollout = demos(seed=2, lengths=(31,))[0]
    scale = np.array([1000.0, 1.0, 0.001, -3.0])
    shift = np.array([5.0, -2.0, 0.0, 1.0])
    base = d_dtw(rollout, experts)
    moved = d_dtw(rollout * scale + shift, [e * scale + shift for e in experts])
    assert moved == pytest.approx(base, rel=1e-9)


def test_indices_select_entries_everywhere():
    experts = demos()
    rollout = demos(seed=3, lengths=(20,))[0]
    idx = [0, 2]
    got = d_dtw(rollout, experts, indices=idx)
    assert got == pytest.approx(manual_d_dtw(rollout, experts, idx), rel=1e-12)
    assert got == pytest.approx(d_dtw(rollout[:, idx], [e[:, idx] for e in experts]), rel=1e-12)
    assert d_dtw(rollout, experts, indices=slice(0, 4, 2)) == pytest.approx(got, rel=1e-12)
    with pytest.raises(InvalidActionError, match="out of range"):
        d_dtw(rollout, experts, indices=[0, 9])


def test_rollouts_and_a_shared_normalizer():
    experts = demos()
    rollouts = demos(seed=4, lengths=(20, 33))
    norm = metric_normalizer(experts)
    vals = d_dtw_rollouts(rollouts, experts, normalizer=norm)
    assert vals.shape == (2,)
    np.testing.assert_allclose(vals, [d_dtw(r, experts) for r in rollouts], rtol=1e-12)
    with pytest.raises(InvalidActionError, match="normalizer has dim 4"):
        d_dtw(rollouts[0], experts, indices=[0], normalizer=norm)


def test_early_termination_is_penalised():
    """All expert states must be matched, so a truncated rollout pays for the rest."""
    experts = demos(lengths=(40, 40))
    assert d_dtw(experts[0][:10], experts[:1]) > d_dtw(experts[0][:35], experts[:1]) > 0.0


def test_expert_floor_is_leave_one_out():
    experts = demos(lengths=(30, 25, 35, 28))
    floor = expert_floor(experts)
    assert floor.shape == (4,)
    norm = metric_normalizer(experts)  # fit on all demos, as for a policy's rollouts
    for i in range(4):
        others = [e for j, e in enumerate(experts) if j != i]
        assert floor[i] == pytest.approx(d_dtw(experts[i], others, normalizer=norm), rel=1e-12)
        assert floor[i] > 0.0
    # with a duplicate demo the floor of both copies is 0
    dup = expert_floor([experts[0], experts[0], experts[1]])
    assert dup[0] == 0.0 and dup[1] == 0.0 and dup[2] > 0.0


def test_metric_input_errors():
    experts = demos()
    with pytest.raises(InvalidActionError, match="at least 2 demos"):
        expert_floor(experts[:1])
    with pytest.raises(InvalidActionError, match="wrap it in a list"):
        d_dtw(experts[0], experts[1])
    with pytest.raises(InvalidActionError, match="different state dimensions"):
        d_dtw(experts[0], [experts[1], experts[2][:, :3]])
    with pytest.raises(InvalidActionError, match="selected entries"):
        d_dtw(experts[0][:, :3], experts)
    with pytest.raises(InvalidActionError, match="finite"):
        d_dtw(np.full((3, 4), np.nan), experts)
