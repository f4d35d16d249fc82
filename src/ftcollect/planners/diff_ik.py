"""Differential IK for per-period Cartesian control: one Newton step per control period from
the last commanded configuration to the new pose.

A force controller moves the tool by less than a millimetre per period, so one step of
the 6-D pose error through the frame Jacobian lands within ~1e-8 m of the pose; the error
is measured against the absolute goal every period, so it never accumulates. The step
stays on the IK branch it starts on (it moves continuously), which the analytic solver
would have to be told; and it costs a fraction of the analytic solve and its branch filter.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv

from ftcollect.kernels import max_abs, within_box
from ftcollect.planners.numeric_ik import IKError
from ftcollect.robots.model import RobotModel


class DifferentialIK:
    """q -> q' putting `frame` at a nearby pose (base frame)."""

    def __init__(self, model: RobotModel, frame: str = "tool_tip", *, damping: float = 1e-8,
                 max_error: float = 0.01) -> None:
        pm = model.pin
        if not pm.existFrame(frame):
            raise IKError(f"no frame {frame!r} in the scene; use e.g. 'tool_tip', 'ft_frame', 'flange'")
        self.model = model
        self.frame = frame
        self._pm, self._data, self._fid = pm, pm.createData(), pm.getFrameId(frame)
        self._damping = damping
        self._damping_eye = damping * np.eye(6)
        self._max_error = max_error          # m (and rad): a larger jump is not a servo step
        self._lo, self._hi = model.position_limits[:, 0], model.position_limits[:, 1]
        self._lo_list, self._hi_list = self._lo.tolist(), self._hi.tolist()

    def pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R (3, 3), p (3,) m) of the frame at q."""
        pin.forwardKinematics(self._pm, self._data, q)
        m = pin.updateFramePlacement(self._pm, self._data, self._fid)
        return m.rotation.copy(), m.translation.copy()

    def rotation(self, q: np.ndarray) -> np.ndarray:
        """R (3, 3) of the frame at q."""
        pin.forwardKinematics(self._pm, self._data, q)
        return pin.updateFramePlacement(self._pm, self._data, self._fid).rotation.copy()

    def step(self, q: np.ndarray, rotation: np.ndarray, position: np.ndarray, iterations: int = 1) -> np.ndarray:
        """Joint positions reaching (rotation, position) from q; raises IKError when the
        pose is too far for a servo step, near a singularity or beyond the joint limits."""
        pm, data, fid = self._pm, self._data, self._fid
        goal = pin.SE3(rotation, position)
        q = np.array(q, dtype=float)
        for _ in range(iterations):
            pin.computeJointJacobians(pm, data, q)                        # the kinematics, once
            err = pin.log6(pin.updateFramePlacement(pm, data, fid).actInv(goal)).vector   # frame axes
            if max_abs(err) > self._max_error:
                raise IKError(f"the commanded pose is {max_abs(err):.4f} m/rad from the last one: "
                              "too far for one control period")
            jac = pin.getFrameJacobian(pm, data, fid, pin.LOCAL)
            jjt = jac @ jac.T
            jjt += self._damping_eye
            # J J^T + lambda I is symmetric positive definite: a Cholesky solve, called
            # straight in LAPACK (numpy's solve wraps a 6 x 6 in more than the solve costs)
            _, x, info = dposv(jjt, err)
            if info != 0:
                raise IKError("the commanded pose is at a singularity of the arm")
            q += jac.T @ x
        if not within_box(q.tolist(), self._lo_list, self._hi_list):
            j = int(np.flatnonzero(~((q >= self._lo) & (q <= self._hi)))[0])
            raise IKError(f"the commanded pose needs joint{j + 1} at {q[j]:.4f} rad, beyond its limits")
        return q
