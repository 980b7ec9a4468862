"""Settings given as ``KEY=VALUE`` on the command line (``--planner horizon=40``)."""

from __future__ import annotations

import json
from collections.abc import Iterable

from acgym.errors import ACILError


def parse_settings(pairs: Iterable[str] | None, flag: str) -> dict:
    """``["horizon=40", "termination_penalty=10"]`` -> ``{"horizon": 40, ...}``.

    Values are read as JSON (``10``, ``0.5``, ``true``, ``[1, 2]``; lists become tuples); bare
    words stay strings.

    Raises:
        ACILError: a pair without ``=`` or without a key (the message names ``flag``).
    """
    out = {}
    for pair in pairs or ():
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ACILError(f"{flag} takes KEY=VALUE, got {pair!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
        if isinstance(out[key], list):
            out[key] = tuple(out[key])
    return out
