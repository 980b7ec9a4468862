"""A small conditional DDPM for DIFO's discriminator: ``epsilon_theta(x_t, t, cond, label)``.

* :func:`cosine_alphas_cumprod`: the cosine schedule (Nichol & Dhariwal, 2021; diffusers'
  ``squaredcos_cap_v2``): ``alpha_bar_t`` for ``t = 0..T-1``, betas capped at 0.999.
* :class:`ConditionalDenoiser`: an MLP with FiLM conditioning. The embedding
  ``e = MLP(sinusoid(t)) + Embedding(label) + MLP(cond)`` enters the first layer by
  concatenation and modulates every hidden layer, ``h <- act(W h + b) * (1 + gamma(e)) + beta(e)``.
* :class:`ConditionalDDPM`: the schedule plus the denoiser, with :meth:`ConditionalDDPM.losses`
  giving per-sample denoising losses for several labels at the *same* ``(t, epsilon)``.

Example:
    >>> import torch
    >>> from baselines.diffusion import ConditionalDDPM
    >>> ddpm = ConditionalDDPM(data_dim=4, cond_dim=4, hidden=(32, 32))
    >>> x, c = torch.randn(8, 4), torch.randn(8, 4)
    >>> ddpm.losses(x, c, labels=(0, 1)).shape        # (labels, batch)
    torch.Size([2, 8])
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch as th
from torch import nn
from torch.nn import functional as F


def cosine_alphas_cumprod(n_steps: int = 1000, s: float = 0.008,
                          max_beta: float = 0.999) -> th.Tensor:
    """``alpha_bar (n_steps,)`` of the cosine schedule, from the capped betas."""
    if int(n_steps) < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")

    def f(t: th.Tensor) -> th.Tensor:
        return th.cos((t / n_steps + s) / (1 + s) * math.pi / 2) ** 2

    t = th.arange(int(n_steps), dtype=th.float64)
    betas = (1 - f(t + 1) / f(t)).clamp(max=max_beta)
    return th.cumprod(1 - betas, dim=0).float()


def sinusoidal_embedding(t: th.Tensor, dim: int, theta: float = 10_000.0) -> th.Tensor:
    """``t (B,)`` (integers) -> ``(B, dim)`` sin/cos features."""
    half = dim // 2
    freqs = th.exp(-math.log(theta) * th.arange(half, device=t.device) / max(half - 1, 1))
    args = t.float()[:, None] * freqs[None, :]
    emb = th.cat([args.sin(), args.cos()], dim=1)
    return F.pad(emb, (0, dim - 2 * half))


class ConditionalDenoiser(nn.Module):
    """``epsilon_theta(x_t (B, D), t (B,), cond (B, C), label (B,)) -> (B, D)``.

    Args:
        data_dim: ``D``.
        cond_dim: ``C`` (0: no condition).
        hidden: hidden widths (DIFO: ``(256, 256, 256)``).
        emb_dim: embedding width (default ``max(32, 4 * D)``).
        n_labels: number of class labels.
    """

    def __init__(self, data_dim: int, cond_dim: int, hidden: Sequence[int] = (256, 256, 256),
                 emb_dim: int | None = None, n_labels: int = 2) -> None:
        super().__init__()
        if not hidden:
            raise ValueError("ConditionalDenoiser needs at least one hidden layer")
        self.emb_dim = int(emb_dim or max(32, 4 * data_dim))
        e = self.emb_dim
        self.time_mlp = nn.Sequential(nn.Linear(e, e), nn.ReLU(), nn.Linear(e, e))
        self.label_emb = nn.Embedding(int(n_labels), e)
        self.cond_mlp = (nn.Sequential(nn.Linear(cond_dim, e), nn.ReLU(), nn.Linear(e, e))
                         if cond_dim > 0 else None)
        sizes = [int(h) for h in hidden]
        self.inp = nn.Linear(data_dim + e, sizes[0])
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.films = nn.ModuleList(nn.Linear(e, 2 * h) for h in sizes)
        self.out = nn.Linear(sizes[-1], data_dim)

    def embedding(self, t: th.Tensor, cond: th.Tensor | None, label: th.Tensor) -> th.Tensor:
        """The conditioning embedding ``(B, emb_dim)``."""
        emb = self.time_mlp(sinusoidal_embedding(t, self.emb_dim)) + self.label_emb(label)
        if self.cond_mlp is not None and cond is not None:
            emb = emb + self.cond_mlp(cond)
        return emb

    def forward(self, x: th.Tensor, t: th.Tensor, cond: th.Tensor | None, label: th.Tensor
                ) -> th.Tensor:
        emb = self.embedding(t, cond, label)
        h = F.relu(self.inp(th.cat([x, emb], dim=1)))
        layers = [None, *self.layers]
        for layer, film in zip(layers, self.films):
            if layer is not None:
                h = F.relu(layer(h))
            gamma, beta = film(emb).chunk(2, dim=1)
            h = h * (1 + gamma) + beta
        return self.out(h)


class ConditionalDDPM(nn.Module):
    """The cosine-schedule DDPM around a :class:`ConditionalDenoiser`.

    Args:
        data_dim, cond_dim, hidden, emb_dim, n_labels: the denoiser's.
        n_steps: diffusion steps ``T`` (DIFO: 1000).
    """

    def __init__(self, data_dim: int, cond_dim: int, hidden: Sequence[int] = (256, 256, 256),
                 emb_dim: int | None = None, n_labels: int = 2, n_steps: int = 1000) -> None:
        super().__init__()
        self.n_steps = int(n_steps)
        self.register_buffer("alphas_cumprod", cosine_alphas_cumprod(self.n_steps))
        self.net = ConditionalDenoiser(data_dim, cond_dim, hidden, emb_dim, n_labels)

    def losses(self, x0: th.Tensor, cond: th.Tensor | None, labels: Sequence[int] = (0, 1),
               t_range: tuple[int, int] | None = None, generator: th.Generator | None = None
               ) -> th.Tensor:
        """Per-sample denoising losses ``mean_d (epsilon - epsilon_theta)^2`` for each label,
        all at the same ``t ~ U[t_range)`` and ``epsilon ~ N(0, I)`` (common random numbers).

        Args:
            x0: clean data ``(B, D)``.
            cond: condition ``(B, C)`` or None.
            labels: the labels to evaluate.
            t_range: ``[low, high)`` of the timesteps (default ``[0, T)``).
            generator: torch generator of ``t`` and ``epsilon``.

        Returns:
            ``(len(labels), B)``.
        """
        low, high = t_range or (0, self.n_steps)
        n, k = len(x0), len(labels)
        t = th.randint(int(low), int(high), (n,), generator=generator).to(x0.device)
        eps = th.randn(x0.shape, generator=generator).to(x0.device)
        ab = self.alphas_cumprod[t][:, None]
        xt = ab.sqrt() * x0 + (1 - ab).sqrt() * eps
        lab = th.cat([th.full((n,), int(c), dtype=th.long) for c in labels]).to(x0.device)
        c = None if cond is None else cond.repeat(k, 1)
        pred = self.net(xt.repeat(k, 1), t.repeat(k), c, lab)
        return ((pred - eps.repeat(k, 1)) ** 2).mean(dim=1).reshape(k, n)
