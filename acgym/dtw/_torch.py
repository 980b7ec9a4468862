"""Batched DTW in torch: anti-diagonal wavefront, vectorised over candidates and the diagonal.

The recursion and the tie order (diagonal, up, left; strict ``<`` to replace) are those of
:mod:`acgym.dtw._numba`; only the evaluation order differs. The progression is carried forward
instead of backtracked: ``F[i, j]``, the largest column matched to row ``first`` on the optimal
path to ``(i, j)``, is ``j`` on row ``first`` and ``F[pred(i, j)]`` below it, which gives the
same answer as walking the path back from ``(n - 1, m - 2)``. Every cell of
anti-diagonal ``k`` (``i + j = k``) depends only on diagonals ``k - 1`` and ``k - 2``, so the
``n + m - 1`` diagonals are computed one after another, each in a few tensor operations over all
``P`` candidates at once. Works on any device; the result stays on the input's device.
"""

from __future__ import annotations

import torch


@torch.no_grad()
def batched_dtw_torch(
    candidates: torch.Tensor, reference: torch.Tensor, first: int, want_adv: bool
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """DTW costs ``(P,)`` of ``candidates: (P, n, d)`` against ``reference: (m, d)``.

    Layout: the accumulated costs live in a padded ``(n + 1) x (m + 1)`` grid (row 0 and column
    0 are the ``inf`` border, ``[0, 0] = 0``), flattened to ``((n + 1)(m + 1), P)`` with the
    candidates last. The cells of one anti-diagonal are then equally spaced rows of that
    matrix (stride ``m``), and so are their three predecessors, so every diagonal is a handful of
    strided-view operations and nothing is gathered or skewed.

    Args:
        candidates: ``(P, n, d)`` float tensor.
        reference: ``(m, d)`` tensor on the same device and of the same dtype.
        first: row of the first planned state, for the progression.
        want_adv: also return the progression ``(P,)`` int64 (needs ``m >= 2``).

    Returns:
        ``(cost, adv)``; ``adv`` is None unless ``want_adv``.
    """
    P, n, d = candidates.shape
    m = reference.shape[0]
    # exact differences (no ||x||^2 + ||y||^2 - 2 x.y expansion), as in the numba kernels
    cell = torch.cdist(
        candidates.transpose(0, 1).reshape(n * P, d),
        reference,
        compute_mode="donot_use_mm_for_euclid_dist",
    )
    cell = cell.reshape(n, P, m).transpose(1, 2).reshape(n * m, P)  # row i * m + j
    w = m + 1
    acc = torch.full(((n + 1) * w, P), float("inf"), dtype=cell.dtype, device=cell.device)
    acc[0] = 0.0
    if want_adv:
        # largest column matched to row `first` on the optimal path to each cell
        track = torch.zeros(((n + 1) * w, P), dtype=torch.int64, device=cell.device)
    for k in range(n + m - 1):
        lo = max(0, k - m + 1)
        hi = min(n - 1, k)
        L = hi - lo + 1
        # cell (i, k - i) sits at padded row (i + 1) * w + (k - i + 1); consecutive i differ by m
        start = (lo + 1) * w + (k - lo + 1)
        rows = slice(start, start + (L - 1) * m + 1, m)
        up = acc[start - w : start - w + (L - 1) * m + 1 : m]
        left = acc[start - 1 : start - 1 + (L - 1) * m + 1 : m]
        diag = acc[start - w - 1 : start - w - 1 + (L - 1) * m + 1 : m]
        c0 = lo * (m - 1) + k  # flat index of cell (lo, k - lo) in `cell`
        cost = cell[c0 : c0 + (L - 1) * (m - 1) + 1 : max(m - 1, 1)]
        if not want_adv:
            best = torch.minimum(torch.minimum(diag, up), left)
        else:
            f = track[start - w - 1 : start - w - 1 + (L - 1) * m + 1 : m]
            take = up < diag
            best = torch.where(take, up, diag)
            f = torch.where(take, track[start - w : start - w + (L - 1) * m + 1 : m], f)
            take = left < best
            best = torch.where(take, left, best)
            f = torch.where(take, track[start - 1 : start - 1 + (L - 1) * m + 1 : m], f)
            if lo <= first <= hi:
                f[first - lo] = k - first
            track[rows] = f
        acc[rows] = best + cost
    total = acc[n * w + m].clone()
    if not want_adv:
        return total, None
    return total, track[n * w + m - 1].clone()  # cell (n - 1, m - 2)
