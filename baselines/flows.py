"""Masked autoregressive flows (Papamakarios et al., 2017) for CFIL's coupled density models.

* :class:`MaskedLinear`: a linear layer whose weight is multiplied by a fixed 0/1 mask.
* :class:`MADE`: a Gaussian autoregressive network; for inputs ``x (B, D)`` in the order
  ``order`` it gives per dimension a shift ``m_i`` and log-scale ``log a_i`` that depend only on
  the inputs before ``i``, so ``u = (x - m) * exp(-log a)`` is an invertible map with log
  ``|det du/dx| = -sum_i log a_i``.
* :class:`MAF`: ``n_blocks`` MADEs, each in the reverse order of the previous one, on a standard
  normal base: ``log p(x) = log N(u; 0, I) + sum over blocks of log |det|``.

No batch normalisation between blocks (CFIL's setting). Written for this project (no flow
library is a dependency).

Example:
    >>> import torch
    >>> from baselines.flows import MAF
    >>> flow = MAF(3, hidden=32)
    >>> flow.log_prob(torch.zeros(5, 3)).shape
    torch.Size([5])
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch as th
from torch import nn
from torch.nn import functional as F

LOG_2PI = math.log(2.0 * math.pi)


class MaskedLinear(nn.Linear):
    """``y = x @ (W * mask).T + b``.

    Args:
        in_features, out_features: sizes.
        mask: ``(out_features, in_features)`` of 0/1.
    """

    def __init__(self, in_features: int, out_features: int, mask: th.Tensor) -> None:
        super().__init__(in_features, out_features)
        if tuple(mask.shape) != (out_features, in_features):
            raise ValueError(f"MaskedLinear mask must have shape ({out_features}, "
                             f"{in_features}), got {tuple(mask.shape)}")
        self.register_buffer("mask", mask.float())

    def forward(self, x: th.Tensor) -> th.Tensor:
        return F.linear(x, self.weight * self.mask, self.bias)


def made_masks(order: th.Tensor, hidden: Sequence[int]) -> list[th.Tensor]:
    """The MADE masks for input order ``order (D,)`` (a permutation of ``0..D-1``).

    Hidden unit degrees cycle through ``0..D-2``; a hidden unit of degree ``k`` sees the inputs
    of degree ``<= k``; output ``i`` sees the hidden units of degree ``< order[i]``.

    Returns:
        One ``(out, in)`` mask per layer: ``len(hidden) + 1`` masks.
    """
    dim = int(order.numel())
    degrees = [order.long()]
    for h in hidden:
        degrees.append(th.arange(int(h)) % max(dim - 1, 1))
    masks = [(d1[:, None] >= d0[None, :]).float() for d0, d1 in zip(degrees[:-1], degrees[1:])]
    masks.append((order.long()[:, None] > degrees[-1][None, :]).float())
    return masks


class MADE(nn.Module):
    """A Gaussian MADE: ``x (B, D) -> (u, log|det du/dx|)``.

    Args:
        dim: input size ``D``.
        hidden: hidden widths (CFIL: ``(256, 256)``).
        order: the autoregressive order (default ``0..D-1``).
        activation: hidden activation class.
    """

    def __init__(self, dim: int, hidden: Sequence[int] = (256, 256),
                 order: th.Tensor | None = None,
                 activation: type[nn.Module] = nn.ReLU) -> None:
        super().__init__()
        if int(dim) < 1:
            raise ValueError(f"MADE needs dim >= 1, got {dim}")
        self.dim = int(dim)
        order = th.arange(self.dim) if order is None else th.as_tensor(order).long()
        if sorted(order.tolist()) != list(range(self.dim)):
            raise ValueError(f"MADE order must be a permutation of 0..{self.dim - 1}, got "
                             f"{order.tolist()}")
        self.register_buffer("order", order)
        masks = made_masks(order, hidden)
        sizes = [self.dim, *[int(h) for h in hidden]]
        layers: list[nn.Module] = []
        for i, mask in enumerate(masks[:-1]):
            layers += [MaskedLinear(sizes[i], sizes[i + 1], mask), activation()]
        self.body = nn.Sequential(*layers)
        # shift and log-scale heads share the last mask
        self.head = MaskedLinear(sizes[-1], 2 * self.dim, masks[-1].repeat(2, 1))

    def params(self, x: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Shift ``m`` and log-scale ``log a`` of ``x (B, D)``, each ``(B, D)``."""
        m, log_a = self.head(self.body(x)).chunk(2, dim=1)
        return m, log_a

    def forward(self, x: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """``x (B, D)`` -> ``u (B, D)``, ``log|det du/dx| (B,)``."""
        m, log_a = self.params(x)
        return (x - m) * th.exp(-log_a), -log_a.sum(dim=1)

    def inverse(self, u: th.Tensor) -> th.Tensor:
        """``u (B, D)`` -> ``x (B, D)`` (``D`` sequential passes)."""
        x = th.zeros_like(u)
        for i in self.order.tolist():
            m, log_a = self.params(x)
            x[:, i] = u[:, i] * th.exp(log_a[:, i]) + m[:, i]
        return x


class MAF(nn.Module):
    """A masked autoregressive flow with a standard normal base.

    Args:
        dim: data size ``D``.
        n_blocks: MADE blocks (CFIL: 1); each reverses the previous block's order.
        hidden: hidden widths of every MADE (CFIL: ``(256, 256)``).
    """

    def __init__(self, dim: int, n_blocks: int = 1, hidden: Sequence[int] | int = (256, 256)
                 ) -> None:
        super().__init__()
        if int(n_blocks) < 1:
            raise ValueError(f"MAF needs n_blocks >= 1, got {n_blocks}")
        if isinstance(hidden, int):
            hidden = (hidden,)
        self.dim = int(dim)
        blocks, order = [], th.arange(self.dim)
        for _ in range(int(n_blocks)):
            blocks.append(MADE(self.dim, hidden, order))
            order = order.flip(0)
        self.blocks = nn.ModuleList(blocks)

    def forward(self, x: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """``x (B, D)`` -> base sample ``u (B, D)`` and summed log-det ``(B,)``."""
        log_det = th.zeros(len(x), device=x.device)
        for block in self.blocks:
            x, ld = block(x)
            log_det = log_det + ld
        return x, log_det

    def log_prob(self, x: th.Tensor) -> th.Tensor:
        """``log p(x)`` of ``x (B, D)`` -> ``(B,)``."""
        u, log_det = self(x)
        return -0.5 * (u ** 2).sum(dim=1) - 0.5 * self.dim * LOG_2PI + log_det

    def sample(self, n: int, generator: th.Generator | None = None) -> th.Tensor:
        """``n`` samples ``(n, D)``."""
        device = next(self.parameters()).device
        x = th.randn(int(n), self.dim, generator=generator).to(device)
        with th.no_grad():
            for block in reversed(self.blocks):
                x = block.inverse(x)
        return x
