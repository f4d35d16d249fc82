"""Another robot's kinematics from its URDF (Pinocchio), for the bags of arms ftcollect has
no description of: where its F/T sensor is and how gravity lies in the sensor's frame at
each posture, which the converter needs to take a tool's weight off the wrench and to plot
where the sensor went.

Only the kinematic tree is read (no meshes, no inertias). An arm with more joints than the
six of the frame schema (a 7-axis arm, a gripper's fingers) is reduced to the six named
(`joints`), the others locked at their neutral position. The base frame is taken as the
URDF's root with gravity along its -z, as an arm bolted upright to a table has it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from ftcollect.errors import RobotDescriptionError

GRAVITY = 9.81


def urdf_joints(path: str | Path) -> tuple[str, ...]:
    """The joints of a URDF in its tree's order (RobotDescriptionError when unreadable)."""
    model = _load(Path(path))
    return tuple(model.names[i] for i in range(1, model.njoints))


def _load(p: Path) -> pin.Model:
    if not p.is_file():
        raise RobotDescriptionError(f"urdf = {str(p)!r}: no such file (a path relative to the mapping file, or "
                                    "absolute)")
    try:
        return pin.buildModelFromUrdf(str(p))
    except (RuntimeError, ValueError) as exc:
        raise RobotDescriptionError(f"{p} is not a URDF Pinocchio can read: {exc}") from exc


class UrdfArm:
    """The F/T frame's pose and the gravity in it, from a URDF, for six of its joints."""

    def __init__(self, path: str | Path, ft_frame: str, joints: tuple[str, ...] = ()) -> None:
        p = Path(path)
        model = _load(p)
        names = [model.names[i] for i in range(1, model.njoints)]
        chosen = list(joints) if joints else names
        missing = [j for j in chosen if j not in names]
        if missing:
            raise RobotDescriptionError(f"{p.name} has no joint(s) {', '.join(missing)}; its joints: {', '.join(names)}")
        if len(chosen) != 6:
            raise RobotDescriptionError(f"{p.name} has {len(names)} joints ({', '.join(names)}); name the six of the "
                                        "frame schema, base to tool, in joint_names")
        locked = [model.getJointId(j) for j in names if j not in chosen]
        if locked:
            model = pin.buildReducedModel(model, locked, pin.neutral(model))
        if any(model.joints[i].nq != 1 for i in range(1, model.njoints)):
            raise RobotDescriptionError(f"{p.name}: the six joints must each be one revolute or prismatic axis")
        if not model.existFrame(ft_frame):
            frames = sorted({f.name for f in model.frames})
            raise RobotDescriptionError(f"ft_frame = {ft_frame!r} is not a frame of {p.name}; its frames: "
                                        f"{', '.join(frames)}")
        self.path, self.ft_frame = p, ft_frame
        self.model, self.data = model, model.createData()
        self.frame = model.getFrameId(ft_frame)
        # the model's joint order is the tree's; the columns' order is the one chosen
        order = [model.names[i] for i in range(1, model.njoints)]
        self.joint_names = tuple(chosen)
        self._to_model = np.array([chosen.index(j) for j in order])

    def forward_batch(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R (k, 3, 3), p (k, 3)) of the F/T frame in the base frame at each q (k, 6), the
        columns in joint_names' order."""
        q = np.asarray(q, dtype=float).reshape(-1, 6)[:, self._to_model]
        rot, pos = np.empty((len(q), 3, 3)), np.empty((len(q), 3))
        for k, qk in enumerate(q):
            pin.framesForwardKinematics(self.model, self.data, qk)
            pose = self.data.oMf[self.frame]
            rot[k], pos[k] = pose.rotation, pose.translation
        return rot, pos

    def gravity_in_frame(self, q: np.ndarray, gravity: float = GRAVITY) -> np.ndarray:
        """(k, 3) m/s^2: gravity (-g along the base's z) in the F/T frame's axes at each q."""
        rot, _ = self.forward_batch(q)
        return -gravity * rot[:, 2, :]
