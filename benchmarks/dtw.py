"""Benchmark of acgym.dtw against dtaidistance, tslearn and a plain PyTorch loop.

Two cases, all timed in this one process, round-robin (each repetition runs every contender
once, so a burst of background load hits all of them alike), reported as medians and minimums
and as ratios to a named reference:

1. full DTW of two 1000 x 17 sequences: ``acgym.dtw.dtw`` against dtaidistance's C code
   (``dtw_ndim.distance_fast``) and tslearn (``tslearn.metrics.dtw``, numba). Both use the
   squared-Euclidean inner cost (and a square root of the total), so compare times, not values.
2. planning: 400 candidates of 31 states against 30 expert states (PETS-like population and
   horizon), ``acgym.dtw.batched_dtw`` with and without the progression, numba and torch,
   against a plain PyTorch anti-diagonal loop (cdist, then one advanced-indexing update per
   anti-diagonal of a (P, n+1, m+1) table). The torch contenders and the CPU (numba,
   dtaidistance) contenders run as two separate races, one after the other: torch's OpenMP
   threads spin on after each op and would slow down a numba call that follows them.

Run: ``python benchmarks/dtw.py`` (``--repeats 40`` for steadier numbers).
Targets on the 2-core CPU: full case no slower than dtaidistance, planning case under 2 ms.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import numpy as np
import torch

from acgym.dtw import batched_dtw, dtw


def plain_torch_dtw(cands: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Reference: a straightforward PyTorch anti-diagonal DTW, ``(P, n, d)`` vs ``(m, d)``."""
    P, n, d = cands.shape
    m = ref.shape[0]
    with torch.no_grad():
        C = torch.cdist(cands, ref.expand(P, m, d))
        R = torch.full((P, n + 1, m + 1), float("inf"), dtype=cands.dtype)
        R[:, 0, 0] = 0.0
        for k in range(2, n + m + 1):
            i = torch.arange(max(1, k - m), min(n, k - 1) + 1)
            j = k - i
            best = torch.minimum(torch.minimum(R[:, i - 1, j - 1], R[:, i - 1, j]), R[:, i, j - 1])
            R[:, i, j] = C[:, i - 1, j - 1] + best
        return R[:, n, m]


def race(contenders: dict[str, Callable[[], object]], repeats: int) -> dict[str, np.ndarray]:
    """Run every contender once per repetition (after one warm-up call); seconds per call."""
    for f in contenders.values():
        f()
    times = {k: [] for k in contenders}
    for _ in range(repeats):
        for k, f in contenders.items():
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    return {k: np.asarray(v) for k, v in times.items()}


def report(title: str, times: dict[str, np.ndarray], reference: str) -> None:
    ref_med = np.median(times[reference])
    ref_min = np.min(times[reference])
    print(f"\n{title}  (ratio = time / time of {reference}; < 1 is faster)")
    print(
        f"  {'contender':<42} {'median ms':>10} {'min ms':>9} {'ratio med':>10} {'ratio min':>10}"
    )
    for k, v in times.items():
        med, mn = np.median(v), np.min(v)
        print(
            f"  {k:<42} {med * 1e3:>10.3f} {mn * 1e3:>9.3f} {med / ref_med:>10.2f} "
            f"{mn / ref_min:>10.2f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=25)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    from dtaidistance import dtw_ndim
    from tslearn.metrics import dtw as tslearn_dtw

    rng = np.random.default_rng(args.seed)
    print(
        f"cpus={os.cpu_count()} load={os.getloadavg()[0]:.2f} torch threads="
        f"{torch.get_num_threads()} cuda={torch.cuda.is_available()}"
    )

    # ---- 1. full DTW, 1000 x 17 ----
    a = rng.normal(size=(1000, 17))
    b = rng.normal(size=(1000, 17))
    full = race(
        {
            "dtaidistance dtw_ndim.distance_fast (C)": lambda: dtw_ndim.distance_fast(a, b),
            "tslearn metrics.dtw": lambda: tslearn_dtw(a, b),
            "acgym dtw (exact)": lambda: dtw(a, b),
            "acgym dtw (window=50)": lambda: dtw(a, b, window=50),
        },
        args.repeats,
    )
    report("full DTW, two 1000 x 17 sequences", full, "dtaidistance dtw_ndim.distance_fast (C)")

    # ---- 2. planning, 400 x 31 x 17 against 30 x 17 ----
    cands = rng.normal(size=(400, 31, 17))
    ref = rng.normal(size=(30, 17))
    cands_t = torch.tensor(cands)
    ref_t = torch.tensor(ref)
    expected = batched_dtw(cands, ref)
    np.testing.assert_allclose(plain_torch_dtw(cands_t, ref_t).numpy(), expected, rtol=1e-6)
    np.testing.assert_allclose(batched_dtw(cands_t, ref_t).numpy(), expected, rtol=1e-9)
    numba_contenders = {
        "acgym batched_dtw numba": lambda: batched_dtw(cands, ref),
        "acgym batched_dtw numba + progression": lambda: batched_dtw(
            cands, ref, return_progression=True
        ),
        "acgym batched_dtw numba parallel + progr.": lambda: batched_dtw(
            cands, ref, return_progression=True, parallel=True
        ),
        "dtaidistance, loop of 400 distance_fast": lambda: [
            dtw_ndim.distance_fast(c, ref) for c in cands
        ],
    }
    torch_contenders = {
        "plain torch anti-diagonal loop": lambda: plain_torch_dtw(cands_t, ref_t),
        "acgym batched_dtw torch (CPU)": lambda: batched_dtw(cands_t, ref_t),
        "acgym batched_dtw torch (CPU) + progr.": lambda: batched_dtw(
            cands_t, ref_t, return_progression=True
        ),
    }
    if torch.cuda.is_available():
        cands_c = cands_t.cuda()
        ref_c = ref_t.cuda()

        def on_cuda():
            out = batched_dtw(cands_c, ref_c, return_progression=True)
            torch.cuda.synchronize()
            return out

        torch_contenders["acgym batched_dtw torch (CUDA) + progr."] = on_cuda
    # Two races: torch's OpenMP threads keep spinning for a while after each op and, on two
    # shared cores, slow down whatever runs right after them; numba contenders race each other.
    plan = race(torch_contenders, args.repeats * 2)
    plan.update(race(numba_contenders, args.repeats * 4))
    report(
        "planning, 400 candidates x 31 states vs 30 expert states (d = 17)",
        plan,
        "plain torch anti-diagonal loop",
    )
    target = np.median(plan["acgym batched_dtw numba + progression"]) * 1e3
    print(f"\n  numba cost + progression: median {target:.3f} ms (target < 2 ms)")


if __name__ == "__main__":
    main()
