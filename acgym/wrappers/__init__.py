"""Gymnasium wrappers of acgym."""

from acgym.wrappers.action_constraint import ActionConstraintWrapper

__all__ = ["ActionConstraintWrapper"]
