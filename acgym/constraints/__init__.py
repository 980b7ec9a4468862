"""Action constraints: feasibility checks, violation, and exact Euclidean projection.

Families (each intersected with the action box ``[-1, 1]^n``):

- :class:`Box`: ``|a_i| <= b_i``;
- :class:`Orthoplex`: ``sum_i |w_i a_i| <= c``, weights from observation entries;
- :class:`MaxPower`: ``sum_i max(w_i a_i, 0) <= c``;
- :class:`L2Groups`: ``||a_G||^2 <= c_G`` per group of coordinates;
- :class:`Polyhedral`: a user's own ``G(s) a <= h(s)``, constant or state-dependent, projected
  by a batched dual active-set method;
- :class:`CallableConstraint` (``Constraint.from_projection``): a user's own set given by its
  projection and membership callables.
"""

from __future__ import annotations

from acgym.constraints.base import Constraint
from acgym.constraints.box import Box
from acgym.constraints.callable import CallableConstraint
from acgym.constraints.l2_groups import L2Groups
from acgym.constraints.polyhedral import Polyhedral
from acgym.constraints.weighted_l1 import MaxPower, Orthoplex
from acgym.errors import InvalidConstraintError

_FAMILIES = {cls.name: cls for cls in (Box, Orthoplex, MaxPower, L2Groups)}


def from_dict(spec: dict) -> Constraint:
    """Rebuild a constraint from :meth:`Constraint.to_dict` output (e.g. dataset metadata)."""
    spec = dict(spec)
    kind = spec.pop("type", None)
    if kind not in _FAMILIES:
        raise InvalidConstraintError(
            f"unknown constraint type {kind!r}; known: {sorted(_FAMILIES)}"
        )
    return _FAMILIES[kind](**spec)


__all__ = ["Constraint", "Box", "Orthoplex", "MaxPower", "L2Groups", "Polyhedral",
           "CallableConstraint", "from_dict"]
