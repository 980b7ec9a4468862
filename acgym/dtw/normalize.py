"""Min-max normalisation of states by an expert range (paper, "DTW Input Normalization")."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from acgym.dtw._validate import check_nonempty_finite, is_tensor
from acgym.errors import InvalidActionError


class MinMaxNormalizer:
    """Per-dimension min-max scaling ``z = (x - low) / (high - low)``.

    A dimension whose range is zero (the expert never varies it) maps to 0 for every input,
    without NaN or inf: it carries no information about the expert and is ignored by DTW.
    Inputs outside the expert range map outside ``[0, 1]``; nothing is clipped.

    Build it from expert states with :meth:`fit`, or from known bounds with the constructor.

    Args:
        low: ``(d,)`` per-dimension minimum.
        high: ``(d,)`` per-dimension maximum, ``high >= low``.

    Example:
        >>> import numpy as np
        >>> from acgym.dtw import MinMaxNormalizer
        >>> norm = MinMaxNormalizer.fit(np.array([[0.0, 5.0], [2.0, 5.0]]))
        >>> norm.transform(np.array([[1.0, 7.0]]))
        array([[0.5, 0. ]])
    """

    def __init__(self, low: Any, high: Any) -> None:
        low = np.array(low, dtype=np.float64).reshape(-1)
        high = np.array(high, dtype=np.float64).reshape(-1)
        if low.shape != high.shape or low.size == 0:
            raise InvalidActionError(
                f"low and high must be non-empty with the same shape (d,), got {low.shape} "
                f"and {high.shape}"
            )
        check_nonempty_finite(low, "low")
        check_nonempty_finite(high, "high")
        if np.any(high < low):
            k = int(np.argmax(high < low))
            raise InvalidActionError(
                f"high must be >= low in every dimension, got low[{k}]={low[k]} > "
                f"high[{k}]={high[k]}"
            )
        self.low = low
        self.high = high
        span = high - low
        self.scale = np.divide(1.0, span, out=np.zeros_like(span), where=span > 0)
        self._torch_cache: dict[tuple[Any, Any], tuple[Any, Any]] = {}

    @classmethod
    def fit(cls, states: Any) -> MinMaxNormalizer:
        """Fit on expert states.

        Args:
            states: ``(T, d)`` states of one trajectory, ``(N, T, d)`` for several of equal
                length, or a sequence of ``(T_i, d)`` arrays (trajectories of any lengths).
                The range is taken over all of them.

        Raises:
            InvalidActionError: no states, mismatched ``d``, NaN/inf.
        """
        if is_tensor(states):
            states = states.detach().cpu().numpy()
        if isinstance(states, np.ndarray) and states.ndim >= 2:
            parts = [states.reshape(-1, states.shape[-1])]
        elif isinstance(states, Sequence) and len(states) > 0 and not np.isscalar(states[0]):
            parts = [
                np.asarray(s.detach().cpu().numpy() if is_tensor(s) else s, dtype=np.float64)
                for s in states
            ]
            if any(p.ndim != 2 for p in parts):
                raise InvalidActionError(
                    f"each trajectory must have shape (T, d), got shapes {[p.shape for p in parts]}"
                )
        else:
            shape = getattr(states, "shape", None)
            raise InvalidActionError(
                "states must be (T, d), (N, T, d) or a non-empty sequence of (T_i, d) arrays, "
                f"got {type(states).__name__} with shape {shape}"
            )
        dims = {p.shape[-1] for p in parts}
        if len(dims) != 1:
            raise InvalidActionError(f"trajectories have different state dimensions: {dims}")
        flat = np.concatenate(parts, axis=0).astype(np.float64, copy=False)
        check_nonempty_finite(flat, "states")
        return cls(flat.min(axis=0), flat.max(axis=0))

    @property
    def dim(self) -> int:
        """State dimension ``d``."""
        return self.low.shape[0]

    def _check(self, x: Any) -> None:
        if x.ndim < 1 or x.shape[-1] != self.dim:
            raise InvalidActionError(
                f"expected states of shape (..., {self.dim}), got shape {tuple(x.shape)}"
            )

    def _torch_params(self, x: Any) -> tuple[Any, Any]:
        import torch

        key = (x.device, x.dtype)
        if key not in self._torch_cache:
            self._torch_cache[key] = (
                torch.as_tensor(self.low, dtype=x.dtype, device=x.device),
                torch.as_tensor(self.scale, dtype=x.dtype, device=x.device),
            )
        return self._torch_cache[key]

    def transform(self, x: Any) -> Any:
        """Normalise ``x: (..., d)``; a numpy array gives float64 numpy, a float tensor a tensor
        of its dtype on its device."""
        if is_tensor(x):
            self._check(x)
            if not x.is_floating_point():
                x = x.double()
            low, scale = self._torch_params(x)
            return (x - low) * scale
        x = np.asarray(x, dtype=np.float64)
        self._check(x)
        return (x - self.low) * self.scale

    __call__ = transform

    def inverse_transform(self, z: Any) -> Any:
        """Map normalised ``z: (..., d)`` back; zero-range dimensions come back as ``low``."""
        if is_tensor(z):
            self._check(z)
            low, _ = self._torch_params(z)
            import torch

            span = torch.as_tensor(self.high - self.low, dtype=z.dtype, device=z.device)
            return z * span + low
        z = np.asarray(z, dtype=np.float64)
        self._check(z)
        return z * (self.high - self.low) + self.low

    def __repr__(self) -> str:
        zero = int(np.sum(self.scale == 0))
        return f"MinMaxNormalizer(dim={self.dim}, zero_range_dims={zero})"
