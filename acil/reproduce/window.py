"""A time limit for one call of a grid: start only the cells that fit in the time left.

A grid on a machine that lives for a fixed time (a batch job's wall-clock limit, a lent or
preemptible machine) gains nothing from a cell it starts but cannot finish there, unless the
folder holding its checkpoint outlives the machine. With ``--time-limit``, a call of ``acil
reproduce`` starts a cell only while its expected remaining wall clock (its cost estimate,
times the share of its budget its checkpoint has not yet done) fits in what is left of the
limit; the others are *deferred* to a later call, and so is every cell that reads a deferred
one. Estimates made on other machines can be several times off, so a call scales them by
the speed it measures on the cells it finishes (:class:`SpeedRecord`). :func:`simulate`
plays the same rule forward on the estimates for ``--plan``.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence

from acgym.errors import ACILError

_UNITS = {"h": 60.0, "m": 1.0, "min": 1.0, "s": 1 / 60}
_PART = re.compile(r"(\d+(?:\.\d+)?)(h|min|m|s)")


def parse_duration(text: str) -> float:
    """Minutes in ``text``: ``"150"`` or ``"150m"`` (minutes), ``"2.5h"``, ``"2h30m"``,
    ``"90s"``.

    Raises:
        ACILError: anything else, or a duration that is not positive.
    """
    spec = str(text).strip().lower().replace(" ", "")
    try:
        minutes = float(spec)
    except ValueError:
        parts = _PART.findall(spec)
        if not parts or "".join(n + u for n, u in parts) != spec:
            raise ACILError(f"--time-limit {text!r} is not a duration; write e.g. 150m, 2.5h "
                            "or 2h30m (a bare number is minutes)") from None
        minutes = sum(float(n) * _UNITS[u] for n, u in parts)
    if not minutes > 0:
        raise ACILError(f"--time-limit {text!r} must be positive")
    return minutes


class SpeedRecord:
    """Ratios of measured wall clock to estimate, by group (e.g. ``("learner", "gail")`` and
    ``("learner",)``): :meth:`factor` is the largest ratio of the first group that has one,
    so that an estimate is scaled by the slowest cell of its kind seen so far, never by a
    faster kind's (a DTWIL cell and a learner cell can be off by different factors)."""

    def __init__(self):
        self._ratios: dict[tuple, list[float]] = {}

    def record(self, groups: Sequence[tuple], ratio: float) -> None:
        for group in groups:
            self._ratios.setdefault(group, []).append(float(ratio))

    def factor(self, groups: Sequence[tuple], default: float = 1.0) -> float:
        for group in groups:
            if self._ratios.get(group):
                return max(self._ratios[group])
        return default


def simulate(cells: Sequence, minutes: dict, needs: Callable, finished: set, workers: int,
             limit: float) -> tuple[list, list]:
    """The cells a call would start within ``limit`` minutes on ``workers`` workers, if every
    cell took its estimate, by the scheduler's rule: free workers take the first cell in plan
    order whose input is finished; such a cell starts only if its estimate fits in the time
    left, else it is deferred with everything that reads it; a cell whose input still runs
    waits for it.

    Args:
        cells: the unfinished cells in plan order.
        minutes: cell -> its expected remaining wall clock (None: unknown, never fits).
        needs: cell -> the cell it reads, or None.
        finished: cells finished before the call.

    Returns:
        ``(started, deferred)``, both in plan order.
    """
    pending, done = list(cells), set(finished)
    running: list[tuple[float, object]] = []  # (end time, cell)
    started, deferred = [], set()
    now = 0.0
    while True:
        progressed = True
        while progressed and len(running) < workers:
            progressed = False
            for cell in list(pending):
                need = needs(cell)
                if need in deferred:
                    pending.remove(cell)
                    deferred.add(cell)
                    continue
                if need is not None and need not in done:
                    continue
                pending.remove(cell)
                cost = minutes.get(cell)
                if cost is None or cost > limit - now:
                    deferred.add(cell)
                    continue
                running.append((now + cost, cell))
                started.append(cell)
                progressed = True
                break
        if not running:
            break
        running.sort(key=lambda item: item[0])
        now, cell = running.pop(0)
        done.add(cell)
    order = {c: i for i, c in enumerate(cells)}
    return (sorted(started, key=order.get),
            sorted(deferred | set(pending), key=order.get))
