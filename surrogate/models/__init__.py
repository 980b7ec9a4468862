"""Learned models for planning: the dynamics ensemble and the fall risk."""

from surrogate.models.ensemble import EnsembleFitReport, ProbabilisticEnsemble
from surrogate.models.fall_risk import FallRiskFitReport, FallRiskModel, fall_labels

__all__ = ["ProbabilisticEnsemble", "EnsembleFitReport", "FallRiskModel", "FallRiskFitReport",
           "fall_labels"]
