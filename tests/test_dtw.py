"""Tests of acgym.dtw: exact DTW, paths, windows, batched kernels and DTWIL's progression."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from acgym.dtw import batched_dtw, dtw, dtw_path, progression
from acgym.errors import InvalidActionError

# ---------------------------------------------------------------------------------------------
# references written directly from the paper's definitions, independent of the kernels


def ref_dtw(a: np.ndarray, b: np.ndarray, window: int | None = None) -> float:
    """The paper's recursion, cell by cell in Python (optionally restricted to a band)."""
    n, m = len(a), len(b)
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            if window is not None:
                r, c = i - 1, j - 1
                if not (r - max(0, n - m) - window <= c <= r + max(0, m - n) + window):
                    continue
            cost = float(np.sqrt(np.sum((a[i - 1] - b[j - 1]) ** 2)))
            D[i, j] = cost + min(D[i - 1, j - 1], D[i - 1, j], D[i, j - 1])
    return float(D[n, m])


def all_paths(n: int, m: int):
    """Every warping path from (0, 0) to (n-1, m-1) with moves right, down, diagonal."""

    def rec(i, j):
        if (i, j) == (n - 1, m - 1):
            yield [(i, j)]
            return
        for di, dj in ((1, 0), (0, 1), (1, 1)):
            if i + di < n and j + dj < m:
                for rest in rec(i + di, j + dj):
                    yield [(i, j), *rest]

    yield from rec(0, 0)


def path_cost(a, b, path) -> float:
    return float(sum(np.linalg.norm(a[i] - b[j]) for i, j in path))


def path_advance(path: np.ndarray, row: int) -> int:
    return int(max(j for i, j in path if i == row))


def sequences(max_len: int = 9, max_d: int = 4):
    """Pairs of random sequences with unequal (or equal) lengths and a shared d."""

    @st.composite
    def pair(draw):
        n = draw(st.integers(1, max_len))
        m = draw(st.integers(1, max_len))
        d = draw(st.integers(1, max_d))
        seed = draw(st.integers(0, 2**32 - 1))
        rng = np.random.default_rng(seed)
        scale = draw(st.sampled_from([1e-3, 1.0, 1e3]))
        return rng.normal(size=(n, d)) * scale, rng.normal(size=(m, d)) * scale

    return pair()


def close(x: float, y: float, tol: float = 1e-9) -> bool:
    return abs(x - y) <= tol * max(1.0, abs(y))


# ---------------------------------------------------------------------------------------------
# dtw


def test_known_value():
    a = np.array([[0.0], [1.0], [2.0]])
    b = np.array([[0.0], [2.0]])
    # path (0,0) (1,0) (2,1): 0 + 1 + 0; the diagonal-first path (0,0) (1,1) (2,1) also costs 1
    assert dtw(a, b) == 1.0
    assert dtw(np.array([[0.0, 0.0]]), np.array([[3.0, 4.0]])) == 5.0  # Euclidean, not squared


@settings(max_examples=150, deadline=None)
@given(sequences())
def test_dtw_matches_reference_recursion(pair):
    a, b = pair
    assert close(dtw(a, b), ref_dtw(a, b))


@pytest.mark.parametrize("n,m", [(1, 1), (1, 4), (4, 1), (3, 4), (4, 4), (5, 3)])
def test_dtw_is_min_over_all_alignments(n, m):
    """The recursion equals the definition: the minimum over all warping paths."""
    rng = np.random.default_rng(n * 10 + m)
    a, b = rng.normal(size=(n, 2)), rng.normal(size=(m, 2))
    best = min(path_cost(a, b, p) for p in all_paths(n, m))
    assert close(dtw(a, b), best)


def test_dtw_long_unequal_against_reference():
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(37, 5)), rng.normal(size=(23, 5))
    assert close(dtw(a, b), ref_dtw(a, b))


def test_dtw_symmetric_and_zero_on_itself():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(20, 3)), rng.normal(size=(13, 3))
    assert dtw(a, b) == dtw(b, a)
    assert dtw(a, a) == 0.0
    # repeating states is free under DTW
    assert dtw(a, np.repeat(a, 3, axis=0)) == 0.0


def test_dtw_accepts_lists_tensors_and_float32():
    a = [[0.0, 1.0], [2.0, 3.0]]
    b = np.array([[0.0, 1.0]], dtype=np.float32)
    expected = ref_dtw(np.array(a), b.astype(np.float64))
    assert close(dtw(a, b), expected)
    assert close(dtw(torch.tensor(a), torch.tensor(b)), expected)


# ---------------------------------------------------------------------------------------------
# dtw_path


@settings(max_examples=100, deadline=None)
@given(sequences())
def test_path_is_valid_and_optimal(pair):
    a, b = pair
    n, m = len(a), len(b)
    cost, path = dtw_path(a, b)
    assert path.dtype == np.int64 and path.ndim == 2 and path.shape[1] == 2
    assert tuple(path[0]) == (0, 0)
    assert tuple(path[-1]) == (n - 1, m - 1)
    steps = {tuple(s) for s in np.diff(path, axis=0)}
    assert steps <= {(1, 0), (0, 1), (1, 1)}
    assert max(n, m) <= len(path) <= n + m - 1
    assert close(cost, path_cost(a, b, path))
    assert close(cost, dtw(a, b))


# ---------------------------------------------------------------------------------------------
# Sakoe-Chiba window


@settings(max_examples=80, deadline=None)
@given(sequences(max_len=10), st.integers(0, 4))
def test_window_matches_banded_reference(pair, window):
    a, b = pair
    got = dtw(a, b, window=window)
    assert close(got, ref_dtw(a, b, window=window))
    assert got >= dtw(a, b) - 1e-12
    cost, path = dtw_path(a, b, window=window)
    assert close(cost, got)
    n, m = len(a), len(b)
    for i, j in path:  # the path stays inside the band
        assert i - max(0, n - m) - window <= j <= i + max(0, m - n) + window


@pytest.mark.parametrize("n,m", [(30, 30), (40, 25), (25, 40), (1, 9)])
def test_unbounded_window_is_exact(n, m):
    rng = np.random.default_rng(n + m)
    a, b = rng.normal(size=(n, 3)), rng.normal(size=(m, 3))
    exact = dtw(a, b)
    assert dtw(a, b, window=None) == exact
    assert dtw(a, b, window=max(n, m)) == exact
    assert dtw(a, b, window=max(n, m) - 1) == exact  # band already covers the matrix
    assert dtw(a, b, window=2) >= exact


def test_window_zero_equal_lengths_is_lockstep():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(12, 4)), rng.normal(size=(12, 4))
    lockstep = float(np.linalg.norm(a - b, axis=1).sum())
    assert close(dtw(a, b, window=0), lockstep)


# ---------------------------------------------------------------------------------------------
# batched_dtw: numba and torch


def planning_case(P=37, n=7, m=6, d=3, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(P, n, d)), rng.normal(size=(m, d))


def test_batched_numba_matches_pairwise():
    cands, ref = planning_case(P=70)  # more than two blocks, last one partial
    cost = batched_dtw(cands, ref)
    assert cost.shape == (70,) and cost.dtype == np.float64
    expected = np.array([dtw(c, ref) for c in cands])
    np.testing.assert_array_equal(cost, expected)  # same arithmetic, bit-identical
    np.testing.assert_array_equal(batched_dtw(cands, ref, parallel=True), expected)


@pytest.mark.parametrize("P,n,m", [(1, 1, 1), (3, 1, 5), (3, 5, 1), (5, 2, 2), (33, 31, 30)])
def test_batched_shapes_edge_cases(P, n, m):
    cands, ref = planning_case(P, n, m)
    expected = np.array([ref_dtw(c, ref) for c in cands])
    np.testing.assert_allclose(batched_dtw(cands, ref), expected, rtol=1e-9, atol=1e-9)
    torch_cost = batched_dtw(torch.tensor(cands), torch.tensor(ref))
    np.testing.assert_allclose(torch_cost.numpy(), expected, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("first", [0, 1, 4])
def test_torch_equals_numba(first):
    cands, ref = planning_case(P=120, n=9, m=8, d=5, seed=first)
    cost_n, adv_n = batched_dtw(cands, ref, return_progression=True, first=first)
    cost_t, adv_t = batched_dtw(
        torch.tensor(cands), torch.tensor(ref), return_progression=True, first=first
    )
    assert isinstance(cost_t, torch.Tensor) and cost_t.dtype == torch.float64
    assert adv_t.dtype == torch.int64 and adv_t.shape == (120,)
    np.testing.assert_allclose(cost_t.numpy(), cost_n, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(adv_t.numpy(), adv_n)
    # forcing a backend on the other input type gives the same numbers
    np.testing.assert_allclose(
        batched_dtw(cands, ref, backend="torch").numpy(), cost_n, rtol=1e-9, atol=1e-9
    )
    np.testing.assert_array_equal(batched_dtw(torch.tensor(cands), ref, backend="numba"), cost_n)


def test_torch_float32():
    cands, ref = planning_case(P=50)
    cost = batched_dtw(torch.tensor(cands, dtype=torch.float32), torch.tensor(ref))
    assert cost.dtype == torch.float32
    np.testing.assert_allclose(cost.numpy(), batched_dtw(cands, ref), rtol=1e-5)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_torch_cuda_equals_numba():
    cands, ref = planning_case(P=400, n=31, m=30, d=17)
    cost_n, adv_n = batched_dtw(cands, ref, return_progression=True)
    cost_t, adv_t = batched_dtw(
        torch.tensor(cands, device="cuda"),
        torch.tensor(ref, device="cuda"),
        return_progression=True,
    )
    assert cost_t.device.type == "cuda" and adv_t.device.type == "cuda"
    np.testing.assert_allclose(cost_t.cpu().numpy(), cost_n, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(adv_t.cpu().numpy(), adv_n)


# ---------------------------------------------------------------------------------------------
# progression


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 8),
    st.integers(2, 8),
    st.integers(1, 3),
    st.integers(0, 2**32 - 1),
    st.data(),
)
def test_progression_is_read_off_the_path_without_the_final_state(n, m, d, seed, data):
    first = data.draw(st.integers(0, n - 1))
    rng = np.random.default_rng(seed)
    cands, seg = rng.normal(size=(6, n, d)), rng.normal(size=(m, d))
    cost, adv = batched_dtw(cands, seg, return_progression=True, first=first)
    expected = [path_advance(dtw_path(c, seg[:-1])[1], first) for c in cands]
    np.testing.assert_array_equal(adv, expected)
    np.testing.assert_array_equal(progression(cands, seg, first=first), expected)
    # the cost in the same call is still against the full segment
    np.testing.assert_array_equal(cost, batched_dtw(cands, seg))


@pytest.mark.parametrize("first", [0, 1, 2])
def test_progression_ties_follow_the_documented_order(first):
    """States in {0, 1}: every distance is 0 or 1, so exactly tied paths abound. All three
    implementations (backtracking in dtw_path, the numba kernel, the torch wavefront) must pick
    the same path by the order diagonal, up, left."""
    rng = np.random.default_rng(first)
    cands = rng.integers(0, 2, size=(200, 6, 1)).astype(float)
    seg = rng.integers(0, 2, size=(6, 1)).astype(float)
    expected = [path_advance(dtw_path(c, seg[:-1])[1], first) for c in cands]
    np.testing.assert_array_equal(progression(cands, seg, first=first), expected)
    t = progression(torch.tensor(cands), torch.tensor(seg), first=first)
    np.testing.assert_array_equal(t.numpy(), expected)


def ref_tie_path(a: np.ndarray, b: np.ndarray) -> tuple[list[list[int]], int]:
    """Backtracking on the Python recursion's table, preferring diagonal, then up, then left.

    Returns the path and the number of steps at which two or three moves tied."""
    n, m = len(a), len(b)
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            cost = float(np.linalg.norm(a[i - 1] - b[j - 1]))
            D[i, j] = cost + min(D[i - 1, j - 1], D[i - 1, j], D[i, j - 1])
    i, j, path, ties = n, m, [[n - 1, m - 1]], 0
    while (i, j) != (1, 1):
        options = [(D[i - 1, j - 1], -1, -1), (D[i - 1, j], -1, 0), (D[i, j - 1], 0, -1)]
        best = min(v for v, _, _ in options)
        ties += sum(v == best for v, _, _ in options) > 1
        _, di, dj = next(o for o in options if o[0] == best)  # first minimal in that order
        i, j = i + di, j + dj
        path.append([i - 1, j - 1])
    return path[::-1], ties


def test_path_tie_order_matches_reference_backtracking():
    rng = np.random.default_rng(11)
    tied_steps = 0
    for _ in range(300):
        a = rng.integers(0, 2, size=(rng.integers(1, 7), 1)).astype(float)
        b = rng.integers(0, 2, size=(rng.integers(1, 7), 1)).astype(float)
        expected, ties = ref_tie_path(a, b)
        assert dtw_path(a, b)[1].tolist() == expected
        tied_steps += ties
    assert tied_steps > 100  # the sample really exercises ties


def expert_line(m: int) -> np.ndarray:
    """Expert segment s_e[t_pg:t_pg+m] moving one unit per step: states 0, 1, ..., m-1."""
    return np.arange(float(m))[:, None]


@pytest.mark.parametrize("first", [0, 1])
def test_figure_lagging_state_does_not_advance(first):
    """Paper figure (a): the first planned state stays closest to s^e_0, t_pg is unchanged."""
    steps = 0.3 * np.arange(1 - first, 6)  # slower than the expert; s_0 = 0 when first = 1
    assert progression(steps[None, :, None], expert_line(6), first=first).tolist() == [0]


@pytest.mark.parametrize("first", [0, 1])
def test_figure_state_reaching_next_expert_state_advances(first):
    """Paper figure (b): the first planned state reaches s^e_1, t_pg becomes t_pg + 1."""
    steps = np.arange(1.0 - first, 6)  # the expert's pace
    assert progression(steps[None, :, None], expert_line(6), first=first).tolist() == [1]


def test_advance_counts_every_expert_state_passed():
    fast = 2.0 * np.arange(1, 6)  # two expert states per step
    assert progression(fast[None, :, None], expert_line(6)).tolist() == [2]


def test_final_expert_state_is_excluded():
    """Appendix "Excluding the Final Expert State": with equal lengths the full segment is
    matched 1-to-1 and would advance a first planned state (0.4) that is closer to s^e_0;
    without the final state the path matches it with s^e_0 (2-to-1 at the start)."""
    cand = np.array([0.0, 0.4, 1.5, 2.5, 3.5])[:, None]  # s_0 .. s_4, first planned is s_1
    seg = expert_line(5)
    _, full_path = dtw_path(cand, seg)
    assert path_advance(full_path, 1) == 1  # what the unmodified path would say
    assert progression(cand[None], seg, first=1).tolist() == [0]


def test_batch_mixes_cases_and_single_state_segment():
    seg = expert_line(6)
    cands = np.stack([0.3 * np.arange(1, 6), np.arange(1.0, 6), 2.0 * np.arange(1, 6)])[..., None]
    assert progression(cands, seg).tolist() == [0, 1, 2]
    t = progression(torch.tensor(cands), torch.tensor(seg))
    assert t.tolist() == [0, 1, 2]
    # a one-state segment (end of the demo) has nothing to advance to
    assert progression(cands, seg[:1]).tolist() == [0, 0, 0]
    assert progression(torch.tensor(cands), torch.tensor(seg[:1])).tolist() == [0, 0, 0]


# ---------------------------------------------------------------------------------------------
# validation


@pytest.mark.parametrize(
    "a,b,match",
    [
        (np.zeros(3), np.zeros((3, 1)), r"shape \(n, d\), got shape \(3,\)"),
        (np.zeros((3, 2)), np.zeros((3, 3)), "same state dimension d, got 2 and 3"),
        (np.zeros((0, 2)), np.zeros((3, 2)), "empty axis"),
        (np.array([[0.0], [np.nan]]), np.zeros((3, 1)), "finite, got nan at index"),
        (np.zeros((2, 1)), np.array([[np.inf]]), "finite, got inf"),
        (np.zeros((2, 2, 2)), np.zeros((3, 2)), r"shape \(n, d\)"),
    ],
)
def test_bad_inputs_raise(a, b, match):
    with pytest.raises(InvalidActionError, match=match):
        dtw(a, b)
    with pytest.raises(ValueError):  # InvalidActionError is a ValueError
        dtw_path(a, b)


def test_bad_window_first_backend():
    a = np.zeros((3, 2))
    with pytest.raises(InvalidActionError, match="window"):
        dtw(a, a, window=-1)
    with pytest.raises(InvalidActionError, match="window"):
        dtw(a, a, window=2.5)
    cands, ref = planning_case()
    with pytest.raises(InvalidActionError, match="first"):
        progression(cands, ref, first=7)
    with pytest.raises(InvalidActionError, match="first"):
        progression(torch.tensor(cands), torch.tensor(ref), first=-1)
    with pytest.raises(InvalidActionError, match="backend"):
        batched_dtw(cands, ref, backend="cuda")
    with pytest.raises(InvalidActionError, match=r"\(P, n, d\)"):
        batched_dtw(cands[0], ref)
    with pytest.raises(InvalidActionError, match=r"\(P, n, d\)"):
        batched_dtw(torch.tensor(cands[0]), torch.tensor(ref))
    with pytest.raises(InvalidActionError, match="same state dimension"):
        batched_dtw(torch.tensor(cands), torch.tensor(ref[:, :2]))
    bad = cands.copy()
    bad[3, 2, 1] = np.nan
    with pytest.raises(InvalidActionError, match="finite"):
        batched_dtw(bad, ref)
    with pytest.raises(InvalidActionError, match="finite"):
        batched_dtw(torch.tensor(bad), torch.tensor(ref))


def test_all_paths_helper_counts():
    # Delannoy numbers: guards the brute-force helper the other tests rely on
    assert [sum(1 for _ in all_paths(k, k)) for k in (1, 2, 3, 4)] == [1, 3, 13, 63]
    assert all(len(set(p)) == len(p) for p in itertools.islice(all_paths(4, 3), 20))
