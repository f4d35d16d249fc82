"""Planning: inverse kinematics (numeric for now), later IK classes, OMPL and Ruckig."""

from ftcollect.planners.numeric_ik import IKError, solve_ik, solve_ik_path

__all__ = ["IKError", "solve_ik", "solve_ik_path"]
