"""Numba kernels of the exact projections for numpy inputs (one pass per row, no temporaries).

They solve the same 1-D problems as the vectorised versions in ``weighted_l1`` and
``l2_groups`` (which serve torch tensors), by the same breakpoint argument; the tests check the
two against each other and against the reference QP.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def weighted_l1_rows(y, w_abs, c):
    """Project each row of ``y (N, n)`` onto ``{sum_i w_abs_i |x_i| <= c, |x_i| <= 1}``.

    Sweep over the sorted breakpoints of ``g(lam)``: between them ``g`` is linear with slope
    ``-sum w_i^2`` over the coordinates strictly inside ``(0, 1)``; a coordinate enters at
    ``(|y_i| - 1) / w_i`` and leaves at ``|y_i| / w_i``. ``O(n log n)`` per row.
    """
    N, n = y.shape
    out = np.empty_like(y)
    u = np.empty(n)
    keys = np.empty(2 * n)
    dslope = np.empty(2 * n)
    for r in range(N):
        g = 0.0
        slope = 0.0
        k = 0
        for i in range(n):
            u[i] = abs(y[r, i])
            wi = w_abs[r, i]
            g += wi * min(u[i], 1.0)
            if wi > 0.0 and u[i] > 0.0:
                enter = (u[i] - 1.0) / wi
                if enter > 0.0:
                    keys[k] = enter
                    dslope[k] = -wi * wi
                    k += 1
                else:  # already inside (0, 1] at lam = 0
                    slope -= wi * wi
                keys[k] = u[i] / wi
                dslope[k] = wi * wi
                k += 1
        lam = 0.0
        if g > c:
            # insertion sort of the k events (k <= 2n, small)
            for a in range(1, k):
                kv, dv = keys[a], dslope[a]
                b = a - 1
                while b >= 0 and keys[b] > kv:
                    keys[b + 1] = keys[b]
                    dslope[b + 1] = dslope[b]
                    b -= 1
                keys[b + 1] = kv
                dslope[b + 1] = dv
            prev = 0.0
            for e in range(k):
                g_next = g + slope * (keys[e] - prev)
                if g_next <= c:
                    break
                g = g_next
                prev = keys[e]
                slope += dslope[e]
            lam = prev + (g - c) / (-slope) if slope < 0.0 else prev
        for i in range(n):
            v = u[i] - lam * w_abs[r, i]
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
            # at or above the last feasible breakpoint lo; S = 0 (every nonzero entry saturated
            # at lo) happens only at the rounding edge f(lo) = sq_bound, where lo is the answer
            t = lo
            if S > 0.0:
                t = min(max(np.sqrt(max((sq_bound - K) / S, 0.0)), lo), 1.0)
        for j in range(k):
            out[r, cols[j]] = min(max(t * y[r, cols[j]], -1.0), 1.0)
