"""Input checks shared by the envs and the wrapper: one message format for bad actions."""

from __future__ import annotations

from typing import Any

import numpy as np

from acgym.errors import InvalidActionError


def as_action(action: Any, dim: int, owner: str) -> np.ndarray:
    """``action`` as a finite float64 array of shape ``(dim,)``.

    Raises:
        InvalidActionError: naming ``owner``, when the action is not numeric, has another
            shape, or holds NaN or inf.
    """
    try:
        arr = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidActionError(
            f"{owner} expects a numeric action of shape ({dim},), got {action!r}"
        ) from exc
    if arr.shape != (dim,):
        raise InvalidActionError(
            f"{owner} expects an action of shape ({dim},), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidActionError(f"{owner} got a non-finite action {arr.tolist()}; check the "
                                 "policy output")
    return arr
