"""Cross-entropy method over action sequences, as in PETS (momentum, bounded std, elites).

The optimizer knows nothing of environments or models: it samples ``(P, H, A)`` sequences from a
diagonal Gaussian inside ``[lower, upper]``, hands them to an objective, and moves the Gaussian
towards the elites of what the objective *used*. The objective may repair samples (the
alignment objective makes every action feasible at the state it is applied at, redrawing
rejected ones from the current Gaussian through the ``redraw`` callback it receives), so the
distribution is fitted to feasible actions only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

from acgym.errors import ACILError
from surrogate.profiling import TIMER

#: ``redraw(h, k) -> (k, A)``: ``k`` fresh samples of step ``h`` from the current Gaussian.
Redraw = Callable[[int, int], torch.Tensor]
#: ``objective(samples (P, H, A), redraw) -> costs (P,)`` or ``(costs (P,), used (P, H, A))``.
Objective = Callable[[torch.Tensor, Redraw], "torch.Tensor | tuple[torch.Tensor, torch.Tensor]"]


@dataclass
class CEMResult:
    best_actions: torch.Tensor
    """``(H, A)`` lowest-cost sequence seen (as used by the objective)."""
    best_cost: float
    mean: torch.Tensor
    """``(H, A)`` final Gaussian mean (for warm-starting the next step)."""
    costs: list[float]
    """Best cost of each iteration."""
    elites: torch.Tensor | None = None
    """``(elites, H, A)`` the last iteration's elites, best first (as used by the objective)."""


def powerlaw_noise(beta: float, count: int, horizon: int, act_dim: int,
                   generator: torch.Generator | None = None,
                   device: str | torch.device = "cpu") -> torch.Tensor:
    """Standard-normal samples ``(count, horizon, act_dim)`` correlated along the horizon with
    power spectrum ``1 / f**beta`` (iCEM's colored noise, Pinneri et al. 2020): ``beta = 0`` is
    white noise, ``beta = 2`` smooth, low-frequency sequences. Every entry has unit variance.

    Built in the frequency domain: Gaussian coefficients scaled by ``f**(-beta / 2)`` (the
    lowest frequency ``1 / horizon`` stands in for ``f = 0``), then an inverse real FFT,
    divided by the exact standard deviation that produces.
    """
    if beta == 0.0:
        return torch.randn((count, horizon, act_dim), generator=generator, device=device)
    freqs = torch.fft.rfftfreq(horizon, device=device)
    freqs[0] = 1.0 / horizon
    scale = freqs ** (-beta / 2.0)
    shape = (count, act_dim, len(freqs))
    real = torch.randn(shape, generator=generator, device=device) * scale
    imag = torch.randn(shape, generator=generator, device=device) * scale
    # the zero (and, for an even horizon, the Nyquist) coefficient of a real signal is real
    weight = torch.full_like(scale, 4.0)
    imag[..., 0] = 0.0
    real[..., 0] *= math.sqrt(2.0)
    weight[0] = 2.0
    if horizon % 2 == 0:
        imag[..., -1] = 0.0
        real[..., -1] *= math.sqrt(2.0)
        weight[-1] = 2.0
    signal = torch.fft.irfft(torch.complex(real, imag), n=horizon)
    std = torch.sqrt((weight * scale**2).sum()) / horizon
    return (signal / std).transpose(1, 2).contiguous()


class CEMOptimizer:
    """PETS-style CEM.

    Args:
        population: sequences sampled per iteration (PETS: 400-500).
        elites: lowest-cost sequences the Gaussian is refitted to (mbrl-lib: 64 of 400).
        iterations: refits per call (5).
        alpha: momentum; ``mean <- alpha * mean + (1 - alpha) * elite_mean`` and likewise for
            the variance (mbrl-lib: 0.1).
        lower, upper: ``(A,)`` action bounds; the std is capped at half the distance from the
            mean to the nearer bound, as in PETS.
        init_std: initial std as a fraction of ``(upper - lower)``; ``None`` uses PETS' choice
            ``(upper - lower) / 4``.
        noise_beta: exponent of the sampling noise's power spectrum along the horizon
            (:func:`powerlaw_noise`): 0 (default) is PETS' white noise; iCEM uses 2-2.5 for
            locomotion, which samples smooth action sequences.
        keep_elites: how many of an iteration's elites are evaluated again in the next
            iteration in place of fresh samples (iCEM's elite memory; 0, PETS, keeps none).
        cap_std: cap the std at half the distance from the mean to the nearer bound (PETS,
            default). ``False`` keeps the fitted std and only clips the samples to the bounds
            (iCEM), so a mean at a bound still explores inwards.
        generator: torch RNG (device must match).
    """

    def __init__(self, population: int = 400, elites: int = 40, iterations: int = 5,
                 alpha: float = 0.1, lower=-1.0, upper=1.0, init_std: float | None = None,
                 device: str | torch.device = "cpu", generator: torch.Generator | None = None,
                 noise_beta: float = 0.0, keep_elites: int = 0, cap_std: bool = True):
        if not 0 < elites <= population:
            raise ACILError(f"CEM needs 0 < elites <= population, got {elites} and {population}")
        if not 0.0 <= alpha < 1.0:
            raise ACILError(f"CEM momentum alpha must be in [0, 1), got {alpha}")
        self.population, self.elites, self.iterations, self.alpha = (population, elites,
                                                                     iterations, alpha)
        self.device = torch.device(device)
        self.lower = torch.as_tensor(lower, dtype=torch.float32, device=self.device)
        self.upper = torch.as_tensor(upper, dtype=torch.float32, device=self.device)
        if not 0.0 <= noise_beta <= 4.0:
            raise ACILError(f"CEM noise_beta must be in [0, 4], got {noise_beta}")
        self.init_std = init_std
        self.generator = generator
        self.noise_beta = noise_beta
        if not 0 <= keep_elites <= elites or keep_elites >= population:
            raise ACILError(f"CEM keep_elites must be in [0, elites] and below the population, "
                            f"got {keep_elites}")
        self.keep_elites = keep_elites
        self.cap_std = cap_std

    def _sample(self, mean: torch.Tensor, std: torch.Tensor, count: int) -> torch.Tensor:
        """``count`` draws shaped like ``mean``: ``(H, A)`` sequences with the configured
        colored noise, or single steps ``(A,)`` (white) for the objective's redraws."""
        if mean.dim() == 2 and self.noise_beta > 0:
            noise = powerlaw_noise(self.noise_beta, count, *mean.shape, generator=self.generator,
                                   device=self.device)
        else:
            noise = torch.randn((count, *mean.shape), generator=self.generator,
                                device=self.device)
        return torch.maximum(torch.minimum(mean + std * noise, self.upper), self.lower)

    def optimize(self, objective: Objective, mean: torch.Tensor,
                 initial_candidates: torch.Tensor | None = None) -> CEMResult:
        """Minimise ``objective`` over sequences shaped like ``mean (H, A)`` (the warm start).

        ``initial_candidates (k, H, A)``, ``k < population`` (e.g. the previous step's elites
        shifted by one step, or the expert's plan), replace the first ``k`` samples of the
        first iteration, clipped to the bounds.

        Profiled (``surrogate.profiling``) as ``planning/cem``, the objective's calls as
        ``planning/objective`` (less the finer phases the objective marks itself)."""
        with TIMER.phase("planning/cem"):
            return self._optimize(objective, mean, initial_candidates)

    def _optimize(self, objective: Objective, mean: torch.Tensor,
                  initial_candidates: torch.Tensor | None) -> CEMResult:
        mean = mean.to(self.device, torch.float32).clone()
        span = (self.upper - self.lower).expand_as(mean)
        frac = 0.25 if self.init_std is None else self.init_std
        var = (frac * span) ** 2
        best_cost, best_actions, history = float("inf"), mean.clone(), []
        kept = None
        if initial_candidates is not None and len(initial_candidates):
            if len(initial_candidates) >= self.population or \
                    initial_candidates.shape[1:] != mean.shape:
                raise ACILError(f"CEM initial_candidates must be (k < {self.population}, "
                                f"*{tuple(mean.shape)}), got {tuple(initial_candidates.shape)}")
            kept = initial_candidates.to(self.device, torch.float32)
        for _ in range(self.iterations):
            std = var.sqrt()
            if self.cap_std:
                room = torch.minimum(mean - self.lower, self.upper - mean).clamp_min(0.0)
                std = torch.minimum(std, room / 2)
            samples = self._sample(mean, std, self.population)
            if kept is not None and len(kept):
                samples[: len(kept)] = torch.maximum(torch.minimum(kept, self.upper), self.lower)

            def redraw(h: int, k: int, mean=mean, std=std) -> torch.Tensor:
                return self._sample(mean[h], std[h], k)

            with TIMER.phase("planning/objective"):
                out = objective(samples, redraw)
            costs, used = out if isinstance(out, tuple) else (out, samples)
            if costs.shape != (self.population,):
                raise ACILError(f"CEM objective must return costs of shape "
                                f"({self.population},), got {tuple(costs.shape)}")
            if not torch.isfinite(costs).all():
                raise ACILError("CEM objective returned NaN or inf costs")
            order = torch.argsort(costs)
            elite = used[order[: self.elites]]
            kept = elite[: self.keep_elites] if self.keep_elites else None
            if costs[order[0]] < best_cost:
                best_cost = float(costs[order[0]])
                best_actions = used[order[0]].clone()
            mean = self.alpha * mean + (1 - self.alpha) * elite.mean(0)
            var = self.alpha * var + (1 - self.alpha) * elite.var(0, unbiased=False)
            history.append(float(costs[order[0]]))
        return CEMResult(best_actions, best_cost, mean, history, elite)
