"""Exact Euclidean projection onto ``{a : G a <= h, -1 <= a <= 1}`` for many rows at once.

The method is the dual active-set method of Goldfarb and Idnani (1983) specialised to the
projection's identity Hessian; ``numba`` runs it row by row here and
``acgym.constraints._polyhedral_torch`` runs the same steps in lock-step over a batch of torch
tensors. Every constraint is scaled to a unit normal first, so its value ``n_j . x - b_j`` is a
signed distance, and the box enters as ``2 n`` more rows ``+-e_i . x <= 1``.

Start at ``x = y`` (the unconstrained minimiser) with no active constraint. While some inactive
constraint ``p`` is violated by more than ``TOL_VIOLATED``, raise its multiplier ``t`` while the
active constraints stay tight: ``x(t) = x - t z`` with ``z = n_p - A^T r`` the part of ``n_p``
orthogonal to the active normals ``A`` and ``r = W n_p`` (``W`` the pseudo-inverse of ``A^T``,
kept up to date by rank-one Greville updates). The full step ``t2 = s_p / ||z||^2`` makes ``p``
tight, and ``p`` joins the active set; if an active multiplier would turn negative first
(``t1 = min_j lam_j / r_j`` over ``r_j > 0``), that constraint leaves and the step towards ``p``
goes on. A violated ``p`` whose normal lies in the span of the active ones with no ``r_j > 0``
proves the set empty (Farkas' lemma): that is the infeasibility certificate. The multipliers
never turn negative and stationarity ``x - y + A^T lam = 0`` holds after every step, so when no
constraint is violated the KKT conditions hold and ``x`` is the projection. A full step raises
the dual objective and no step lowers it, so the method ends after finitely many steps (capped
at ``max_iter`` all the same).

Convergence criterion, checked on every row after the loop (the row's status is ``FAILED`` when
one of them does not hold, and the caller solves it again by the reference QP):

- primal: every unit-normal constraint ``n_j . x - b_j <= KKT_TOL``;
- dual: every active multiplier ``lam_j >= -KKT_TOL``;
- complementarity: every active constraint ``|n_j . x - b_j| <= KKT_TOL``;
- stationarity: ``||x - y + A^T lam||_inf <= KKT_TOL (1 + ||y||_inf) + ROUNDING sum_j lam_j``
  (the second term is the rounding error of the sum itself, which matters only when nearly
  parallel rows make the multipliers huge).

A point that meets them is the exact projection of a point within the stationarity residual of
``y``, so by non-expansiveness it lies within that residual of the projection of ``y``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: a constraint counts as violated beyond this signed distance
TOL_VIOLATED = 1e-12
#: ``||z||`` below this: the new normal lies in the span of the active normals
TOL_DEPENDENT = 1e-11
#: ratio test of the dual step over the entries ``r_j > TOL_RATIO``
TOL_RATIO = 1e-12
#: bound on each KKT residual at exit (see the module docstring)
KKT_TOL = 1e-9
#: rounding allowance of the stationarity sum, per unit of ``sum_j lam_j``
ROUNDING = 16 * np.finfo(np.float64).eps

#: row status codes
OK, INFEASIBLE, FAILED = 0, 1, 2


def default_max_iter(m: int, n: int) -> int:
    """Cap on active-set changes per row for ``m`` rows of ``G`` and ``n`` coordinates."""
    return 5 * (m + 2 * n) + 20


@njit(cache=True, inline="always", error_model="numpy")
def _normal(p, Gr, inv, hb, m, n, out):
    """Write the unit normal of constraint ``p`` into ``out (n,)``; return its bound."""
    if p < m:
        for i in range(n):
            out[i] = Gr[p, i] * inv[p]
        return hb[p]
    for i in range(n):
        out[i] = 0.0
    if p < m + n:
        out[p - m] = 1.0
    else:
        out[p - m - n] = -1.0
    return 1.0


@njit(cache=True, inline="always", error_model="numpy")
def _value(p, Gr, inv, hb, m, n, x):
    """Signed distance ``n_p . x - b_p`` of ``x (n,)`` to constraint ``p``."""
    if p < m:
        d = 0.0
        for i in range(n):
            d += Gr[p, i] * x[i]
        return d * inv[p] - hb[p]
    if p < m + n:
        return x[p - m] - 1.0
    return -x[p - m - n] - 1.0


@njit(cache=True, error_model="numpy")
def dual_active_set_rows(y, G, h, max_iter, out, status):
    """Project each row of ``y`` onto ``{a : G a <= h, |a_i| <= 1}``.

    Args:
        y: ``(N, n)`` float64 points.
        G: ``(NG, m, n)`` float64, ``NG`` 1 (one matrix for every row) or ``N``.
        h: ``(NH, m)`` float64, ``NH`` 1 or ``N``.
        max_iter: cap on active-set changes per row.
        out: ``(N, n)`` float64, written with the projections (``y`` itself where the status
            is not ``OK``).
        status: ``(N,)`` int8, written with ``OK``, ``INFEASIBLE`` or ``FAILED``.
    """
    N, n = y.shape
    NG, m = G.shape[0], G.shape[1]
    NH = h.shape[0]
    M = m + 2 * n
    inv = np.empty(m)
    hb = np.empty(m)
    GT = np.empty((n, m))  # unit normals, transposed: the scan runs along contiguous rows
    sv = np.empty(m)
    x = np.empty(n)
    npv = np.empty(n)
    r = np.empty(n)
    z = np.empty(n)
    wl = np.empty(n)
    lam = np.empty(n)
    act = np.empty(n, np.int64)
    A = np.zeros((n, n))
    W = np.zeros((n, n))
    is_act = np.zeros(M, np.bool_)
    for row in range(N):
        gi = row if NG > 1 else 0
        hi = row if NH > 1 else 0
        Gr = G[gi]
        if row == 0 or NG > 1 or NH > 1:
            for j in range(m):
                nn = 0.0
                for i in range(n):
                    nn += Gr[j, i] * Gr[j, i]
                nn = np.sqrt(nn)
                if nn > 0.0:
                    inv[j] = 1.0 / nn
                    hb[j] = h[hi, j] / nn
                else:  # 0 . a <= h: always true for h >= 0, never for h < 0
                    inv[j] = 0.0
                    hb[j] = 1.0 if h[hi, j] >= 0.0 else -1.0
                for i in range(n):
                    GT[i, j] = Gr[j, i] * inv[j]
        for i in range(n):
            x[i] = y[row, i]
        for j in range(M):
            is_act[j] = False
        k = 0
        p = -1
        lamp = 0.0
        st = OK
        it = 0
        while True:
            if p < 0:  # the most violated inactive constraint, if any
                best = TOL_VIOLATED
                for j in range(m):
                    sv[j] = -hb[j]
                for i in range(n):
                    xi = x[i]
                    for j in range(m):
                        sv[j] += GT[i, j] * xi
                for j in range(m):
                    if sv[j] > best and not is_act[j]:
                        best = sv[j]
                        p = j
                for i in range(n):
                    v = x[i] - 1.0
                    if v > best and not is_act[m + i]:
                        best = v
                        p = m + i
                    v = -x[i] - 1.0
                    if v > best and not is_act[m + n + i]:
                        best = v
                        p = m + n + i
                if p < 0:
                    break
                lamp = 0.0
            if it >= max_iter:
                st = FAILED
                break
            it += 1
            bp = _normal(p, Gr, inv, hb, m, n, npv)
            for q in range(k):
                acc = 0.0
                for i in range(n):
                    acc += W[q, i] * npv[i]
                r[q] = acc
            zz = 0.0
            sp = -bp
            for i in range(n):
                acc = npv[i]
                for q in range(k):
                    acc -= r[q] * A[q, i]
                z[i] = acc
                zz += acc * acc
                sp += npv[i] * x[i]
            independent = zz > TOL_DEPENDENT * TOL_DEPENDENT
            t2 = sp / zz if independent else np.inf
            t1 = np.inf
            drop = -1
            for q in range(k):
                if r[q] > TOL_RATIO:
                    t = lam[q] / r[q]
                    if t < t1:
                        t1 = t
                        drop = q
            if drop < 0 and not independent:  # n_p = A^T r with r <= 0: no feasible point
                st = INFEASIBLE
                break
            t = t2 if t2 <= t1 else t1
            if independent:
                for i in range(n):
                    x[i] -= t * z[i]
            for q in range(k):
                lam[q] -= t * r[q]
            lamp += t
            if t2 <= t1:  # full step: p becomes active
                for i in range(n):
                    z[i] /= zz
                for q in range(k):
                    for i in range(n):
                        W[q, i] -= r[q] * z[i]
                for i in range(n):
                    W[k, i] = z[i]
                    A[k, i] = npv[i]
                lam[k] = lamp
                act[k] = p
                is_act[p] = True
                k += 1
                p = -1
            else:  # partial step: constraint `drop` leaves, the step towards p goes on
                wl2 = 0.0
                for i in range(n):
                    wl[i] = W[drop, i]
                    wl2 += wl[i] * wl[i]
                for q in range(k):
                    acc = 0.0
                    for i in range(n):
                        acc += W[q, i] * wl[i]
                    acc /= wl2
                    for i in range(n):
                        W[q, i] -= acc * wl[i]
                is_act[act[drop]] = False
                last = k - 1
                for i in range(n):
                    W[drop, i] = W[last, i]
                    A[drop, i] = A[last, i]
                lam[drop] = lam[last]
                act[drop] = act[last]
                k -= 1
        if st == OK:
            for i in range(n):
                x[i] = min(max(x[i], -1.0), 1.0)
            st = _kkt_status(y[row], x, Gr, inv, hb, GT, sv, m, n, A, lam, act, k)
        for i in range(n):
            out[row, i] = x[i] if st == OK else y[row, i]
        status[row] = st


@njit(cache=True, error_model="numpy")
def _kkt_status(y, x, Gr, inv, hb, GT, sv, m, n, A, lam, act, k):
    """``OK`` when the KKT residuals of the module docstring are within ``KKT_TOL``."""
    for j in range(m):
        sv[j] = -hb[j]
    for i in range(n):
        for j in range(m):
            sv[j] += GT[i, j] * x[i]
    for j in range(m):
        if sv[j] > KKT_TOL:
            return FAILED
    ymax = 0.0
    for i in range(n):
        ymax = max(ymax, abs(y[i]))
    lsum = 0.0
    for q in range(k):
        lsum += abs(lam[q])
    tol = KKT_TOL * (1.0 + ymax) + ROUNDING * lsum
    for i in range(n):
        res = x[i] - y[i]
        for q in range(k):
            res += lam[q] * A[q, i]
        if abs(res) > tol:
            return FAILED
    for q in range(k):
        if lam[q] < -KKT_TOL or abs(_value(act[q], Gr, inv, hb, m, n, x)) > KKT_TOL:
            return FAILED
    return OK


def project_numba(y: np.ndarray, G: np.ndarray, h: np.ndarray, max_iter: int | None = None):
    """Run :func:`dual_active_set_rows` on float64 copies where needed.

    Args:
        y: ``(N, n)`` points.
        G: ``(NG, m, n)`` with ``NG`` in ``{1, N}``.
        h: ``(NH, m)`` with ``NH`` in ``{1, N}``.
        max_iter: cap on active-set changes per row (default :func:`default_max_iter`).

    Returns:
        ``x (N, n)`` float64 projections and ``status (N,)`` int8 codes.
    """
    y = np.ascontiguousarray(y, dtype=np.float64)
    G = np.ascontiguousarray(G, dtype=np.float64)
    h = np.ascontiguousarray(h, dtype=np.float64)
    n = y.shape[1]
    if max_iter is None:
        max_iter = default_max_iter(G.shape[1], n)
    out = np.empty_like(y)
    status = np.empty(len(y), dtype=np.int8)
    dual_active_set_rows(y, G, h, int(max_iter), out, status)
    return out, status
