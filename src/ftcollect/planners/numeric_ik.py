"""Damped-least-squares inverse kinematics on the Pinocchio model (any robot description)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ftcollect.errors import IKError
from ftcollect.robots.model import RobotModel



def solve_ik(model: RobotModel, frame: str, rotation: np.ndarray, position: np.ndarray,
             seed: np.ndarray, *, tol: float = 1e-10, max_iter: int = 200,
             damping: float = 1e-6, max_step: float = 0.2) -> np.ndarray:
    """Joint positions (rad) putting `frame` at (rotation (3, 3), position (3,) m, base frame).

    Iterates from `seed`; the solution stays on the seed's IK branch when the seed is near.
    Raises IKError when the 6-D pose error is not below `tol` after `max_iter` steps or the
    solution leaves the joint limits.
    """
    pm = model.pin
    if not pm.existFrame(frame):
        raise IKError(f"no frame {frame!r} in the scene; use e.g. 'tool_tip', 'ft_frame', 'flange'")
    data = pm.createData()
    fid = pm.getFrameId(frame)
    goal = pin.SE3(np.asarray(rotation, dtype=float), np.asarray(position, dtype=float))
    q = np.array(seed, dtype=float)
    eye = np.eye(6)
    for _ in range(max_iter):
        pin.framesForwardKinematics(pm, data, q)
        err = pin.log6(data.oMf[fid].actInv(goal)).vector
        if float(np.linalg.norm(err)) < tol:
            lo, hi = model.position_limits[:, 0], model.position_limits[:, 1]
            if np.any(q < lo) or np.any(q > hi):
                raise IKError(f"the IK solution {np.round(q, 4).tolist()} rad is outside the joint "
                              "limits; choose a seed on another branch or a reachable pose")
            return q
        jac = pin.computeFrameJacobian(pm, data, q, fid, pin.LOCAL)
        dq = jac.T @ np.linalg.solve(jac @ jac.T + damping * eye, err)
        q = q + dq * min(1.0, max_step / max(float(np.abs(dq).max()), 1e-300))
    raise IKError(f"IK for {frame!r} did not converge in {max_iter} steps from seed "
                  f"{np.round(np.asarray(seed), 4).tolist()}; the pose may be out of reach")


def solve_ik_path(model: RobotModel, frame: str, rotation: np.ndarray, positions: np.ndarray,
                  seed: np.ndarray, *, tol: float = 1e-10, max_iter: int = 200) -> np.ndarray:
    """(k, n) joint positions putting `frame` at each of `positions` (k, 3) m with a fixed
    `rotation`, each solve seeded by the previous one (the path stays on one IK branch)."""
    out = np.empty((len(positions), model.nq))
    q = np.asarray(seed, dtype=float)
    for k, p in enumerate(np.asarray(positions, dtype=float)):
        q = solve_ik(model, frame, rotation, p, q, tol=tol, max_iter=max_iter)
        out[k] = q
    return out
