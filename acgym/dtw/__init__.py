"""Dynamic time warping for DTWIL: planning objective, progression, and the ``d_dtw`` metric.

Definitions follow the paper (Euclidean ground cost, moves right / down / diagonal, the sum of
ground costs along the optimal path); see ``docs/metrics.md``.

* :func:`dtw`, :func:`dtw_path`: one pair of sequences ``(n, d)`` and ``(m, d)`` (numba, CPU),
  with an optional Sakoe-Chiba window.
* :func:`batched_dtw`: ``(P, n, d)`` candidates against one ``(m, d)`` reference, numba for
  numpy input, torch (any device) for tensors; ``return_progression=True`` gives DTWIL's
  progression from the same pass.
* :func:`progression`: the progression alone.
* :class:`MinMaxNormalizer`: per-dimension min-max scaling by an expert range.
* :func:`d_dtw`, :func:`d_dtw_rollouts`, :func:`dtw_to_demos`, :func:`expert_floor`,
  :func:`metric_normalizer`: the evaluation metric.

Example:
    >>> import numpy as np
    >>> from acgym.dtw import MinMaxNormalizer, batched_dtw
    >>> expert = np.linspace(0.0, 1.0, 11)[:, None] * np.ones((1, 3))
    >>> norm = MinMaxNormalizer.fit(expert)
    >>> candidates = np.random.default_rng(0).normal(size=(8, 6, 3))
    >>> cost, advance = batched_dtw(norm(candidates), norm(expert[2:7]), return_progression=True)
    >>> cost.shape, advance.shape
    ((8,), (8,))
"""

from acgym.dtw.core import batched_dtw, dtw, dtw_path, progression
from acgym.dtw.metric import (
    d_dtw,
    d_dtw_rollouts,
    dtw_to_demos,
    expert_floor,
    metric_normalizer,
)
from acgym.dtw.normalize import MinMaxNormalizer

__all__ = [
    "MinMaxNormalizer",
    "batched_dtw",
    "d_dtw",
    "d_dtw_rollouts",
    "dtw",
    "dtw_path",
    "dtw_to_demos",
    "expert_floor",
    "metric_normalizer",
    "progression",
]
