"""Statistics for result tables: intervals of a difference of means over seeds.

:func:`bootstrap_mean_difference` is the interval the tables print beside a difference of two
methods' means; it uses :func:`scipy.stats.bootstrap` (percentile intervals, two independent
samples resampled separately). The hierarchical bootstrap over DTWIL runs and BC seeds within
them (``scripts/bc_seeds.py`` results) is :func:`acil.pooling.bootstrap_difference`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from acgym.errors import ACILError


def bootstrap_mean_difference(a: Sequence[float], b: Sequence[float], *, confidence: float = 0.95,
                              n_resamples: int = 10_000, seed: int = 0
                              ) -> tuple[float, float, float]:
    """``mean(a) - mean(b)`` and its percentile bootstrap interval.

    Args:
        a: ``(n_a,)`` scores of one method (e.g. one per seed).
        b: ``(n_b,)`` scores of the other.
        confidence: the interval's coverage.
        n_resamples: bootstrap resamples.
        seed: seeds the resampling (the interval is reproducible).

    Returns:
        ``(difference, low, high)``.

    Raises:
        ACILError: fewer than two values on a side, or a non-finite value.
    """
    from scipy.stats import bootstrap

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) < 2 or len(b) < 2:
        raise ACILError(f"a bootstrap interval needs >= 2 values per side, got {len(a)} and "
                        f"{len(b)}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ACILError("bootstrap_mean_difference: the scores must be finite")
    diff = float(a.mean() - b.mean())
    if np.ptp(a) == 0 and np.ptp(b) == 0:  # no spread: the interval is the point
        return diff, diff, diff

    def statistic(x, y, axis=-1):
        return np.mean(x, axis=axis) - np.mean(y, axis=axis)

    res = bootstrap((a, b), statistic, n_resamples=n_resamples, confidence_level=confidence,
                    method="percentile", vectorized=True,
                    rng=np.random.default_rng(seed))
    return diff, float(res.confidence_interval.low), float(res.confidence_interval.high)
