"""DTW cost, warping path, batched DTW for planning, and DTWIL's progression.

All functions use the paper's definition (Section "DTW"): for ``a: (n, d)`` and ``b: (m, d)``,
the ground cost is the Euclidean distance ``||a[i] - b[j]||_2`` and

    D[i, j] = ||a[i] - b[j]|| + min(D[i-1, j-1], D[i-1, j], D[i, j-1]),   D[0, 0] = ||a[0] - b[0]||,

so that ``dtw(a, b) = D[n-1, m-1]`` is the minimum over warping paths from ``(0, 0)`` to
``(n-1, m-1)`` with moves right, down and diagonal of the sum of ground costs along the path.
No squaring, no square root of the total, no division by the length.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from acgym.dtw import _numba
from acgym.dtw._validate import (
    as_batch,
    as_sequence,
    check_first,
    check_same_dim,
    check_tensor_batch,
    check_window,
    is_tensor,
)
from acgym.errors import InvalidActionError

Backend = Literal["numba", "torch"]


def dtw(a: Any, b: Any, window: int | None = None) -> float:
    """DTW distance between two state sequences.

    Args:
        a: ``(n, d)`` first sequence.
        b: ``(m, d)`` second sequence.
        window: Sakoe-Chiba band half-width, or None for exact DTW. Cell ``(i, j)`` is allowed
            iff ``i - max(0, n-m) - window <= j <= i + max(0, m-n) + window``, i.e. the band
            around the diagonal widened by the length difference, so a path always exists;
            ``window=0`` is the narrowest such band, ``window >= max(n, m)`` is exact DTW.

    Returns:
        The DTW cost ``D[n-1, m-1]`` (a sum of Euclidean distances).

    Raises:
        InvalidActionError: a sequence is not 2-D, is empty, has NaN/inf, the state dimensions
            differ, or the window is negative.

    Example:
        >>> import numpy as np
        >>> from acgym.dtw import dtw
        >>> dtw(np.array([[0.0], [1.0], [2.0]]), np.array([[0.0], [2.0]]))
        1.0
    """
    a = as_sequence(a, "a")
    b = as_sequence(b, "b")
    check_same_dim(a.shape[1], b.shape[1], "a", "b")
    w = check_window(window)
    return float(_numba.dtw_cost(a, np.ascontiguousarray(b.T), w))


def dtw_path(a: Any, b: Any, window: int | None = None) -> tuple[float, np.ndarray]:
    """DTW distance and an optimal warping path.

    Args:
        a: ``(n, d)`` first sequence.
        b: ``(m, d)`` second sequence.
        window: Sakoe-Chiba band as in :func:`dtw`; None for exact DTW.

    Returns:
        ``(cost, path)`` where ``path: (L, 2)`` int64 holds the matched index pairs ``(i, j)``
        from ``(0, 0)`` to ``(n-1, m-1)``, each step ``(+1, 0)``, ``(0, +1)`` or ``(+1, +1)``,
        and ``cost`` equals the sum of ``||a[i] - b[j]||`` over the path. Among equally cheap
        paths the one found by backtracking with the preference diagonal, then ``(i-1, j)``,
        then ``(i, j-1)`` is returned.

    Raises:
        InvalidActionError: as :func:`dtw`.
    """
    a = as_sequence(a, "a")
    b = as_sequence(b, "b")
    check_same_dim(a.shape[1], b.shape[1], "a", "b")
    w = check_window(window)
    D = _numba.dtw_matrix(a, np.ascontiguousarray(b.T), w)
    n, m = D.shape
    path = _numba.backtrack(D, n - 1, m - 1)
    return float(D[n - 1, m - 1]), path


def _resolve_backend(candidates: Any, backend: Backend | None) -> Backend:
    if backend is None:
        return "torch" if is_tensor(candidates) else "numba"
    if backend not in ("numba", "torch"):
        raise InvalidActionError(f"backend must be 'numba', 'torch' or None, got {backend!r}")
    return backend


def batched_dtw(
    candidates: Any,
    reference: Any,
    *,
    return_progression: bool = False,
    first: int = 0,
    backend: Backend | None = None,
    parallel: bool = False,
) -> Any:
    """DTW cost of every candidate sequence against one reference, for planning.

    The numba backend (default for numpy input) runs blocks of candidates on the CPU
    in float64. The torch backend (default for tensor input) runs an anti-diagonal wavefront on
    the tensor's device in its dtype. Results have the input's type: numpy arrays for numpy
    input, tensors on the candidates' device for tensor input.

    Args:
        candidates: ``(P, n, d)`` planned state sequences (e.g. normalised).
        reference: ``(m, d)`` expert segment (normalised the same way).
        return_progression: also return :func:`progression` of each candidate, computed from
            the same recursion at no extra pass (the segment's final state excluded).
        first: index in each candidate of the first planned state (see :func:`progression`).
        backend: ``"numba"``, ``"torch"`` or None (by the type of ``candidates``).
        parallel: numba only: spread blocks of candidates over numba's threads. Off by
            default: on a machine whose cores are busy with other work (training jobs), the
            threads wait for each other and a parallel call can be several times slower than
            a serial one; turn it on where cores are free.

    Returns:
        ``cost: (P,)`` float, or ``(cost, advance)`` with ``advance: (P,)`` int64 when
        ``return_progression``.

    Raises:
        InvalidActionError: bad shapes, NaN/inf, mismatched ``d``, ``first`` out of range.
    """
    backend = _resolve_backend(candidates, backend)
    if backend == "torch":
        return _batched_torch(candidates, reference, return_progression, first)
    if is_tensor(candidates):
        candidates = candidates.detach().cpu().numpy()
    cands = as_batch(candidates, "candidates")
    ref = as_sequence(reference, "reference")
    check_same_dim(cands.shape[2], ref.shape[1], "candidates", "reference")
    P, n, _ = cands.shape
    first = check_first(first, n)
    cost = np.empty(P)
    adv = np.zeros(P, dtype=np.int64)
    want = return_progression and ref.shape[0] >= 2
    kernel = _numba.batched_kernel_parallel if parallel else _numba.batched_kernel
    kernel(cands, np.ascontiguousarray(ref.T), first, want, cost, adv)
    return (cost, adv) if return_progression else cost


def _batched_torch(candidates: Any, reference: Any, want_adv: bool, first: int) -> Any:
    import torch

    from acgym.dtw._torch import batched_dtw_torch

    if not is_tensor(candidates):
        candidates = torch.as_tensor(as_batch(candidates, "candidates"))
    if not is_tensor(reference):
        reference = torch.as_tensor(as_sequence(reference, "reference"))
    check_tensor_batch(candidates, reference)
    reference = reference.to(device=candidates.device, dtype=candidates.dtype)
    first = check_first(first, candidates.shape[1])
    want = want_adv and reference.shape[0] >= 2
    cost, adv = batched_dtw_torch(candidates, reference, first, want)
    if not want_adv:
        return cost
    if adv is None:
        adv = torch.zeros(candidates.shape[0], dtype=torch.int64, device=candidates.device)
    return cost, adv


def progression(
    candidates: Any, segment: Any, *, first: int = 0, backend: Backend | None = None
) -> Any:
    """How many expert states the first planned state of each candidate advanced.

    This is DTWIL's progression update (paper, "Progression Management" and "Excluding the
    Final Expert State"). ``segment = s_e[t_pg : t_pg + H + 1]`` is the expert segment the planner
    aims at, ``segment[0]`` the expert state the agent is currently aligned with. The rule:

    1. drop the segment's final state, ``seg = segment[:-1]`` (so that a candidate of the
       segment's length cannot be matched strictly 1-to-1, which would advance ``t_pg`` even for
       an agent that barely moves);
    2. compute the optimal DTW warping path between the candidate and ``seg``;
    3. the advance is the largest expert index ``j`` that the path matches with the first
       planned state ``candidates[p, first]``: ``max{j : (first, j) on the path}``.

    So a first planned state that lags, matched only with ``segment[0]``, advances 0 (``t_pg``
    unchanged); one matched with the next expert state ``segment[1]`` advances 1 (``t_pg + 1``);
    one that already reached ``segment[2]`` advances 2. Paper Algorithm 2 adds at most 1 per
    step; clip with ``np.minimum(advance, 1)`` for that behaviour. Ties between equally cheap
    paths are broken as in :func:`dtw_path` (diagonal, then ``(i-1, j)``, then ``(i, j-1)``,
    backtracking from ``(n-1, m-2)``); exact ties only arise from repeated or equidistant states.
    With a one-state segment there is nothing to advance to and the result is 0.

    Args:
        candidates: ``(P, n, d)`` planned state sequences.
        segment: ``(m, d)`` expert segment including its final state (it is excluded here).
        first: index of the first planned state in each candidate: 0 when the candidates hold
            only the planned states ``s_1..s_H`` (default), 1 when they start with the current
            state ``s_0`` as in the paper's figure. The exclusion of the final state has its
            stated purpose (no 1-to-1 match of an equal-length candidate) with ``first=1``.
        backend: as in :func:`batched_dtw`.

    Returns:
        ``advance: (P,)`` int64 (numpy array, or a tensor on the candidates' device).

    Raises:
        InvalidActionError: as :func:`batched_dtw`.
    """
    _, adv = batched_dtw(candidates, segment, return_progression=True, first=first, backend=backend)
    return adv
