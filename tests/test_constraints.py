"""Constraint families: exact fast projection vs the reference QP, feasibility, properties."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from acgym.constraints import Box, L2Groups, MaxPower, Orthoplex, Polyhedral, from_dict
from acgym.errors import InfeasibleConstraintError, InvalidActionError, InvalidConstraintError
from acgym.tasks import TASKS

N_PAIRS = 10_000
OBS_SOURCES = {"ACIL/Maze2d-v0", "ACIL/Hopper-v0", "ACIL/HalfCheetah-v0"}


def _pairs(spec, rollout_obs, n=N_PAIRS, seed=0):
    """Observations from real rollouts and actions mostly far outside the set."""
    rng = np.random.default_rng(seed)
    constraint = spec.make_constraint()
    if constraint.needs_obs:
        obs = rollout_obs(spec.base_id)[:n]
    else:
        obs = None  # the set does not depend on the state (Box, L2 groups)
    act_dim = constraint.act_dim
    actions = rng.normal(0.0, 3.0, size=(n, act_dim))
    actions[: n // 10] = rng.uniform(-1, 1, size=(n // 10, act_dim)) * 0.05  # some feasible
    return constraint, obs, actions


@pytest.mark.parametrize("task_id", sorted(TASKS))
def test_fast_projection_is_feasible_and_matches_reference(task_id, rollout_obs):
    spec = TASKS[task_id]
    constraint, obs, actions = _pairs(spec, rollout_obs)
    fast = constraint.project(obs, actions)
    assert fast.shape == actions.shape
    assert constraint.violation(obs, fast).max() <= 1e-9
    reference = constraint.project(obs, actions, method="qp")
    assert constraint.violation(obs, reference).max() <= 1e-8
    np.testing.assert_allclose(fast, reference, atol=1e-6, rtol=0)
    # the reference optimum is no closer than ours (both are the same minimiser)
    d_fast = np.linalg.norm(fast - actions, axis=1)
    d_ref = np.linalg.norm(reference - actions, axis=1)
    assert (d_fast <= d_ref + 1e-7).all()
    # feasible actions come back unchanged
    feasible = constraint.is_feasible(obs, actions, atol=0.0)
    assert feasible.any() and (~feasible).sum() > N_PAIRS // 2
    np.testing.assert_array_equal(fast[feasible], actions[feasible])


@pytest.mark.parametrize("task_id", sorted(TASKS))
def test_row_hot_path_answers_as_the_checked_api(task_id, rollout_obs):
    """``gather`` + ``feasible_rows`` / ``project_rows`` (the planner's inner loop) give the
    same booleans and the same bits as ``is_feasible(atol=0)`` and ``project``, in float32
    torch as the planner runs them, and a subset of rows re-checked alone answers as in the
    whole batch."""
    spec = TASKS[task_id]
    constraint, obs, actions = _pairs(spec, rollout_obs, n=2000, seed=2)
    t_obs = None if obs is None else torch.as_tensor(obs, dtype=torch.float32)
    t_act = torch.as_tensor(actions, dtype=torch.float32).clamp(-1.0, 1.0)
    t_act[:100] = t_act[:100] * 0.01  # rows well inside the set
    params = constraint.gather(t_obs)
    rows = constraint.feasible_rows(params, t_act)
    checked = constraint.is_feasible(t_obs, t_act, atol=0.0, validate=False)
    assert torch.equal(rows, checked) and bool(rows.any()) and not bool(rows.all())
    subset = torch.arange(0, len(t_act), 7)
    alone = constraint.feasible_rows(None if params is None else params[subset], t_act[subset])
    assert torch.equal(alone, rows[subset])
    assert torch.equal(constraint.project_rows(params, t_act),
                       constraint.project(t_obs, t_act, validate=False))
    nan = t_act.clone()
    nan[0, 0] = float("nan")
    assert not bool(constraint.feasible_rows(params, nan)[0])


def _bits(x):
    """A float32 tensor or array as its int32 bit patterns (so -0.0 and 0.0 differ)."""
    x = torch.as_tensor(x)
    return x.contiguous().view(torch.int32) if x.dtype == torch.float32 else x


def _torch_forms(constraint, params, actions):
    """The check and projection as the vectorised torch forms compute them."""
    inside = actions.abs().amax(-1) <= 1.0
    return (inside & (constraint._excess(params, actions) <= 0.0),
            constraint._project_fast(params, actions))


KERNEL_TASKS = sorted(t for t in TASKS if TASKS[t].make_constraint().float32_rows is not None)


def test_every_state_dependent_non_box_task_has_float32_kernels():
    labels = {TASKS[t].label for t in KERNEL_TASKS}
    assert labels == {"M+O", "H+M", "HC+O", "W+L2"}


@pytest.mark.parametrize("task_id", KERNEL_TASKS)
def test_float32_kernels_give_the_torch_forms_bits(task_id, rollout_obs):
    """The numba row kernels (``Constraint.float32_rows``) answer and project exactly as the
    torch forms do in float32, bit for bit, on real states and on rows inside the set, far
    outside the box, at its corners, at zero, with zero weights and at a tiny scale; and
    ``feasible_rows`` / ``project_rows`` on CPU float32 tensors return those bits."""
    spec = TASKS[task_id]
    constraint = spec.make_constraint()
    n, a_dim = 6000, constraint.act_dim
    gen = torch.Generator().manual_seed(3)
    obs = torch.as_tensor(rollout_obs(spec.base_id)[:n], dtype=torch.float32) \
        if constraint.needs_obs else torch.zeros((n, 1))
    actions = torch.randn((n, a_dim), generator=gen) * 0.6
    actions[:n // 2] = actions[:n // 2].clamp(-1.0, 1.0)
    actions[n // 2: n // 2 + 500] *= 5.0  # far outside the box
    actions[-600:-500] = 0.0
    actions[-500:-400] = torch.sign(actions[-500:-400])  # corners of the box
    actions[-400:-300] *= 1e-4
    actions[-300:-200, 0] = -0.0
    params = constraint.gather(obs) if constraint.needs_obs else None
    if params is not None:
        params = params.clone()
        params[-200:-100, 0] = 0.0  # a coordinate the constraint does not weigh
        params[-100:] *= 1e-3
    feasible, projected = _torch_forms(constraint, params, actions)
    assert 0 < int(feasible.sum()) < n  # both kinds of rows
    kernels = constraint.float32_rows
    w = None if params is None else params.numpy()
    assert np.array_equal(kernels.feasible(w, actions.numpy()), feasible.numpy())
    assert torch.equal(_bits(kernels.project(w, actions.numpy())), _bits(projected))
    assert torch.equal(constraint.feasible_rows(params, actions), feasible)
    assert torch.equal(_bits(constraint.project_rows(params, actions)), _bits(projected))


def test_float32_kernels_serve_only_short_finite_float32_cpu_rows():
    """Anything else (float64, rows longer than 7, NaN, a tensor that needs grad) takes the
    torch forms, and still answers as they do."""
    from acgym.constraints import _float32_rows as F32

    c = Orthoplex(8, tuple(range(8)), 2.0)
    w = torch.rand((50, 8))
    a = torch.rand((50, 8)) * 2 - 1
    assert not F32.use_kernels(w, a)
    assert torch.equal(c.project_rows(w, a), c._project_fast(w, a))
    short = Orthoplex(2, (0, 1), 0.5)
    w2, a2 = w[:, :2].contiguous(), a[:, :2].contiguous()
    assert F32.use_kernels(w2, a2) and F32.use_kernels(None, a2)
    assert not F32.use_kernels(w2.double(), a2.double())
    assert not F32.use_kernels(w2, a2.clone().requires_grad_())
    assert not F32.use_kernels(w2.numpy(), a2)
    nan = a2.clone()
    nan[3, 1] = float("nan")
    assert short.as_float32_rows(w2, nan) is None
    assert not bool(short.feasible_rows(w2, nan)[3])
    assert torch.equal(short.feasible_rows(w2.double(), a2.double()),
                       _torch_forms(short, w2.double(), a2.double())[0])


@pytest.mark.parametrize("task_id", sorted(TASKS))
def test_torch_projection_equals_numpy(task_id, rollout_obs):
    spec = TASKS[task_id]
    constraint, obs, actions = _pairs(spec, rollout_obs, n=2000, seed=1)
    ref = constraint.project(obs, actions)
    t_obs = None if obs is None else torch.as_tensor(obs)
    out = constraint.project(t_obs, torch.as_tensor(actions))
    assert isinstance(out, torch.Tensor)
    np.testing.assert_allclose(out.numpy(), ref, atol=1e-12)
    feas = constraint.is_feasible(t_obs, out)
    assert isinstance(feas, torch.Tensor) and bool(feas.all())
    out32 = constraint.project(None if obs is None else torch.as_tensor(obs, dtype=torch.float32),
                               torch.as_tensor(actions, dtype=torch.float32))
    assert out32.dtype == torch.float32
    np.testing.assert_allclose(out32.numpy(), ref, atol=1e-4)


def test_l2_reference_agrees_with_slsqp():
    from scipy.optimize import minimize

    constraint = L2Groups(6, ((0, 1, 2), (3, 4, 5)), (0.5, 0.05))
    wide = L2Groups(3, ((0, 1, 2),), (2.0,))  # radius > 1: the box clips inside the ball
    rng = np.random.default_rng(3)
    for c in (constraint, wide):
        ys = rng.normal(0, 2, size=(40, c.act_dim))
        fast = c.project(None, ys)
        for y, x in zip(ys, fast):
            cons = [{"type": "ineq", "fun": lambda z, g=g, b=b: b - (z[list(g)] ** 2).sum()}
                    for g, b in zip(c.groups, c.bounds)]
            res = minimize(lambda z, y=y: ((z - y) ** 2).sum(), np.zeros(c.act_dim),
                           method="SLSQP", bounds=[(-1, 1)] * c.act_dim, constraints=cons,
                           options={"ftol": 1e-14, "maxiter": 500})
            assert np.linalg.norm(res.x - x) < 1e-5


def test_box_projection_is_a_clip():
    c = Box(3, [0.5, 2.0, 0.1])
    out = c.project(None, np.array([[3.0, -3.0, 0.05]]))
    np.testing.assert_array_equal(out, [[0.5, -1.0, 0.05]])


def test_max_power_only_shrinks_pushing_coordinates():
    c = MaxPower(3, (0, 1, 2), 1.0)
    obs = np.array([2.0, -3.0, 1.0])
    # coordinate 1 opposes its velocity (w a < 0): it only gets clipped to the box
    a = np.array([1.0, 0.7, 1.0])
    x = c.project(obs, a)
    assert x[1] == pytest.approx(0.7)
    assert np.maximum(obs * x, 0).sum() == pytest.approx(1.0)
    assert x[0] < 1.0 and x[2] < 1.0


def test_broadcast_one_observation_over_many_actions():
    c = Orthoplex(2, (0, 1), 0.5)
    obs = np.array([1.0, 2.0])
    actions = np.random.default_rng(0).normal(size=(5, 7, 2))
    out = c.project(obs, actions)
    assert out.shape == (5, 7, 2)
    assert c.is_feasible(obs, out).shape == (5, 7)
    np.testing.assert_allclose(out[2, 3], c.project(obs, actions[2, 3]))


@settings(max_examples=200, deadline=None)
@given(
    w=arrays(np.float64, 6, elements=st.floats(-20, 20)),
    y=arrays(np.float64, 6, elements=st.floats(-10, 10)),
    z=arrays(np.float64, 6, elements=st.floats(-10, 10)),
    bound=st.floats(0.01, 30),
    family=st.sampled_from(["orthoplex", "max_power", "l2", "box"]),
)
def test_projection_properties(w, y, z, bound, family):
    c = {
        "orthoplex": Orthoplex(6, range(6), bound),
        "max_power": MaxPower(6, range(6), bound),
        "l2": L2Groups(6, ((0, 1, 2), (3, 4, 5)), (bound, bound / 10)),
        "box": Box(6, bound),
    }[family]
    py, pz = c.project(w, y), c.project(w, z)
    assert c.violation(w, py) <= 1e-9
    np.testing.assert_allclose(c.project(w, py), py, atol=1e-12)  # idempotent
    assert np.linalg.norm(py - pz) <= np.linalg.norm(y - z) + 1e-9  # non-expansive
    # optimality against a feasible competitor: the projection is the closest point
    other = c.project(w, 0.5 * (py + pz))
    assert np.linalg.norm(py - y) <= np.linalg.norm(other - y) + 1e-9


def test_ball_box_projection_at_the_rounding_edge_of_a_saturated_group():
    """Found by hypothesis: group bound 3 * (1 - eps) and every entry far outside the unit box,
    so every entry saturates exactly at the last breakpoint (no unsaturated mass left). Both
    fast paths (numba on numpy, vectorised on torch) must return the box corner, as the
    reference does, instead of dividing by zero (numba) or collapsing to 0 (torch)."""
    import torch

    from acgym.constraints.qp import project_qp

    c = L2Groups(6, ((0, 1, 2), (3, 4, 5)), (29.999999999999996, 2.9999999999999996))
    y = np.full((1, 6), 5.25)
    ref = project_qp(c, None, y)
    fast = c.project(None, y)
    fast_torch = c.project(None, torch.as_tensor(y)).numpy()
    np.testing.assert_allclose(fast, ref, atol=1e-6)
    np.testing.assert_allclose(fast_torch, fast, atol=1e-12)
    np.testing.assert_allclose(fast, np.ones((1, 6)), atol=1e-12)
    assert c.violation(None, fast) <= 1e-9


def test_polyhedral_user_constraint_projects_exactly():
    c = Polyhedral(2, G=[[1.0, 1.0]], h=[0.5])
    x = c.project(None, np.array([2.0, 2.0]))
    np.testing.assert_allclose(x, [0.25, 0.25], atol=1e-8)
    assert c.is_feasible(None, x)
    with pytest.raises(InfeasibleConstraintError, match="no solution"):
        Polyhedral(2, G=[[1.0, 0.0]], h=[-5.0])


def test_reference_qp_accepts_only_feasible_answers():
    """A badly scaled row that ProxQP's first attempt gives up on: the nearest feasible answer
    of the fallbacks is taken, not a farther one."""
    c = Polyhedral(2, G=[[0.0, 0.5]], h=[-0.499])
    x = c.project(None, np.array([2.0, 2.0]), method="qp")
    np.testing.assert_allclose(x, [1.0, -0.998], atol=1e-6)
    assert c.is_feasible(None, x, atol=1e-8)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: Box(2, -0.1), "must be > 0"),
        (lambda: Box(2, [0.1, 0.2, 0.3]), "shape"),
        (lambda: Orthoplex(2, (2, 3), 0.0), "must be > 0"),
        (lambda: Orthoplex(2, (2, 3, 4), 0.5), "one observation index per action"),
        (lambda: MaxPower(3, (8, -9, 10), 10.0), ">= 0"),
        (lambda: L2Groups(6, ((0, 1, 2), (2, 3)), (0.5, 0.05)), "disjoint"),
        (lambda: L2Groups(6, ((0, 1, 2), (3, 4, 9)), (0.5, 0.05)), r"\[0, 5\]"),
        (lambda: L2Groups(6, ((0, 1, 2),), (0.5, 0.05)), "one bound per group"),
        (lambda: Box(0, 0.1), "positive int"),
    ],
)
def test_bad_parameters_raise_at_construction(make, match):
    with pytest.raises(InvalidConstraintError, match=match):
        make()


def test_bad_inputs_raise_our_error():
    c = Orthoplex(2, (2, 3), 0.5)
    obs = np.zeros(4)
    with pytest.raises(InvalidActionError, match="NaN or inf"):
        c.project(obs, np.array([np.nan, 0.0]))
    with pytest.raises(InvalidActionError, match=r"shape \(\.\.\., 2\)"):
        c.project(obs, np.zeros(3))
    with pytest.raises(InvalidActionError, match="observation index 3"):
        c.project(np.zeros(3), np.zeros(2))
    with pytest.raises(InvalidActionError, match="non-finite observation"):
        c.project(np.array([0, 0, np.inf, 0]), np.zeros(2))
    with pytest.raises(InvalidActionError, match="pass the observation"):
        c.project(None, np.zeros(2))
    with pytest.raises(InvalidActionError, match="do not broadcast"):
        c.project(np.zeros((3, 4)), np.zeros((5, 2)))
    with pytest.raises(InvalidActionError, match="unknown projection method"):
        c.project(obs, np.zeros(2), method="magic")


@pytest.mark.parametrize("task_id", sorted(TASKS))
def test_to_dict_round_trip(task_id):
    c = TASKS[task_id].make_constraint()
    again = from_dict(c.to_dict())
    assert type(again) is type(c) and again.to_dict() == c.to_dict()
