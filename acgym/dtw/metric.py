"""The ``d_dtw`` evaluation metric (definition in ``docs/metrics.md``).

    d_dtw(tau; D_e) = min_i DTW(N(tau[:, I]), N(tau_i[:, I]))

* ``DTW`` is :func:`acgym.dtw.dtw`: the sum of Euclidean distances along the optimal warping path
  (exact, no window unless asked), not divided by any length;
* ``N`` is a :class:`~acgym.dtw.MinMaxNormalizer` fit on every state of every expert demo
  ``tau_1..tau_N`` (restricted to ``I``), the same for every method evaluated on a task;
* ``I`` is the selection of observation entries (default: all);
* the minimum is over the demos (the nearest expert demonstration).

:func:`expert_floor` reports the same quantity for each demo against the other demos.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from acgym.dtw._validate import as_sequence, check_window
from acgym.dtw.core import dtw
from acgym.dtw.normalize import MinMaxNormalizer
from acgym.errors import InvalidActionError

Indices = Sequence[int] | np.ndarray | slice | None


def _trajectories(trajs: Any, name: str) -> list[np.ndarray]:
    if isinstance(trajs, np.ndarray) and trajs.ndim == 2:
        raise InvalidActionError(
            f"{name} must be a sequence of (T_i, d) arrays (or one (N, T, d) array), got a "
            f"single array of shape {trajs.shape}; wrap it in a list"
        )
    if isinstance(trajs, np.ndarray) and trajs.ndim == 3:
        trajs = list(trajs)
    if not isinstance(trajs, Sequence) or len(trajs) == 0:
        raise InvalidActionError(
            f"{name} must be a non-empty sequence of (T_i, d) arrays, got {type(trajs).__name__}"
        )
    out = [as_sequence(t, f"{name}[{k}]") for k, t in enumerate(trajs)]
    dims = {t.shape[1] for t in out}
    if len(dims) != 1:
        raise InvalidActionError(f"{name} have different state dimensions: {sorted(dims)}")
    return out


def _select(x: np.ndarray, indices: Indices, name: str) -> np.ndarray:
    if indices is None:
        return x
    if isinstance(indices, slice):
        sel = x[:, indices]
    else:
        idx = np.asarray(indices)
        if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer):
            raise InvalidActionError(
                f"indices must be a non-empty 1-D sequence of ints or a slice, got {indices!r}"
            )
        if idx.min() < -x.shape[1] or idx.max() >= x.shape[1]:
            raise InvalidActionError(
                f"indices {idx.tolist()} out of range for {name} with d = {x.shape[1]}"
            )
        sel = x[:, idx]
    if sel.shape[1] == 0:
        raise InvalidActionError(f"indices {indices!r} select no entries of {name}")
    return np.ascontiguousarray(sel)


def metric_normalizer(expert_trajectories: Any, indices: Indices = None) -> MinMaxNormalizer:
    """The normaliser of ``d_dtw``: min-max over all states of all expert demos.

    Args:
        expert_trajectories: sequence of ``(T_i, d)`` expert observation sequences.
        indices: observation entries to use (default all).
    """
    demos = _trajectories(expert_trajectories, "expert_trajectories")
    return MinMaxNormalizer.fit([_select(e, indices, "expert_trajectories") for e in demos])


def _prepare(
    expert_trajectories: Any, indices: Indices, normalizer: MinMaxNormalizer | None
) -> tuple[list[np.ndarray], MinMaxNormalizer]:
    demos = [
        _select(e, indices, "expert_trajectories")
        for e in _trajectories(expert_trajectories, "expert_trajectories")
    ]
    if normalizer is None:
        normalizer = MinMaxNormalizer.fit(demos)
    elif normalizer.dim != demos[0].shape[1]:
        raise InvalidActionError(
            f"normalizer has dim {normalizer.dim} but the selected expert states have "
            f"{demos[0].shape[1]} entries"
        )
    return [normalizer.transform(e) for e in demos], normalizer


def _costs(z: np.ndarray, demos_z: list[np.ndarray], window: int | None, per_step: bool):
    costs = np.array([dtw(z, e, window=window) for e in demos_z])
    if per_step:
        costs = costs / np.array([len(e) for e in demos_z], dtype=np.float64)
    return costs


def dtw_to_demos(
    rollout_states: Any,
    expert_trajectories: Any,
    *,
    indices: Indices = None,
    normalizer: MinMaxNormalizer | None = None,
    per_step: bool = False,
    window: int | None = None,
) -> np.ndarray:
    """DTW of one rollout against each expert demo, on normalised states: ``(N,)``.

    Args: as :func:`d_dtw`.
    """
    check_window(window)
    demos_z, normalizer = _prepare(expert_trajectories, indices, normalizer)
    x = _select(as_sequence(rollout_states, "rollout_states"), indices, "rollout_states")
    if x.shape[1] != normalizer.dim:
        raise InvalidActionError(
            f"rollout_states has {x.shape[1]} selected entries, expert demos have {normalizer.dim}"
        )
    return _costs(normalizer.transform(x), demos_z, window, per_step)


def d_dtw(
    rollout_states: Any,
    expert_trajectories: Any,
    *,
    indices: Indices = None,
    normalizer: MinMaxNormalizer | None = None,
    per_step: bool = False,
    window: int | None = None,
) -> float:
    """``d_dtw`` of one rollout: DTW to the nearest expert demo on min-max normalised states.

    Args:
        rollout_states: ``(T, d)`` observations of one rollout, from the initial observation to
            the final one (``T`` = steps + 1).
        expert_trajectories: sequence of ``(T_i, d)`` expert observation sequences (or one
            ``(N, T, d)`` array).
        indices: observation entries used (default all), applied to rollouts and demos alike.
        normalizer: the normaliser to use; default :func:`metric_normalizer` of the demos
            (pass it when evaluating many rollouts to fit it once; it must match ``indices``).
        per_step: divide each demo's DTW by that demo's number of states before the minimum.
            Off by default: the reported metric is the raw DTW cost.
        window: Sakoe-Chiba band; None (default) for exact DTW.

    Returns:
        ``min_i DTW(N(rollout[:, I]), N(demo_i[:, I]))``.
    """
    return float(
        dtw_to_demos(
            rollout_states,
            expert_trajectories,
            indices=indices,
            normalizer=normalizer,
            per_step=per_step,
            window=window,
        ).min()
    )


def d_dtw_rollouts(
    rollouts: Any,
    expert_trajectories: Any,
    *,
    indices: Indices = None,
    normalizer: MinMaxNormalizer | None = None,
    per_step: bool = False,
    window: int | None = None,
) -> np.ndarray:
    """:func:`d_dtw` of each of several rollouts: ``(K,)``; report the mean over rollouts.

    The other arguments are those of :func:`d_dtw`.

    Args:
        rollouts: sequence of ``(T_k, d)`` rollout observation sequences.
    """
    check_window(window)
    rolls = _trajectories(rollouts, "rollouts")
    demos_z, normalizer = _prepare(expert_trajectories, indices, normalizer)
    out = np.empty(len(rolls))
    for k, r in enumerate(rolls):
        x = _select(r, indices, f"rollouts[{k}]")
        if x.shape[1] != normalizer.dim:
            raise InvalidActionError(
                f"rollouts[{k}] has {x.shape[1]} selected entries, expert demos have "
                f"{normalizer.dim}"
            )
        out[k] = _costs(normalizer.transform(x), demos_z, window, per_step).min()
    return out


def expert_floor(
    expert_trajectories: Any,
    *,
    indices: Indices = None,
    normalizer: MinMaxNormalizer | None = None,
    per_step: bool = False,
    window: int | None = None,
) -> np.ndarray:
    """Leave-one-out ``d_dtw`` of each expert demo against the other demos: ``(N,)``.

    Demo ``i`` is scored exactly as a rollout would be (same normaliser, fit on all ``N``
    demos, demo ``i`` included), with the nearest demo taken over ``j != i``. Its mean is the
    level an imitator that behaves like another expert demo would reach. The other arguments
    are those of :func:`d_dtw`.

    Args:
        expert_trajectories: sequence of ``N >= 2`` ``(T_i, d)`` expert observation sequences.

    Raises:
        InvalidActionError: fewer than two demos.
    """
    check_window(window)
    demos_z, _ = _prepare(expert_trajectories, indices, normalizer)
    N = len(demos_z)
    if N < 2:
        raise InvalidActionError(f"expert_floor needs at least 2 demos, got {N}")
    pair = np.full((N, N), np.inf)
    for i in range(N):
        for j in range(i + 1, N):
            pair[i, j] = pair[j, i] = dtw(demos_z[i], demos_z[j], window=window)
    if per_step:
        pair = pair / np.array([len(e) for e in demos_z], dtype=np.float64)[None, :]
    return pair.min(axis=1)
