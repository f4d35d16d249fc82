"""Planning: inverse kinematics (analytic OPW branches + numeric), later IK classes, OMPL, Ruckig."""

from ftcollect.planners.ik import ArmIK, SingularityMargins
from ftcollect.planners.numeric_ik import IKError, solve_ik, solve_ik_path
from ftcollect.planners.opw import ALL_BRANCHES, Branch, IKSolution

__all__ = ["ALL_BRANCHES", "ArmIK", "Branch", "IKError", "IKSolution", "SingularityMargins",
           "solve_ik", "solve_ik_path"]
