"""Numba kernels of the exact projections for numpy inputs (one pass per row, no temporaries).

They solve the same 1-D problems as the vectorised versions in ``weighted_l1`` and
``l2_groups`` (which serve torch tensors), by the same breakpoint argument; the tests check the
two against each other and against the reference QP.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _g(u, w, lam):
    total = 0.0
    for i in range(u.shape[0]):
        v = u[i] - lam * w[i]
        if v > 1.0:
            v = 1.0
        if v > 0.0:
            total += w[i] * v
    return total


@njit(cache=True)
def weighted_l1_rows(y, w_abs, c):
    """Project each row of ``y (N, n)`` onto ``{sum_i w_abs_i |x_i| <= c, |x_i| <= 1}``."""
    N, n = y.shape
    out = np.empty_like(y)
    u = np.empty(n)
    for r in range(N):
        for i in range(n):
            u[i] = abs(y[r, i])
        w = w_abs[r]
        lo, g_lo = 0.0, _g(u, w, 0.0)
        if g_lo > c:
            hi, g_hi = np.inf, 0.0
            for i in range(n):
                if w[i] > 0.0:
                    for b in ((u[i] - 1.0) / w[i], u[i] / w[i]):
                        if b <= 0.0:
                            continue
                        gb = _g(u, w, b)
                        if gb >= c:
                            if b > lo:
                                lo, g_lo = b, gb
                        elif b < hi:
                            hi, g_hi = b, gb
            lam = lo + (g_lo - c) * (hi - lo) / (g_lo - g_hi)
        else:
            lam = 0.0
        for i in range(n):
            v = u[i] - lam * w[i]
            v = min(max(v, 0.0), 1.0)
            out[r, i] = v if y[r, i] >= 0.0 else -v
    return out


@njit(cache=True)
def ball_box_rows(y, cols, sq_bound, out):
    """Write into ``out[:, cols]`` the projection of ``y[:, cols]`` onto
    ``{||x||^2 <= sq_bound, |x_i| <= 1}``."""
    N = y.shape[0]
    k = cols.shape[0]
    a = np.empty(k)
    for r in range(N):
        f1 = 0.0
        for j in range(k):
            a[j] = abs(y[r, cols[j]])
            f1 += min(a[j] * a[j], 1.0)
        t = 1.0
        if f1 > sq_bound:
            lo = 0.0
            for j in range(k):
                if a[j] > 1.0:
                    tb = 1.0 / a[j]
                    f = 0.0
                    for i in range(k):
                        f += min(tb * tb * a[i] * a[i], 1.0)
                    if f <= sq_bound and tb > lo:
                        lo = tb
            K, S = 0.0, 0.0
            for i in range(k):
                if a[i] > 1.0 and 1.0 / a[i] <= lo:
                    K += 1.0
                else:
                    S += a[i] * a[i]
            t = min(np.sqrt(max((sq_bound - K) / S, 0.0)), 1.0)
        for j in range(k):
            out[r, cols[j]] = min(max(t * y[r, cols[j]], -1.0), 1.0)
