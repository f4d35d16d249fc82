"""Run an exported wrench estimator online, from raw robot states."""

from ftcollect.estimators.estimator import Estimator, EstimatorError
from ftcollect.estimators.wrench_source import EstimatorWrenchSource

__all__ = ["Estimator", "EstimatorError", "EstimatorWrenchSource"]
