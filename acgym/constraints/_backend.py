"""The few array operations the projections need, for numpy arrays and torch tensors alike.

The planner projects torch tensors (possibly on CUDA); the wrapper and the tests use numpy. Each
projection is written once against these helpers. torch is only touched when the input already
is a tensor, so ``import acgym`` does not import torch.
"""

from __future__ import annotations

import sys

import numpy as np


def is_torch(x) -> bool:
    """True when ``x`` is a torch tensor (without importing torch)."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)


def clip(x, lo, hi):
    return x.clamp(lo, hi) if is_torch(x) else np.clip(x, lo, hi)


def amax(x, axis: int):
    return x.amax(dim=axis) if is_torch(x) else x.max(axis=axis)


def amin(x, axis: int):
    return x.amin(dim=axis) if is_torch(x) else x.min(axis=axis)


def where(cond, a, b):
    if is_torch(cond):
        import torch

        return torch.where(cond, a, b)
    return np.where(cond, a, b)


def concat(xs, axis: int):
    if is_torch(xs[0]):
        import torch

        return torch.cat(xs, dim=axis)
    return np.concatenate(xs, axis=axis)


def sqrt(x):
    return x.sqrt() if is_torch(x) else np.sqrt(x)


def maximum(x, value: float):
    return x.clamp_min(value) if is_torch(x) else np.maximum(x, value)


def as_like(value, like):
    """``value`` (scalar or array) as an array of ``like``'s kind, dtype and device."""
    if is_torch(like):
        import torch

        return torch.as_tensor(value, dtype=like.dtype, device=like.device)
    return np.asarray(value, dtype=like.dtype)


def isfinite_all(x) -> bool:
    if is_torch(x):
        import torch

        return bool(torch.isfinite(x).all())
    return bool(np.isfinite(x).all())


def to_float(x):
    """Floating copy-free view: integer inputs become float64, float inputs keep their dtype."""
    if is_torch(x):
        return x if x.is_floating_point() else x.double()
    x = np.asarray(x)
    return x if np.issubdtype(x.dtype, np.floating) else x.astype(np.float64)
