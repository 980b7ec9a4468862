"""Learned dynamics models for planning."""

from surrogate.models.ensemble import EnsembleFitReport, ProbabilisticEnsemble

__all__ = ["ProbabilisticEnsemble", "EnsembleFitReport"]
