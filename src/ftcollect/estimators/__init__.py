"""Run an exported wrench estimator online, from raw robot states."""

from ftcollect.estimators.estimator import Estimator, EstimatorError

__all__ = ["Estimator", "EstimatorError"]
