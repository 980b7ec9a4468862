"""Planning: a pure CEM optimizer and the DTW trajectory-alignment objective."""

from surrogate.planning.cem import CEMOptimizer, CEMResult

__all__ = ["CEMOptimizer", "CEMResult"]
