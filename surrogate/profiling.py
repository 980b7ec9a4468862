"""Where a DTWIL run's time goes: a phase timer that does nothing unless it is switched on.

The library marks its phases with ``with TIMER.phase("planning/model"): ...``; while the
module's :data:`TIMER` is off (always, unless a caller turns it on) ``phase`` hands back one
shared do-nothing context manager, so the marks cost a method call each and change nothing.
Switched on (:func:`profile`), each phase's time is taken with :func:`time.perf_counter`
and is *exclusive*: while a nested phase runs, its parent's clock stops, so the phases of a
run add up to the time spent inside them, never twice. The timer reads the clock only; it
draws no random numbers and touches no tensors, so a run gives the same results with it on
and off.

Besides seconds and calls per phase it keeps integer counters (:meth:`PhaseTimer.count`, e.g.
the CEM samples redrawn by rejection sampling) and events (:meth:`PhaseTimer.event`, e.g.
one per alignment episode with its data size and a snapshot of the phase totals, from which
a caller reads how the per-episode costs grow).

On a GPU the kernels run asynchronously, so phase times there say when the host waited, not
what each kernel cost; the timer is meant for CPU runs.

Example:
    >>> from surrogate.profiling import TIMER, profile
    >>> with profile() as timer:
    ...     with TIMER.phase("outer"):
    ...         with TIMER.phase("inner"):
    ...             pass
    >>> sorted(timer.seconds) == ["inner", "outer"] and timer.calls["inner"] == 1
    True
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import Any

from acgym.errors import ACILError

#: What :meth:`PhaseTimer.phase` returns while the timer is off (reusable, does nothing).
_NULL = contextlib.nullcontext()


class _Phase:
    """The context manager of one named phase (one per name, reused)."""

    __slots__ = ("timer", "name")

    def __init__(self, timer: PhaseTimer, name: str):
        self.timer, self.name = timer, name

    def __enter__(self) -> None:
        t = self.timer
        now = time.perf_counter()
        if t._stack:  # the parent's clock stops while this phase runs
            parent = t._stack[-1]
            t.seconds[parent] = t.seconds.get(parent, 0.0) + (now - t._since)
        t._stack.append(self.name)
        t.calls[self.name] = t.calls.get(self.name, 0) + 1
        t._since = now

    def __exit__(self, *exc) -> bool:
        t = self.timer
        now = time.perf_counter()
        name = t._stack.pop()
        t.seconds[name] = t.seconds.get(name, 0.0) + (now - t._since)
        t._since = now
        return False


class PhaseTimer:
    """Exclusive wall-clock seconds and call counts per named phase, plus counters and events.

    Phase names are free-form; ``"group/part"`` names let a report sum a group (the library
    uses ``planning/...``, ``fit/...``, ``env/...``, ``checkpoint``).

    Args:
        enabled: start switched on (default off: every method is a no-op).

    Attributes:
        seconds: phase -> exclusive seconds.
        calls: phase -> times entered.
        counters: name -> integer total of :meth:`count`.
        events: :meth:`event` records, in order.
    """

    def __init__(self, enabled: bool = False):
        self.enabled = enabled
        self._phases: dict[str, _Phase] = {}
        self.reset()

    def reset(self) -> None:
        """Forget every time, count and event (the on/off switch stays as it is)."""
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.counters: dict[str, int] = {}
        self.events: list[dict[str, Any]] = []
        self._stack: list[str] = []
        self._since = 0.0

    def phase(self, name: str):
        """A context manager that times its block as phase ``name`` (nothing while off)."""
        if not self.enabled:
            return _NULL
        ctx = self._phases.get(name)
        if ctx is None:
            ctx = self._phases[name] = _Phase(self, name)
        return ctx

    def count(self, name: str, n: int = 1) -> None:
        """Add ``n`` to counter ``name`` (nothing while off)."""
        if self.enabled:
            self.counters[name] = self.counters.get(name, 0) + int(n)

    def event(self, name: str, **fields: Any) -> None:
        """Record ``{"event": name, **fields, "seconds": {...}, "calls": {...}}`` with a copy
        of the phase totals so far (nothing while off)."""
        if self.enabled:
            self.events.append({"event": name, **fields, "seconds": dict(self.seconds),
                                "calls": dict(self.calls), "counters": dict(self.counters)})

    def total(self, prefix: str = "") -> float:
        """Seconds of every phase whose name starts with ``prefix`` (all phases by default)."""
        return sum(s for k, s in self.seconds.items() if k.startswith(prefix))


#: The timer the library's phase marks report to; off unless :func:`profile` turns it on.
TIMER = PhaseTimer()


@contextlib.contextmanager
def profile() -> Iterator[PhaseTimer]:
    """Switch :data:`TIMER` on (from zero) for the ``with`` block and yield it; it is off
    again afterwards and keeps what it measured."""
    if TIMER.enabled:
        raise ACILError("surrogate.profiling.profile() is already active; nest no second one")
    TIMER.reset()
    TIMER.enabled = True
    try:
        yield TIMER
    finally:
        TIMER.enabled = False
        TIMER._stack.clear()
