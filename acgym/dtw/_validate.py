"""Input checks shared by the DTW functions.

Every check raises :class:`~acgym.errors.InvalidActionError` (a ``ValueError``) whose message
names the argument, the shape or value it got, and what was expected.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from acgym.errors import InvalidActionError

try:  # torch is a hard dependency of acil, but keep the numpy path importable without it
    import torch
except ImportError:  # pragma: no cover - exercised only in a torch-less install
    torch = None


def is_tensor(x: Any) -> bool:
    """Whether ``x`` is a ``torch.Tensor``."""
    return torch is not None and isinstance(x, torch.Tensor)


def _shape_of(x: Any) -> str:
    shape = getattr(x, "shape", None)
    return str(tuple(shape)) if shape is not None else type(x).__name__


def as_sequence(x: Any, name: str) -> np.ndarray:
    """Return ``x`` as a C-contiguous float64 array of shape ``(n, d)`` with ``n, d >= 1``.

    Args:
        x: array-like of shape ``(n, d)``; a CPU ``torch.Tensor`` is accepted too.
        name: the argument's name, used in error messages.

    Raises:
        InvalidActionError: wrong ndim, an empty axis, a non-numeric dtype, or NaN/inf entries.
    """
    if is_tensor(x):
        x = x.detach().cpu().numpy()
    try:
        arr = np.ascontiguousarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidActionError(
            f"{name} must be a numeric array of shape (n, d), got {type(x).__name__}: {exc}"
        ) from exc
    if arr.ndim != 2:
        hint = " (use x.reshape(-1, 1) for a 1-D series)" if arr.ndim == 1 else ""
        raise InvalidActionError(f"{name} must have shape (n, d), got shape {arr.shape}{hint}")
    check_nonempty_finite(arr, name)
    return arr


def as_batch(x: Any, name: str) -> np.ndarray:
    """Return ``x`` as a C-contiguous float64 array of shape ``(P, n, d)``, all axes >= 1.

    Raises:
        InvalidActionError: wrong ndim, an empty axis, or NaN/inf entries.
    """
    try:
        arr = np.ascontiguousarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidActionError(
            f"{name} must be a numeric array of shape (P, n, d), got {type(x).__name__}: {exc}"
        ) from exc
    if arr.ndim != 3:
        raise InvalidActionError(f"{name} must have shape (P, n, d), got shape {arr.shape}")
    check_nonempty_finite(arr, name)
    return arr


def check_nonempty_finite(arr: np.ndarray, name: str) -> None:
    """Raise if any axis of ``arr`` is empty or any entry is NaN or inf."""
    if 0 in arr.shape:
        raise InvalidActionError(f"{name} must not have an empty axis, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InvalidActionError(
            f"{name} must be finite, got {arr[tuple(bad)]} at index {tuple(int(i) for i in bad)}"
            f" (shape {arr.shape})"
        )


def check_tensor_batch(candidates: Any, reference: Any) -> None:
    """Shape and finiteness checks for the torch path: ``(P, n, d)`` against ``(m, d)``."""
    if candidates.ndim != 3:
        raise InvalidActionError(
            f"candidates must have shape (P, n, d), got shape {tuple(candidates.shape)}"
        )
    if reference.ndim != 2:
        raise InvalidActionError(
            f"reference must have shape (m, d), got shape {tuple(reference.shape)}"
        )
    if 0 in candidates.shape or 0 in reference.shape:
        raise InvalidActionError(
            f"candidates {tuple(candidates.shape)} and reference {tuple(reference.shape)} "
            "must not have an empty axis"
        )
    check_same_dim(candidates.shape[-1], reference.shape[-1], "candidates", "reference")
    if not candidates.is_floating_point():
        raise InvalidActionError(f"candidates must be a float tensor, got {candidates.dtype}")
    if not bool(torch.isfinite(candidates).all()) or not bool(torch.isfinite(reference).all()):
        raise InvalidActionError("candidates and reference must be finite (found NaN or inf)")


def check_same_dim(da: int, db: int, name_a: str, name_b: str) -> None:
    """Raise if two sequences have different state dimensions."""
    if da != db:
        raise InvalidActionError(
            f"{name_a} and {name_b} must have the same state dimension d, got {da} and {db}"
        )


def check_window(window: Any) -> int:
    """Return the window as an int (``-1`` for unbounded); raise on a negative or non-int."""
    if window is None:
        return -1
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)):
        raise InvalidActionError(
            f"window must be None or a non-negative int, got {window!r} ({type(window).__name__})"
        )
    if window < 0:
        raise InvalidActionError(f"window must be None or a non-negative int, got {window}")
    return int(window)


def check_first(first: Any, n: int) -> int:
    """Return ``first`` (index of the first planned state) after checking ``0 <= first < n``."""
    if isinstance(first, bool) or not isinstance(first, (int, np.integer)):
        raise InvalidActionError(f"first must be an int, got {first!r}")
    if not 0 <= first < n:
        raise InvalidActionError(
            f"first must index a candidate state, 0 <= first < n = {n}, got {first}"
        )
    return int(first)
