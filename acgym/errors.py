"""ACIL's own exception types, in one place (as Gymnasium's ``error.py``).

Every error a user can cause names what was given and how to fix it.
"""

from __future__ import annotations


class ACILError(Exception):
    """Base class of every error raised by acgym, surrogate and baselines."""


class InvalidConstraintError(ACILError, ValueError):
    """A constraint was built with bad parameters (negative bound, bad index, wrong size)."""


class InfeasibleConstraintError(InvalidConstraintError):
    """A constraint's parameters leave no feasible action (or only a degenerate set)."""


class InvalidActionError(ACILError, ValueError):
    """An action (or observation) handed to a constraint or wrapper is malformed: wrong shape,
    NaN or inf."""


class ConstraintViolationError(ACILError):
    """An infeasible action reached an ``ActionConstraintWrapper`` in ``mode="raise"``."""


class UnknownTaskError(ACILError, KeyError):
    """A task id or short label that ACIL does not know."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class DatasetError(ACILError):
    """A dataset file is missing, corrupt, or does not match its environment or constraint."""


class ExpertError(ACILError):
    """An expert could not be trained, loaded or collected."""
