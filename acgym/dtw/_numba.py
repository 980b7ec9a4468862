"""Numba kernels for DTW on the CPU (float64, no fast-math).

Conventions shared by every kernel, and by the torch path in :mod:`acgym.dtw._torch`:

* ground cost ``c[i, j] = ||a[i] - b[j]||_2``: squared differences added in the order
  ``k = 0..d-1`` and then square-rooted, so that every numba kernel produces bit-identical cell
  costs (the torch path agrees to rounding);
* ``D[i, j] = c[i, j] + min(D[i-1, j-1], D[i-1, j], D[i, j-1])`` with ``D[0, 0] = c[0, 0]``
  (the paper's recursion);
* ties between predecessors are broken in the order diagonal, up ``(i-1, j)``, left ``(i, j-1)``:
  a predecessor replaces an earlier one only when it is strictly smaller. :func:`backtrack`, the
  recorded choices of :func:`batched_kernel` and the forward tracking of the torch path use the
  same rule, so they describe the same warping path.

The second sequence is passed transposed, ``bT: (d, m)``, so that the innermost loops run over
contiguous memory and vectorise without fast-math.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

# Candidates per block in the batched kernel; the innermost loops run over a block.
BLOCK = 32


@njit(cache=True, fastmath=False)
def band(n, m, window):  # pragma: no cover - compiled
    """Column range ``[lo[i], hi[i]]`` of each row of a Sakoe-Chiba band (``window < 0``: none).

    Cell ``(i, j)`` is inside iff ``i - max(0, n - m) - window <= j <= i + max(0, m - n) + window``:
    the band around the diagonal, widened by the length difference so that a warping path from
    ``(0, 0)`` to ``(n - 1, m - 1)`` always exists.
    """
    lo = np.zeros(n, dtype=np.int64)
    hi = np.full(n, m - 1, dtype=np.int64)
    if window >= 0:
        below = max(0, n - m) + window
        above = max(0, m - n) + window
        for i in range(n):
            lo[i] = max(0, i - below)
            hi[i] = min(m - 1, i + above)
    return lo, hi


@njit(cache=True, fastmath=False)
def _row_costs(a, i, bT, lo, hi, c):  # pragma: no cover - compiled
    """``c[j] = ||a[i] - b[j]||`` for ``j`` in ``[lo, hi]``.

    The loops run over slices indexed from 0 so that LLVM can vectorise them (a loop from a
    possibly negative ``lo`` keeps numba's wrap-around index check and stays scalar).
    """
    d = a.shape[1]
    d4 = d - d % 4
    cc = c[lo : hi + 1]
    L = cc.shape[0]
    for j in range(L):
        cc[j] = 0.0
    # four entries per pass, added in the order k = 0, 1, 2, ... (as every other kernel)
    for k in range(0, d4, 4):
        a0 = a[i, k]
        a1 = a[i, k + 1]
        a2 = a[i, k + 2]
        a3 = a[i, k + 3]
        b0 = bT[k, lo : hi + 1]
        b1 = bT[k + 1, lo : hi + 1]
        b2 = bT[k + 2, lo : hi + 1]
        b3 = bT[k + 3, lo : hi + 1]
        for j in range(L):
            t0 = a0 - b0[j]
            t1 = a1 - b1[j]
            t2 = a2 - b2[j]
            t3 = a3 - b3[j]
            cc[j] = (((cc[j] + t0 * t0) + t1 * t1) + t2 * t2) + t3 * t3
    for k in range(d4, d):
        aik = a[i, k]
        bk = bT[k, lo : hi + 1]
        for j in range(L):
            t = aik - bk[j]
            cc[j] += t * t
    for j in range(L):
        cc[j] = np.sqrt(cc[j])


@njit(cache=True, fastmath=False)
def _dtw_cost_exact(a, bT):  # pragma: no cover - compiled
    """Exact (unwindowed) DTW cost, two rows at a time.

    The recursion along a row is a serial chain (each cell needs its left neighbour), so one
    row at a time is latency-bound. Rows ``i`` and ``i + 1`` are computed in the same pass over
    ``j``; cell ``(i + 1, j)`` only waits for ``(i, j)``, so the out-of-order core overlaps the two
    chains. The arithmetic is the same as row by row, so the result is bit-identical.
    """
    n = a.shape[0]
    m = bT.shape[1]
    prev = np.empty(m)
    r0 = np.empty(m)
    r1 = np.empty(m)
    c0 = np.empty(m)
    c1 = np.empty(m)
    _row_costs(a, 0, bT, 0, m - 1, c0)
    acc = 0.0
    for j in range(m):
        acc += c0[j]
        prev[j] = acc
    i = 1
    while i + 1 < n:
        _row_costs(a, i, bT, 0, m - 1, c0)
        _row_costs(a, i + 1, bT, 0, m - 1, c1)
        x = c0[0] + prev[0]
        r0[0] = x
        y = c1[0] + x
        r1[0] = y
        for j in range(1, m):
            xl = x
            best = prev[j - 1]
            up = prev[j]
            if up < best:
                best = up
            if xl < best:
                best = xl
            x = c0[j] + best
            r0[j] = x
            best = xl
            if x < best:
                best = x
            if y < best:
                best = y
            y = c1[j] + best
            r1[j] = y
        prev, r1 = r1, prev
        i += 2
    if i < n:
        _row_costs(a, i, bT, 0, m - 1, c0)
        x = c0[0] + prev[0]
        r0[0] = x
        for j in range(1, m):
            best = prev[j - 1]
            up = prev[j]
            if up < best:
                best = up
            if x < best:
                best = x
            x = c0[j] + best
        prev[m - 1] = x
    return prev[m - 1]


@njit(cache=True, fastmath=False)
def dtw_cost(a, bT, window):  # pragma: no cover - compiled
    """DTW cost of ``a: (n, d)`` against ``b = bT.T: (m, d)``, two rows of memory."""
    n = a.shape[0]
    m = bT.shape[1]
    if window < 0 or window >= max(n, m):
        return _dtw_cost_exact(a, bT)
    lo_arr, hi_arr = band(n, m, window)
    prev = np.full(m, np.inf)
    cur = np.full(m, np.inf)
    c = np.empty(m)
    for i in range(n):
        lo = lo_arr[i]
        hi = hi_arr[i]
        _row_costs(a, i, bT, lo, hi, c)
        if i == 0:
            acc = 0.0
            for j in range(lo, hi + 1):
                acc += c[j]
                cur[j] = acc
        else:
            left = np.inf
            for j in range(lo, hi + 1):
                best = prev[j]
                if j > 0 and prev[j - 1] < best:
                    best = prev[j - 1]
                if left < best:
                    best = left
                left = c[j] + best
                cur[j] = left
        # No cleanup of the swapped buffer is needed: the next row reads columns lo[i+1] - 1 ..
        # hi[i+1] of this one; once lo > 0 it grows by exactly one per row, so lo[i+1] - 1 = lo[i]
        # is inside this row's band, and columns right of hi[i] were never written in this
        # buffer (hi only grows) and are still inf.
        prev, cur = cur, prev
    return prev[m - 1]


@njit(cache=True, fastmath=False)
def dtw_matrix(a, bT, window):  # pragma: no cover - compiled
    """Accumulated cost matrix ``D: (n, m)`` (``inf`` outside the band)."""
    n = a.shape[0]
    m = bT.shape[1]
    lo_arr, hi_arr = band(n, m, window)
    D = np.full((n, m), np.inf)
    c = np.empty(m)
    for i in range(n):
        lo = lo_arr[i]
        hi = hi_arr[i]
        _row_costs(a, i, bT, lo, hi, c)
        if i == 0:
            acc = 0.0
            for j in range(lo, hi + 1):
                acc += c[j]
                D[0, j] = acc
        else:
            left = np.inf
            for j in range(lo, hi + 1):
                best = D[i - 1, j]
                if j > 0 and D[i - 1, j - 1] < best:
                    best = D[i - 1, j - 1]
                if left < best:
                    best = left
                left = c[j] + best
                D[i, j] = left
    return D


@njit(cache=True, fastmath=False)
def backtrack(D, i_end, j_end):  # pragma: no cover - compiled
    """Optimal warping path ending at ``(i_end, j_end)``, as an int64 array ``(L, 2)`` from
    ``(0, 0)``. Tie order: diagonal, up, left."""
    path = np.empty((i_end + j_end + 1, 2), dtype=np.int64)
    i = i_end
    j = j_end
    L = 0
    path[L, 0] = i
    path[L, 1] = j
    L += 1
    while i > 0 or j > 0:
        if i == 0:
            j -= 1
        elif j == 0:
            i -= 1
        else:
            dg = D[i - 1, j - 1]
            up = D[i - 1, j]
            lf = D[i, j - 1]
            if dg <= up and dg <= lf:
                i -= 1
                j -= 1
            elif up <= lf:
                i -= 1
            else:
                j -= 1
        path[L, 0] = i
        path[L, 1] = j
        L += 1
    return path[:L][::-1].copy()


@njit(cache=True, fastmath=False)
def _block_row_costs(A, i, bT, c):  # pragma: no cover - compiled
    """``c[j, q] = ||A[i, :, q] - b[j]||`` for a block ``A: (n, d, B)``, ``c: (m, B)``.

    The block width is read from the array (not a compile-time constant), so LLVM vectorises the
    ``q`` loops instead of unrolling them into scalar code.
    """
    d = A.shape[1]
    B = A.shape[2]
    m = bT.shape[1]
    d4 = d - d % 4
    for j in range(m):
        cj = c[j]
        for q in range(B):
            cj[q] = 0.0
        # four entries per pass, added in the same order k = 0, 1, 2, ... as the scalar kernels
        for k in range(0, d4, 4):
            a0 = A[i, k]
            a1 = A[i, k + 1]
            a2 = A[i, k + 2]
            a3 = A[i, k + 3]
            b0 = bT[k, j]
            b1 = bT[k + 1, j]
            b2 = bT[k + 2, j]
            b3 = bT[k + 3, j]
            for q in range(B):
                t0 = a0[q] - b0
                t1 = a1[q] - b1
                t2 = a2[q] - b2
                t3 = a3[q] - b3
                cj[q] = (((cj[q] + t0 * t0) + t1 * t1) + t2 * t2) + t3 * t3
        for k in range(d4, d):
            aik = A[i, k]
            bkj = bT[k, j]
            for q in range(B):
                t = aik[q] - bkj
                cj[q] += t * t
        for q in range(B):
            cj[q] = np.sqrt(cj[q])


@njit(cache=True, fastmath=False)
def _block_dp_row(c, prev, cur):  # pragma: no cover - compiled
    """One row ``i > 0`` of the recursion for a block: ``cur[j, q]`` from ``prev`` and ``c``."""
    m = c.shape[0]
    B = c.shape[1]
    c0 = c[0]
    p0 = prev[0]
    r0 = cur[0]
    for q in range(B):
        r0[q] = c0[q] + p0[q]
    for j in range(1, m):
        cj = c[j]
        pd = prev[j - 1]
        pu = prev[j]
        rl = cur[j - 1]
        rj = cur[j]
        for q in range(B):
            best = pd[q]
            up = pu[q]
            if up < best:
                best = up
            lf = rl[q]
            if lf < best:
                best = lf
            rj[q] = cj[q] + best


@njit(cache=True, fastmath=False)
def _block_dp_row_coded(c, prev, cur, code):  # pragma: no cover - compiled
    """As :func:`_block_dp_row`, also recording the chosen predecessor of each cell in
    ``code: (m, B)``: 0 diagonal, 1 up ``(i-1, j)``, 2 left ``(i, j-1)``.

    The tie order (diagonal, up, left) is that of :func:`backtrack`. All loads are unconditional
    and the code is a float so that the loop stays branch-free and vectorises.
    """
    m = c.shape[0]
    B = c.shape[1]
    c0 = c[0]
    p0 = prev[0]
    r0 = cur[0]
    k0 = code[0]
    for q in range(B):
        r0[q] = c0[q] + p0[q]
        k0[q] = 1.0
    for j in range(1, m):
        cj = c[j]
        pd = prev[j - 1]
        pu = prev[j]
        rl = cur[j - 1]
        rj = cur[j]
        kj = code[j]
        for q in range(B):
            dg = pd[q]
            up = pu[q]
            lf = rl[q]
            best = dg
            if up < best:
                best = up
            if lf < best:
                best = lf
            rj[q] = cj[q] + best
            k = 2.0
            if up == best:
                k = 1.0
            if dg == best:
                k = 0.0
            kj[q] = k


@njit(cache=True, fastmath=False)
def _advance_from_codes(codes, q, first, i_end, j_end):  # pragma: no cover - compiled
    """Walk the recorded choices of candidate ``q`` back from ``(i_end, j_end)`` to row
    ``first``; the column where the walk enters that row is the largest one matched to it."""
    i = i_end
    j = j_end
    while i > first:
        if j == 0:
            i -= 1
            continue
        k = codes[i, j, q]
        if k == 0.0:
            i -= 1
            j -= 1
        elif k == 1.0:
            i -= 1
        else:
            j -= 1
    return j


@njit(cache=True, fastmath=False)
def _batched_block(cands, bT, first, want_adv, cost_out, adv_out, p0, width):  # pragma: no cover
    """Candidates ``p0 .. p0 + width - 1`` (clipped to ``P``) of :func:`batched_kernel`."""
    P, n, d = cands.shape
    m = bT.shape[1]
    nb = min(P, p0 + width) - p0
    A = np.zeros((n, d, width))  # the block, candidates last
    for i in range(n):
        for k in range(d):
            Aik = A[i, k]
            for q in range(nb):
                Aik[q] = cands[p0 + q, i, k]
    c = np.empty((m, width))
    prev = np.empty((m, width))
    cur = np.empty((m, width))
    codes = np.empty((n if want_adv else 1, m, width))
    for i in range(n):
        _block_row_costs(A, i, bT, c)
        if i == 0:
            for q in range(width):
                cur[0, q] = c[0, q]
            for j in range(1, m):
                for q in range(width):
                    cur[j, q] = c[j, q] + cur[j - 1, q]
        elif want_adv:
            _block_dp_row_coded(c, prev, cur, codes[i])
        else:
            _block_dp_row(c, prev, cur)
        prev, cur = cur, prev
    for q in range(nb):
        cost_out[p0 + q] = prev[m - 1, q]
        if want_adv:
            adv_out[p0 + q] = _advance_from_codes(codes, q, first, n - 1, m - 2)


@njit(cache=True, fastmath=False)
def batched_kernel(cands, bT, first, want_adv, cost_out, adv_out):  # pragma: no cover - compiled
    """DTW cost of each ``cands[p]: (n, d)`` against ``bT.T: (m, d)``, and its progression.

    Candidates are processed in blocks of ``BLOCK`` with the block index innermost, so the cell
    costs and the recursion vectorise across candidates.

    For the progression, the recursion records each cell's chosen predecessor, and the path is
    walked back from ``(n - 1, m - 2)`` to row ``first``. The accumulated costs of the first
    ``m - 1`` columns are exactly those of the problem against ``b[:m - 1]`` (the segment without
    its final state), so this is the optimal path against the shortened segment, found in the
    same pass as the cost against the full one.

    Args:
        cands: ``(P, n, d)`` float64.
        bT: ``(d, m)`` float64, the transposed reference.
        first: row of the first planned state.
        want_adv: whether to track the progression (``m >= 2`` required then).
        cost_out: ``(P,)`` float64, written.
        adv_out: ``(P,)`` int64, written when ``want_adv``.
    """
    P = cands.shape[0]
    width = min(BLOCK, P)
    for p0 in range(0, P, width):
        _batched_block(cands, bT, first, want_adv, cost_out, adv_out, p0, width)


@njit(cache=True, fastmath=False, parallel=True)
def batched_kernel_parallel(cands, bT, first, want_adv, cost_out, adv_out):  # pragma: no cover
    """:func:`batched_kernel` with the blocks spread over numba's threads."""
    P = cands.shape[0]
    width = min(BLOCK, P)
    nblk = (P + width - 1) // width
    for blk in prange(nblk):
        _batched_block(cands, bT, first, want_adv, cost_out, adv_out, blk * width, width)
