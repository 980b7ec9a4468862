"""CEM finds known constrained minimisers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from acgym.constraints import Box, MaxPower
from acgym.errors import ACILError
from surrogate.planning import CEMOptimizer


def _quadratic(target: torch.Tensor, repair):
    def objective(samples, redraw):
        used = repair(samples)
        return ((used - target) ** 2).sum(dim=(1, 2)), used

    return objective


def test_cem_finds_clipped_minimiser_under_a_box():
    target = torch.tensor([[0.8, -0.3], [-0.9, 0.05], [0.2, 0.6]])
    box = Box(2, 0.5)
    cem = CEMOptimizer(population=300, elites=30, iterations=12, alpha=0.1,
                       generator=torch.Generator().manual_seed(0))
    result = cem.optimize(_quadratic(target, lambda a: box.project(None, a)), torch.zeros(3, 2))
    expected = box.project(None, target)
    torch.testing.assert_close(result.best_actions, expected, atol=0.03, rtol=0)
    assert result.costs[-1] <= result.costs[0]
    assert bool(box.is_feasible(None, result.best_actions).all())


def test_cem_finds_projection_under_a_power_constraint():
    state = torch.tensor([3.0, -2.0, 1.0])
    power = MaxPower(3, (0, 1, 2), 1.0)
    target = torch.tensor([[0.9, -0.8, 0.7]])  # power 2.7 + 1.6 + 0.7 > 1: infeasible
    cem = CEMOptimizer(population=400, elites=40, iterations=15, alpha=0.1,
                       generator=torch.Generator().manual_seed(1))

    def repair(a):
        return power.project(state, a)

    result = cem.optimize(_quadratic(target, repair), torch.zeros(1, 3))
    expected = power.project(state, target)
    assert bool(power.is_feasible(state, result.best_actions).all())
    torch.testing.assert_close(result.best_actions, expected, atol=0.05, rtol=0)


def test_cem_redraw_samples_come_from_the_current_gaussian():
    cem = CEMOptimizer(population=50, elites=5, iterations=1,
                       generator=torch.Generator().manual_seed(0))
    seen = {}

    def objective(samples, redraw):
        seen["redrawn"] = redraw(0, 1000)
        return samples.pow(2).sum(dim=(1, 2))

    cem.optimize(objective, torch.full((2, 1), 0.5))
    redrawn = seen["redrawn"]
    assert redrawn.shape == (1000, 1)
    assert abs(float(redrawn.mean()) - 0.5) < 0.05
    assert float(redrawn.max()) <= 1.0 and float(redrawn.min()) >= -1.0


def test_cem_rejects_bad_objectives_and_settings():
    with pytest.raises(ACILError, match="elites"):
        CEMOptimizer(population=10, elites=20)
    cem = CEMOptimizer(population=10, elites=2, iterations=1)
    with pytest.raises(ACILError, match="NaN or inf"):
        cem.optimize(lambda s, r: torch.full((10,), float("nan")), torch.zeros(2, 1))
    with pytest.raises(ACILError, match="shape"):
        cem.optimize(lambda s, r: torch.zeros(3), torch.zeros(2, 1))


def test_cem_is_reproducible_with_a_generator():
    def run():
        cem = CEMOptimizer(population=64, elites=8, iterations=3,
                           generator=torch.Generator().manual_seed(5))
        return cem.optimize(lambda s, r: (s - 0.3).pow(2).sum(dim=(1, 2)), torch.zeros(4, 2))

    np.testing.assert_array_equal(run().best_actions.numpy(), run().best_actions.numpy())


@pytest.mark.parametrize("horizon", [15, 30])
def test_powerlaw_noise_has_unit_variance_and_the_asked_smoothness(horizon):
    from surrogate.planning.cem import powerlaw_noise

    gen = torch.Generator().manual_seed(0)
    lag1 = {}
    for beta in (0.0, 2.0):
        x = powerlaw_noise(beta, 20000, horizon, 2, generator=gen)
        assert x.shape == (20000, horizon, 2)
        torch.testing.assert_close(x.var(0), torch.ones(horizon, 2), atol=0.06, rtol=0)
        lag1[beta] = float((x[:, 1:] * x[:, :-1]).mean())
    assert abs(lag1[0.0]) < 0.02  # white
    assert lag1[2.0] > 0.7  # neighbouring steps strongly correlated


def test_cem_with_colored_noise_still_finds_the_clipped_minimiser():
    target = torch.tensor([[0.8, -0.3], [-0.9, 0.05], [0.2, 0.6], [0.1, 0.1]])
    box = Box(2, 0.5)
    cem = CEMOptimizer(population=300, elites=30, iterations=15, alpha=0.1,
                       generator=torch.Generator().manual_seed(0), noise_beta=2.0)
    result = cem.optimize(_quadratic(target, lambda a: box.project(None, a)), torch.zeros(4, 2))
    torch.testing.assert_close(result.best_actions, box.project(None, target), atol=0.05, rtol=0)
    with pytest.raises(ACILError, match="noise_beta"):
        CEMOptimizer(noise_beta=-1.0)


def test_kept_elites_make_the_best_cost_monotone_and_initial_candidates_count():
    target = torch.tensor([[0.3, -0.2], [0.1, 0.4], [-0.5, 0.2]])
    objective = _quadratic(target, lambda a: a)
    cem = CEMOptimizer(population=20, elites=4, iterations=8, alpha=0.1, keep_elites=2,
                       generator=torch.Generator().manual_seed(0), noise_beta=2.0)
    result = cem.optimize(objective, torch.zeros(3, 2))
    assert all(b <= a for a, b in zip(result.costs, result.costs[1:]))  # never forgets its best
    assert result.elites.shape == (4, 3, 2)
    # the exact minimiser handed in as a candidate is found at once and kept
    one_shot = CEMOptimizer(population=20, elites=4, iterations=1, keep_elites=1,
                            generator=torch.Generator().manual_seed(0))
    found = one_shot.optimize(objective, torch.zeros(3, 2), initial_candidates=target[None])
    assert found.best_cost == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ACILError, match="keep_elites"):
        CEMOptimizer(population=10, elites=2, keep_elites=3)


def test_without_the_std_cap_a_mean_at_a_bound_still_explores():
    """PETS caps the std at half the distance to the nearer bound, so a mean sitting on a bound
    samples nothing else; with ``cap_std=False`` the samples spread inwards from it."""
    at_bound = torch.full((4, 2), 1.0)
    spreads = {}
    for cap in (True, False):
        cem = CEMOptimizer(population=50, elites=5, iterations=1, cap_std=cap,
                           generator=torch.Generator().manual_seed(0))
        seen = []

        def objective(samples, redraw, seen=seen):
            seen.append(samples.clone())
            return samples.sum(dim=(1, 2))

        cem.optimize(objective, at_bound)
        spreads[cap] = float(seen[0].std())
        assert float(seen[0].max()) <= 1.0 and float(seen[0].min()) >= -1.0
    assert spreads[True] == 0.0
    assert spreads[False] > 0.1


def test_initial_candidates_of_the_wrong_shape_are_refused():
    cem = CEMOptimizer(population=4, elites=2, iterations=1)
    with pytest.raises(ACILError, match="initial_candidates"):
        cem.optimize(lambda s, r: s.sum(dim=(1, 2)), torch.zeros(3, 2),
                     initial_candidates=torch.zeros(1, 2, 2))
