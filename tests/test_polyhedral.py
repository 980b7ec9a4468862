"""The user's own constraints: batched exact projection onto ``G(s) a <= h(s)`` and the box
(numba and torch), state-dependent G/h, empty sets, ``Constraint.from_projection``."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.optimize import nnls

from acgym.constraints import CallableConstraint, Constraint, Polyhedral
from acgym.constraints import _polyhedral_kernels as K
from acgym.constraints import polyhedral as poly_module
from acgym.constraints._polyhedral_torch import project_torch
from acgym.errors import InfeasibleConstraintError, InvalidConstraintError


def _instances(rng, N, m, n, min_slack=0.0, zero_slack=0.2):
    """``G (N, m, n)``, ``h (N, m)`` with a point ``a0`` strictly inside the box feasible for
    every row, some rows tight at ``a0`` (``zero_slack`` of them), and ``y (N, n)`` mostly
    far outside."""
    G = rng.normal(size=(N, m, n))
    a0 = rng.uniform(-0.8, 0.8, size=(N, n))
    slack = min_slack + rng.exponential(0.3, size=(N, m)) * (rng.random((N, m)) >= zero_slack)
    h = np.einsum("kmn,kn->km", G, a0) + slack
    y = rng.normal(0.0, 3.0, size=(N, n))
    return G, h, y, a0


def _table(G, h):
    """A state-dependent ``Polyhedral`` reading row ``i`` of ``G``/``h`` at ``obs = [i]``."""
    def G_fn(obs):  # (N, 1) -> (N, m, n)
        return G[np.asarray(obs)[:, 0].astype(int)]

    def h_fn(obs):
        return h[np.asarray(obs)[:, 0].astype(int)]

    return Polyhedral(G.shape[2], G_fn, h_fn, obs_dim=1, batched=True)


def _stacked(G, h):
    """Rows of ``G a <= h`` and the box, ``(N, m + 2n, n)`` and ``(N, m + 2n)``."""
    N, _, n = G.shape
    eye = np.broadcast_to(np.eye(n), (N, n, n))
    return np.concatenate([G, eye, -eye], 1), np.concatenate([h, np.ones((N, 2 * n))], 1)


def _kkt_residual(y, x, G, h, active_tol=1e-9):
    """Largest residual of ``y - x = sum_j lam_j n_j`` over ``lam >= 0`` on the active rows
    (non-negative least squares), rows scaled to unit normals: 0 exactly at the projection."""
    out = 0.0
    Gs, hs = _stacked(G, h)
    for yi, xi, Gi, hi in zip(y, x, Gs, hs):
        norms = np.linalg.norm(Gi, axis=1)
        keep = norms > 0
        Gi, hi = Gi[keep] / norms[keep, None], hi[keep] / norms[keep]
        active = Gi @ xi - hi > -active_tol
        if not active.any():
            out = max(out, np.abs(yi - xi).max())
            continue
        _, res = nnls(Gi[active].T, yi - xi)
        out = max(out, res)
    return out


# ------------------------------------------------------------------ exactness
@pytest.mark.parametrize("n, m, N", [(2, 3, 300), (6, 12, 300), (10, 40, 150), (30, 100, 40)])
def test_matches_reference_qp_on_random_state_dependent_sets(n, m, N):
    rng = np.random.default_rng(n * 1000 + m)
    G, h, y, _ = _instances(rng, N, m, n, min_slack=0.01)  # a QP-friendly (non-degenerate) set
    c = _table(G, h)
    obs = np.arange(N, dtype=float)[:, None]
    fast = c.project(obs, y)
    x, status = K.project_numba(y, G, h)
    assert (status == K.OK).all()  # the batched method itself, no fallback
    np.testing.assert_array_equal(fast, x)
    assert c.violation(obs, fast).max() <= 1e-9
    ref = c.project(obs, y, method="qp")
    d_fast = np.linalg.norm(fast - y, axis=1)
    d_ref = np.linalg.norm(ref - y, axis=1)
    assert np.abs(d_fast - d_ref).max() <= 1e-6
    np.testing.assert_allclose(fast, ref, atol=1e-5)
    assert _kkt_residual(y, fast, G, h) <= 1e-8


def test_feasible_actions_come_back_unchanged():
    rng = np.random.default_rng(1)
    G, h, y, a0 = _instances(rng, 400, 8, 4, min_slack=0.05)
    c = _table(G, h)
    obs = np.arange(400, dtype=float)[:, None]
    inside = a0 + rng.normal(0, 0.01, size=a0.shape)  # near a point with slack >= 0.05
    boundary = c.project(obs, y)  # on the boundary, most exactly feasible in floating point
    for actions in (inside, boundary):
        feasible = c.is_feasible(obs, actions, atol=0.0)
        assert feasible.sum() > 50
        again = c.project(obs, actions)
        np.testing.assert_array_equal(again[feasible], actions[feasible])
    np.testing.assert_allclose(again, boundary, atol=1e-12)  # the rest: a rounding away


@st.composite
def _problem(draw):
    n = draw(st.integers(1, 6))
    m = draw(st.integers(1, 8))
    # a grid: exactly parallel and opposite rows occur, nearly parallel ones (whose huge
    # multipliers no float64 QP certifies) do not; test_nearly_parallel_rows has those
    entries = st.integers(-20, 20).map(lambda i: i / 4)
    G = draw(arrays(np.float64, (m, n), elements=entries))
    a0 = draw(arrays(np.float64, n, elements=st.floats(-1, 1)))
    slack = draw(arrays(np.float64, m, elements=st.sampled_from([0.0, 0.0, 1e-3, 0.1, 1.0])))
    h = G @ a0 + slack
    points = arrays(np.float64, n, elements=st.floats(-10, 10, allow_subnormal=False))
    return G, h, draw(points), draw(points)


@settings(max_examples=300, deadline=None)
@given(_problem())
def test_projection_properties(problem):
    """Feasible, idempotent, non-expansive, KKT-optimal, and no farther than any feasible
    competitor; tight rows at ``a0`` (degenerate vertices) included."""
    G, h, y, z = problem
    x, status = K.project_numba(np.stack([y, z]), G[None], h[None])
    assert (status == K.OK).all()
    py, pz = x
    c = Polyhedral(len(y), G, h)
    assert c.violation(None, x).max() <= 1e-9
    np.testing.assert_allclose(c.project(None, py), py, atol=1e-12)  # idempotent
    assert np.linalg.norm(py - pz) <= np.linalg.norm(y - z) + 1e-9  # non-expansive
    other = c.project(None, 0.5 * (py + pz))
    assert np.linalg.norm(py - y) <= np.linalg.norm(other - y) + 1e-9
    assert _kkt_residual(np.stack([y, z]), x, G[None].repeat(2, 0), h[None].repeat(2, 0)) \
        <= 1e-8


def test_duplicate_and_opposite_rows():
    """Linearly dependent active normals: a repeated row with a tighter bound, and a pair of
    opposite rows that pins ``a_0 + a_1`` to a value (a hyperplane)."""
    G = np.array([[1.0, 1.0], [1.0, 1.0], [-1.0, -1.0], [2.0, 2.0]])
    h = np.array([0.5, 0.3, -0.3, 0.6])
    c = Polyhedral(2, G, h)
    y = np.array([[2.0, 2.0], [-3.0, 0.0], [0.9, -5.0], [0.15, 0.15]])
    x = c.project(None, y)
    np.testing.assert_allclose(x.sum(1), 0.3, atol=1e-12)
    np.testing.assert_allclose(x, c.project(None, y, method="qp"), atol=1e-6)


def test_nearly_parallel_rows():
    """Rows at an angle of 1e-9 (multipliers near 1e9, where the reference QP gives up): the
    rows the method certifies are exact, the few it cannot are flagged, never answered wrong."""
    G = np.array([[1e-9, -1.0], [0.0, 1.0]])  # 1e-9 a_0 <= a_1 <= 0, so a_0 <= 0
    y = np.random.default_rng(6).uniform(-5, 5, size=(2000, 2))
    x, status = K.project_numba(y, G[None], np.zeros((1, 2)))
    ok = status == K.OK
    assert ok.mean() > 0.8 and set(status[~ok]) <= {K.FAILED}
    x0 = np.clip(np.minimum(y[:, 0], 0), -1, 1)
    expected = np.stack([x0, np.clip(y[:, 1], 1e-9 * x0, 0)], 1)
    np.testing.assert_allclose(x[ok], expected[ok], atol=1e-6)  # conditioned like 1e9


# ------------------------------------------------------------------ torch
@pytest.mark.parametrize("n, m, N, shared", [(6, 12, 500, False), (6, 12, 500, True),
                                             (3, 2, 200, False), (16, 40, 16, False)])
def test_torch_solver_equals_numba(n, m, N, shared):
    rng = np.random.default_rng(n + m)
    G, h, y, _ = _instances(rng, N, m, n)
    if shared:
        G, h = G[:1], h[:1]
    x, status = K.project_numba(y, G, h)
    xt, status_t = project_torch(torch.as_tensor(y), torch.as_tensor(G), torch.as_tensor(h))
    assert xt.dtype == torch.float64
    np.testing.assert_array_equal(status_t.numpy(), status)
    assert (status == K.OK).all()
    np.testing.assert_allclose(xt.numpy(), x, atol=1e-10)


def test_planner_shapes_on_torch(monkeypatch):
    """``(P, H, act_dim)`` plans at ``(P, H, obs_dim)`` states, float32 and float64, through
    the numba path (CPU tensors) and the lock-step torch path (what other devices run)."""
    rng = np.random.default_rng(2)
    P, H, n, obs_dim = 40, 8, 6, 3
    W = rng.normal(size=(obs_dim, 12 * n)) / 3

    def G(obs):  # torch in, torch out: (N, obs_dim) -> (N, 12, n)
        base = torch.as_tensor(rng_G, dtype=obs.dtype, device=obs.device)
        return base + 0.3 * (obs @ torch.as_tensor(W, dtype=obs.dtype)).reshape(-1, 12, n)

    rng_G = rng.normal(size=(12, n))
    c = Polyhedral(n, G, lambda obs: 0.2 + obs[:, :1].abs().repeat(1, 12), obs_dim=obs_dim,
                   batched=True)
    obs = rng.normal(size=(P, H, obs_dim))
    actions = rng.normal(0, 3, size=(P, H, n))
    ref = c.project(torch.as_tensor(obs), torch.as_tensor(actions)).numpy()
    assert ref.shape == (P, H, n)
    assert c.violation(torch.as_tensor(obs), torch.as_tensor(ref)).max() <= 1e-9
    for lockstep in (False, True):
        if lockstep:
            monkeypatch.setattr(poly_module, "_use_numba", lambda a: False)
        for dtype, atol in ((torch.float64, 1e-10), (torch.float32, 1e-5)):
            t_obs = torch.as_tensor(obs, dtype=dtype)
            out = c.project(t_obs, torch.as_tensor(actions, dtype=dtype), validate=False)
            assert isinstance(out, torch.Tensor) and out.dtype == dtype
            assert out.shape == (P, H, n)
            np.testing.assert_allclose(out.double().numpy(), ref, atol=atol)
            feas = c.is_feasible(t_obs, out, atol=10 * atol)
            assert feas.shape == (P, H) and bool(feas.all())


# ------------------------------------------------------------------ state-dependent G, h
def test_per_row_and_batched_callables_agree_and_constants_broadcast():
    rng = np.random.default_rng(3)
    G0, V = rng.normal(size=(5, 3)), rng.normal(size=(2, 5))

    def G_row(s):  # (2,) -> (5, 3)
        return G0 * (1.0 + 0.2 * np.tanh(s[0]))

    def G_batch(obs):  # (N, 2) -> (N, 5, 3)
        return G0 * (1.0 + 0.2 * np.tanh(obs[:, :1, None]))

    h0 = 0.3 + np.abs(V).sum(0)
    per_row = Polyhedral(3, G_row, lambda s: h0 + s @ V, obs_dim=2)
    batched = Polyhedral(3, G_batch, lambda obs: h0 + obs @ V, obs_dim=2, batched=True)
    obs = rng.uniform(-1, 1, size=(50, 2))
    y = rng.normal(0, 2, size=(50, 3))
    np.testing.assert_allclose(per_row.project(obs, y), batched.project(obs, y), atol=1e-12)
    # constant G with a state-dependent h: G is a view of the stored matrix, never tiled
    mixed = Polyhedral(3, G0, lambda obs: h0 + obs @ V, obs_dim=2, batched=True)
    Gm, hm = mixed.matrices(obs)
    assert Gm.shape == (1, 5, 3) and np.shares_memory(Gm, mixed._G) and hm.shape == (50, 5)
    Gt, ht = mixed.matrices(obs, like=torch.zeros(1))  # the tensor is made once, then kept
    assert Gt.shape == (1, 5, 3) and Gt is mixed.matrices(obs, like=torch.zeros(1))[0]
    assert isinstance(ht, torch.Tensor) and ht.dtype == torch.float64
    np.testing.assert_allclose(mixed.project(obs, y), mixed.project(obs, y, method="qp"),
                               atol=1e-6)


def test_empty_set_at_a_state_names_it():
    """``-s_0 <= a_0 <= s_0``: empty where ``s_0 < 0``."""
    c = Polyhedral(2, G=[[1.0, 0.0], [-1.0, 0.0]], h=lambda obs: np.repeat(obs[:, :1], 2, 1),
                   obs_dim=2, batched=True)
    obs = np.full((6, 2), 0.5)
    obs[3] = [-0.25, 7.0]
    with pytest.raises(InfeasibleConstraintError, match=r"row 3 of 6 \(obs = \[-0.25  7\.  \]\)"):
        c.project(obs, np.ones((6, 2)))
    plans = np.broadcast_to(obs, (2, 6, 2)).copy()
    with pytest.raises(InfeasibleConstraintError, match=r"index \(0, 3\).*2 of the 12"):
        c.project(plans, np.zeros((2, 6, 2)))
    # the certificate comes from the solver itself, not from a failed solve
    G, h = c.matrices(obs)
    _, status = K.project_numba(np.ones((6, 2)), G, h)
    assert status.tolist() == [K.OK] * 3 + [K.INFEASIBLE] + [K.OK] * 2
    _, status_t = project_torch(torch.ones(6, 2, dtype=torch.float64), torch.as_tensor(G),
                                torch.as_tensor(h))
    assert status_t.tolist() == status.tolist()
    # feasible inside G a <= h but not inside the box: a_0 >= 2
    box = Polyhedral(2, G=[[-1.0, 0.0]], h=lambda obs: obs[:, :1] - 2.5, obs_dim=1,
                     batched=True)
    with pytest.raises(InfeasibleConstraintError, match="row 1 of 2"):
        box.project(np.array([[3.0], [0.5]]), np.zeros((2, 2)))


def test_uncertified_rows_fall_back_to_the_qp(monkeypatch):
    rng = np.random.default_rng(4)
    G, h, y, _ = _instances(rng, 30, 6, 4, min_slack=0.01)
    c = _table(G, h)
    obs = np.arange(30, dtype=float)[:, None]
    exact = c.project(obs, y)
    monkeypatch.setattr(K, "default_max_iter", lambda m, n: 1)  # almost no row finishes
    assert (K.project_numba(y, G, h)[1] == K.FAILED).sum() > 20
    np.testing.assert_allclose(c.project(obs, y), exact, atol=1e-6)


# ------------------------------------------------------------------ bad inputs
@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: Polyhedral(2, [[1.0, 1.0, 1.0]], [1.0]), r"shape \(m, 2\).*\(1, 3\)"),
        (lambda: Polyhedral(2, [[1.0, 1.0]], [1.0, 2.0]), "1 rows but h has 2"),
        (lambda: Polyhedral(2, [[np.nan, 1.0]], [1.0]), r"G\[0, 0\] = nan"),
        (lambda: Polyhedral(2, [[1.0, 1.0]], [np.inf]), r"h\[0\] = inf"),
        (lambda: Polyhedral(2, [[1.0, 1.0]], [[1.0]]), r"h must have shape \(m,\)"),
        (lambda: Polyhedral(2, "rows", [1.0]), "array of numbers"),
        (lambda: Polyhedral(2, lambda s: s, [1.0]), "pass obs_dim"),
        (lambda: Polyhedral(2, lambda s: s, [1.0], obs_dim=2, batched="yes"), "True or False"),
    ],
)
def test_bad_parameters_raise(make, match):
    with pytest.raises(InvalidConstraintError, match=match):
        make()


@pytest.mark.parametrize(
    "G, h, batched, match",
    [
        (lambda obs: np.ones((2, 2)), lambda obs: np.ones((len(obs), 2)), True,
         r"batched G\(obs\) must return shape \(4, m, 2\).*got \(2, 2\)"),
        (lambda obs: np.ones((len(obs), 2, 2)), lambda obs: np.ones(len(obs)), True,
         r"batched h\(obs\) must return shape \(4, m\)"),
        (lambda obs: np.ones((len(obs), 3, 2)), lambda obs: np.ones((len(obs), 2)), True,
         "3 rows but h"),
        (lambda obs: np.full((len(obs), 1, 2), np.nan), lambda obs: np.ones((len(obs), 1)),
         True, r"NaN or inf entry at observation row 0"),
        (lambda s: np.ones((1 + int(s[0] > 0), 2)), lambda s: np.ones(1 + int(s[0] > 0)), False,
         r"same m for every observation, got \(2, 2\) at observation row 2"),
    ],
)
def test_bad_callable_outputs_raise(G, h, batched, match):
    c = Polyhedral(2, G, h, obs_dim=1, batched=batched)
    obs = np.array([[-1.0], [-1.0], [1.0], [1.0]])
    with pytest.raises(InvalidConstraintError, match=match):
        c.project(obs, np.zeros((4, 2)))


def test_equality_of_state_dependent_constraints():
    def G(s):
        return np.ones((1, 2))

    a = Polyhedral(2, G, [1.0], obs_dim=1)
    assert a == Polyhedral(2, G, [1.0], obs_dim=1)
    assert a != Polyhedral(2, lambda s: np.ones((1, 2)), [1.0], obs_dim=1)
    assert a.to_dict()["G"] == "<callable>"


# ------------------------------------------------------------------ from_projection
def test_from_projection_uses_the_callables():
    rng = np.random.default_rng(5)

    def project(obs, a):  # the disc ||a|| <= 0.5
        norm = np.linalg.norm(a, axis=-1, keepdims=True)
        return a * np.minimum(1.0, 0.5 / np.maximum(norm, 1e-300))

    def feasible(obs, a):
        return np.linalg.norm(a, axis=-1) <= 0.5 + 1e-12

    c = Constraint.from_projection(project, feasible, act_dim=3, name="disc")
    assert isinstance(c, CallableConstraint) and c.name == "disc" and not c.needs_obs
    y = rng.normal(0, 2, size=(4, 5, 3))
    out = c.project(None, y)
    np.testing.assert_array_equal(out, project(None, y.reshape(-1, 3)).reshape(y.shape))
    assert c.is_feasible(None, out).all() and not c.is_feasible(None, y).any()
    np.testing.assert_allclose(c.violation(None, y), np.linalg.norm(y, axis=-1) - 0.5)
    assert c.to_dict() == {"type": "disc", "act_dim": 3, "obs_dim": None,
                           "project_fn": "<callable>"}
    with pytest.raises(InvalidConstraintError, match="no reference QP"):
        c.project(None, y, method="qp")


def test_from_projection_state_dependent_and_torch():
    """A disc whose radius is the observation's first entry, on torch tensors."""
    def project(obs, a):
        norm = a.norm(dim=-1, keepdim=True)
        return a * torch.clamp(obs[:, :1] / norm.clamp_min(1e-30), max=1.0)

    def feasible(obs, a):
        return a.norm(dim=-1) <= obs[:, 0] + 1e-12

    c = Constraint.from_projection(project, feasible, act_dim=2, obs_dim=2,
                                   violation_fn=lambda obs, a: a.norm(dim=-1) - obs[:, 0])
    obs = torch.tensor([[0.5, 0.0], [0.2, 9.0]])
    a = torch.tensor([[3.0, 4.0], [0.1, 0.0]])
    out = c.project(obs, a)
    torch.testing.assert_close(out, torch.tensor([[0.3, 0.4], [0.1, 0.0]]))
    assert c.is_feasible(obs, out).tolist() == [True, True]
    torch.testing.assert_close(c.violation(obs, a), torch.tensor([4.5, 0.0]))
    # the planner's row path asks the user's is_feasible_fn, not a distance to the projection
    params = c.gather(obs)
    assert torch.equal(params, obs)
    assert c.feasible_rows(params, a).tolist() == [False, True]
    assert c.feasible_rows(params, out).tolist() == [True, True]
    torch.testing.assert_close(c.project_rows(params, a), out)
    with pytest.raises(InvalidConstraintError, match="pass the observation|obs_dim"):
        Constraint.from_projection(project, feasible, act_dim=2, obs_dim=0)


def test_from_projection_checks_what_the_callables_return():
    c = Constraint.from_projection(lambda obs, a: a[:, :1], lambda obs, a: np.ones(len(a)),
                                   act_dim=2, name="broken")
    with pytest.raises(InvalidConstraintError, match=r"project_fn must return shape \(3, 2\)"):
        c.project(None, np.zeros((3, 2)))
    with pytest.raises(InvalidConstraintError, match="must be a callable"):
        Constraint.from_projection(None, lambda obs, a: a, act_dim=2)
