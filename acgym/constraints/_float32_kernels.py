"""Numba kernels of :mod:`acgym.constraints._float32_rows`: the row path's check and projection
on float32 rows, operation for operation as the torch forms compute them (see that module)."""

from __future__ import annotations

import numpy as np
from numba import njit

from acgym.constraints._float32_rows import MAX_ROW

_ZERO = np.float32(0.0)
_ONE = np.float32(1.0)
_INF = np.float32(np.inf)

@njit(cache=True, inline="always")
def row_sum(x):
    """``torch.sum(x, -1)`` of one float32 row shorter than 8, in torch's order."""
    n = x.shape[0]
    if n < 4:
        acc = _ZERO
        for i in range(n):
            acc = acc + x[i]
        return acc
    p0 = _ZERO + x[0]
    p1 = _ZERO + x[1]
    p2 = _ZERO + x[2]
    p3 = _ZERO + x[3]
    for i in range(4, n):
        p0 = p0 + x[i]
    return ((p0 + p1) + p2) + p3


@njit(cache=True, inline="always")
def _clip(x, lo, hi):
    """``torch.clamp`` of one non-NaN float32 (a -0.0 inside the range stays -0.0)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@njit(cache=True, inline="always")
def _clamp_min0(x):
    """``torch.clamp_min(x, 0)`` of one non-NaN float32."""
    return _ZERO if x < _ZERO else x


@njit(cache=True)
def all_finite(x):
    """Whether every entry of ``x`` is finite."""
    for v in x.ravel():
        if not np.isfinite(v):
            return False
    return True


@njit(cache=True)
def inside_box(a):
    """``amax(|a|, -1) <= 1`` per row of ``a (N, n)``; a NaN row is outside."""
    N, n = a.shape
    out = np.empty(N, np.bool_)
    for r in range(N):
        ok = True
        for i in range(n):
            if not abs(a[r, i]) <= _ONE:
                ok = False
        out[r] = ok
    return out


@njit(cache=True)
def weighted_l1_feasible(w, a, c, pushing_only):
    """``amax(|a|) <= 1 & sum(t) - c <= 0`` per row, with ``t = |w * a|`` (:class:`Orthoplex`)
    or, when ``pushing_only``, ``t = max(w * a, 0)`` (:class:`MaxPower`)."""
    N, n = a.shape
    inside = inside_box(a)
    term = np.empty(n, np.float32)
    for r in range(N):
        for i in range(n):
            p = w[r, i] * a[r, i]
            term[i] = _clamp_min0(p) if pushing_only else abs(p)
        inside[r] = inside[r] and (row_sum(term) - c) <= _ZERO
    return inside


@njit(cache=True)
def _g(u, w, lam, term):
    """``sum_i w_i * clip(u_i - lam * w_i, 0, 1)``, as ``shrink_weighted_l1``'s ``g``."""
    for i in range(u.shape[0]):
        term[i] = w[i] * _clip(u[i] - lam * w[i], _ZERO, _ONE)
    return row_sum(term)


@njit(cache=True)
def shrink_weighted_l1(y, w_abs, c):
    """``weighted_l1.shrink_weighted_l1`` on float32 rows ``y, w_abs (N, n)``, same bits."""
    N, n = y.shape
    out = np.empty_like(y)
    u = np.empty(n, np.float32)
    w = np.empty(n, np.float32)
    term = np.empty(n, np.float32)
    bps = np.empty(2 * n, np.float32)
    for r in range(N):
        for i in range(n):
            u[i] = abs(y[r, i])
            w[i] = w_abs[r, i]
            term[i] = w[i] * _clip(u[i], _ZERO, _ONE)
        g0 = row_sum(term)
        for i in range(n):
            if w[i] > _ZERO:
                bps[i] = _clamp_min0((u[i] - _ONE) / w[i])
                bps[n + i] = u[i] / w[i]
            else:
                bps[i] = _ZERO
                bps[n + i] = _ZERO
        lo = _ZERO
        hi = _INF
        for j in range(2 * n):
            g_b = _g(u, w, bps[j], term)
            if g_b >= c:
                if bps[j] > lo:
                    lo = bps[j]
            elif bps[j] < hi:
                hi = bps[j]
        g_lo = _g(u, w, lo, term)
        need = g0 > c
        if not need:
            hi = lo + _ONE
        g_hi = _g(u, w, hi, term)
        if need:
            lam = lo + (g_lo - c) * (hi - lo) / (g_lo - g_hi)
        else:
            lam = _ZERO
        for i in range(n):
            s = _clip(u[i] - lam * w[i], _ZERO, _ONE)
            v = y[r, i]
            sign = _ONE if v > _ZERO else (-_ONE if v < _ZERO else _ZERO)
            out[r, i] = sign * s
    return out


@njit(cache=True)
def max_power_weights(w, a):
    """``where(w * a > 0, |w|, 0)``: the weights :class:`MaxPower` projects with."""
    N, n = a.shape
    out = np.empty_like(a)
    for r in range(N):
        for i in range(n):
            out[r, i] = abs(w[r, i]) if w[r, i] * a[r, i] > _ZERO else _ZERO
    return out


@njit(cache=True)
def l2_groups_feasible(a, cols, starts, bounds):
    """:class:`L2Groups`' check: inside the box and ``sum_{i in G} a_i^2 - b_G <= 0`` for the
    largest excess over the groups (``cols[starts[g]:starts[g + 1]]`` is group ``g``)."""
    N = a.shape[0]
    inside = inside_box(a)
    G = bounds.shape[0]
    term = np.empty(MAX_ROW, np.float32)
    for r in range(N):
        out = _ZERO
        for g in range(G):
            k = 0
            for j in range(starts[g], starts[g + 1]):
                v = a[r, cols[j]]
                term[k] = v * v
                k += 1
            p = row_sum(term[:k]) - bounds[g]
            out = p if (g == 0 or p > out) else out
        inside[r] = inside[r] and out <= _ZERO
    return inside


@njit(cache=True)
def ball_box_radius(y, cols, sq_bound):
    """The first half of ``l2_groups.project_ball_box`` on ``y[:, cols]``, float32, same bits:
    per row the argument of its square root (already ``max(., 0)``), the last feasible
    breakpoint ``lo``, whether ``S > 0`` and whether the row needs projecting. The square root
    itself is left to ``torch.sqrt``, whose float32 CPU kernel is not correctly rounded (it
    differs from the exact root in the last bit for about 1 row in 6), so only torch repeats
    it."""
    N = y.shape[0]
    k = cols.shape[0]
    q_out = np.empty(N, np.float32)
    lo_out = np.empty(N, np.float32)
    s_pos = np.empty(N, np.bool_)
    need = np.empty(N, np.bool_)
    a = np.empty(k, np.float32)
    sq = np.empty(k, np.float32)
    tb = np.empty(k, np.float32)
    term = np.empty(k, np.float32)
    for r in range(N):
        for i in range(k):
            a[i] = abs(y[r, cols[i]])
            sq[i] = a[i] * a[i]
            term[i] = _clip(sq[i], _ZERO, _ONE)
        need[r] = row_sum(term) > sq_bound
        for i in range(k):
            safe = a[i] if a[i] > _ZERO else _ONE
            tb[i] = _ONE / safe if a[i] > _ONE else _ONE
        lo = _ZERO
        for j in range(k):
            t2 = tb[j] * tb[j]
            for i in range(k):
                term[i] = _clip(t2 * sq[i], _ZERO, _ONE)
            cand = tb[j] if row_sum(term) <= sq_bound else _ZERO
            if cand > lo:
                lo = cand
        count = 0
        for i in range(k):
            if tb[i] <= lo and a[i] > _ONE:
                count += 1
                term[i] = _ZERO
            else:
                term[i] = sq[i]
        S = row_sum(term)
        safe_S = S if S > _ZERO else _ONE
        q_out[r] = _clamp_min0((sq_bound - np.float32(count)) / safe_S)
        lo_out[r] = lo
        s_pos[r] = S > _ZERO
    return q_out, lo_out, s_pos, need


@njit(cache=True)
def ball_box_apply(y, cols, t, lo, s_pos, need, out):
    """The second half: the radius ``t = sqrt(q)`` chosen and applied, written into
    ``out[:, cols]``."""
    N = y.shape[0]
    for r in range(N):
        tr = t[r] if (s_pos[r] and t[r] > lo[r]) else lo[r]
        tr = _clip(tr, _ZERO, _ONE) if need[r] else _ONE
        for i in range(cols.shape[0]):
            out[r, cols[i]] = _clip(tr * y[r, cols[i]], -_ONE, _ONE)

