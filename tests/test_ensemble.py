"""Probabilistic ensemble: learns a known system; batched TS-inf step shapes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from acgym.errors import ACILError
from surrogate.models import ProbabilisticEnsemble


def _linear_system(n=3000, seed=0, noise=0.01):
    rng = np.random.default_rng(seed)
    A = np.array([[1.0, 0.1], [0.0, 0.95]])
    Bm = np.array([[0.0], [0.2]])
    s = rng.uniform(-1, 1, size=(n, 2))
    a = rng.uniform(-1, 1, size=(n, 1))
    s2 = s @ A.T + a @ Bm.T + noise * rng.normal(size=(n, 2))
    return s.astype(np.float32), a.astype(np.float32), s2.astype(np.float32)


def test_nll_falls_and_mean_matches_a_known_system():
    torch.manual_seed(0)
    s, a, s2 = _linear_system()
    model = ProbabilisticEnsemble(2, 1, ensemble_size=3, hidden=32, n_layers=2, device="cpu")
    first = model.fit(s, a, s2, epochs=1, seed=0)
    report = model.fit(s, a, s2, epochs=40, seed=0, patience=40)
    assert report.train_nll < first.train_nll - 1.0
    assert report.val_mse < 0.05  # normalised delta units: the signal has variance 1
    ts, ta, ts2 = _linear_system(n=200, seed=1, noise=0.0)
    obs = torch.as_tensor(ts).expand(3, -1, -1)
    act = torch.as_tensor(ta).expand(3, -1, -1)
    pred = model.step(obs, act, deterministic=True)
    err = (pred - torch.as_tensor(ts2)).abs().mean().item()
    assert err < 0.02


def _counting_steps(monkeypatch) -> list[int]:
    steps = []
    real = torch.optim.Adam.step
    monkeypatch.setattr(torch.optim.Adam, "step",
                        lambda self, *a, **k: steps.append(1) or real(self, *a, **k))
    return steps


@pytest.mark.parametrize("cap, want_steps, want_epochs", [(5, 5, 1), (30, 30, 3), (None, 40, 4)])
def test_a_fit_stops_at_its_cap_of_gradient_steps(cap, want_steps, want_epochs, monkeypatch):
    """1,000 transitions, 900 for training in batches of 90: 10 steps per epoch."""
    s, a, s2 = _linear_system(n=1000)
    model = ProbabilisticEnsemble(2, 1, ensemble_size=2, hidden=16, n_layers=2, device="cpu")
    steps = _counting_steps(monkeypatch)
    report = model.fit(s, a, s2, epochs=4, batch_size=90, patience=10, seed=0, max_batches=cap)
    assert len(steps) == want_steps and report.epochs == want_epochs
    assert np.isfinite(report.val_mse)


def test_an_uncapped_fit_is_the_fit_without_the_setting():
    s, a, s2 = _linear_system(n=500)
    reports, weights = [], []
    for kwargs in ({}, {"max_batches": None}):
        torch.manual_seed(0)
        model = ProbabilisticEnsemble(2, 1, ensemble_size=2, hidden=16, n_layers=2, device="cpu")
        reports.append(model.fit(s, a, s2, epochs=3, seed=0, **kwargs))
        weights.append(torch.cat([p.detach().ravel() for p in model.parameters()]))
    assert reports[0] == reports[1] and torch.equal(*weights)


def test_step_shapes_and_stochasticity():
    model = ProbabilisticEnsemble(4, 2, ensemble_size=5, hidden=16, n_layers=2, device="cpu")
    obs, act = torch.zeros(5, 7, 4), torch.zeros(5, 7, 2)
    gen = torch.Generator().manual_seed(0)
    out1 = model.step(obs, act, generator=gen)
    out2 = model.step(obs, act, generator=gen)
    assert out1.shape == (5, 7, 4)
    assert not torch.equal(out1, out2)
    det = model.step(obs, act, deterministic=True)
    assert torch.equal(det, model.step(obs, act, deterministic=True))


def test_fit_rejects_bad_data():
    model = ProbabilisticEnsemble(2, 1, ensemble_size=2, hidden=8, n_layers=1, device="cpu")
    s, a, s2 = _linear_system(n=20)
    with pytest.raises(ACILError, match="matching"):
        model.fit(s, a[:10], s2)
    s2[3, 0] = np.nan
    with pytest.raises(ACILError, match="non-finite"):
        model.fit(s, a, s2)


def test_planning_predictor_matches_the_model():
    model = ProbabilisticEnsemble(5, 2, ensemble_size=3, hidden=32, n_layers=3, device="cpu")
    with torch.no_grad():
        model.in_mean.uniform_(-1, 1)
        model.in_std.uniform_(0.5, 2.0)
        model.out_mean.uniform_(-0.1, 0.1)
        model.out_std.uniform_(0.5, 2.0)
    obs, act = torch.randn(3, 10, 5), torch.randn(3, 10, 2)
    ref = model.step(obs, act, deterministic=True)
    fast = model.predictor(torch.float32)(obs, act, deterministic=True)
    torch.testing.assert_close(fast, ref, atol=1e-5, rtol=1e-5)
    low = model.predictor(torch.bfloat16)(obs, act, deterministic=True)
    assert low.dtype == torch.float32
    rel = ((low - ref).abs().max() / (ref - obs).abs().max()).item()
    assert 0 < rel < 0.05  # bf16 is close, but not exact
    # with the same generator, the stochastic step draws the same noise
    g1, g2 = torch.Generator().manual_seed(0), torch.Generator().manual_seed(0)
    torch.testing.assert_close(model.predictor()(obs, act, generator=g1),
                               model.step(obs, act, generator=g2), atol=1e-5, rtol=1e-5)
