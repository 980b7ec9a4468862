"""The constraints' row path for float32 CPU tensors: numba kernels equal bit for bit to the
torch forms.

A planner checks and projects a few hundred 2-6-D actions per call, tens of thousands of
times per episode. On such batches the vectorised torch forms (``shrink_weighted_l1``,
``project_ball_box``, the ``_excess`` methods) spend their time in the overhead of 20-40 small
operators. The kernels (:mod:`acgym.constraints._float32_kernels`, imported on first use so
that ``import acgym`` does not import numba) compute the same thing in one pass per row, and
repeat the torch arithmetic operation for operation in float32, so the results are the same
bits:

* every product, difference, quotient and clip is one float32 operation in the torch order (a
  float64 literal never enters: every constant is ``np.float32``); torch's float32 square root
  is not correctly rounded, so the ball projection calls ``torch.sqrt`` itself between two
  kernels;
* sums over a row's coordinates follow the order of torch's CPU inner reduction for rows
  shorter than 8 (``row_sum``): four partial sums of the first four coordinates, the rest
  added to the first, then the partial sums added in order. Longer rows are left to torch;
* a Python bound ``c`` enters as ``float32(c)``, as torch casts a scalar operand.

:func:`use_kernels` says when they apply (CPU float32 tensors of rows up to 7 long; the
constraint also requires finite entries). ``tests/test_constraints.py`` compares them with the
torch forms bit for bit on every task's constraint and on edge rows (zero weights, corners of
the box, zeros, points already inside).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

#: Longest row the kernels take; torch reduces longer rows in another order.
MAX_ROW = 7


class RowKernels(NamedTuple):
    """A constraint's row path on float32 numpy rows (``Constraint.float32_rows``).

    Attributes:
        feasible: ``(params (N, k) or None, actions (N, n)) -> (N,)`` booleans, as
            ``Constraint.feasible_rows``.
        project: ``(params, actions) -> (N, n)`` float32, as ``Constraint.project_rows``.
    """

    feasible: Callable[[np.ndarray | None, np.ndarray], np.ndarray]
    project: Callable[[np.ndarray | None, np.ndarray], np.ndarray]


def use_kernels(*arrays) -> bool:
    """True when every argument is a CPU float32 torch tensor (or None) whose last dimension is
    at most :data:`MAX_ROW` long; then the kernels give the torch forms' bits."""
    torch = sys.modules.get("torch")
    if torch is None:
        return False
    for x in arrays:
        if x is None:
            continue
        if not isinstance(x, torch.Tensor) or x.dtype != torch.float32 or x.device.type != "cpu" \
                or x.dim() != 2 or x.shape[-1] > MAX_ROW or x.requires_grad:
            return False
    return True


def as_rows(x):
    """A float32 tensor ``(N, n)`` as a C-contiguous numpy array (no copy when already so)."""
    return np.ascontiguousarray(x.detach().numpy())


def to_tensor(x: np.ndarray):
    """A kernel's numpy output as a CPU tensor sharing its memory."""
    return sys.modules["torch"].from_numpy(x)


def rows_finite(*arrays) -> bool:
    """Whether every entry of the given numpy arrays is finite."""
    from acgym.constraints._float32_kernels import all_finite

    return all(all_finite(x) for x in arrays)
