"""The wrench gain: does an estimator sense the wrench in the joint currents, as physics says,
or read it off the motion?

A wrench w on the tool, at the F/T sensor's frame, reaches the joints as the torque J(q)ᵀ w
(J: the sensor frame's Jacobian, local axes); the servo delivers it less, so each drive's
current changes by

    Δi = -J(q)ᵀ w / k_t          (k_t joint-side, A; Δτ = -J(q)ᵀ w itself where the effort is torque)

(sim/current_model.py: the servo's torque is the rigid-body dynamics minus Jᵀ F_ext). Adding
that change to the currents of every frame of a split and running the estimator again, its
estimate should change by w: the gain G = ∂ŵ/∂w, one column per axis of w, is the identity
for an estimator that senses every axis through the currents. A diagonal entry near zero
means the estimator does not see that axis in the currents at all and predicts it from the
motion instead: a shortcut its training data allowed (sliding friction from the sliding
direction in CSDS, a contact force from where the pin is in PIDS), which holds on motions
like the training data's and fails when a force loop closed on the estimate moves the arm
otherwise. RMSE on a test split cannot show this; the gain does.

It is the small-signal, quasi-static answer: the superposed wrench changes neither the
motion nor the load-dependent friction (mu_L |tau_s|), so it measures how the estimator
reads the currents, not how accurately it estimates.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ftcollect.datasets.registry import read_manifest
from ftcollect.errors import TrainError
from ftcollect.robots.model import RobotModel
from ftcollect.robots.scene import SceneConfig
from ftcollect.schemas.frames import AXES
from ftcollect.train.data import Frames
from ftcollect.train.evaluate import predict

GAIN_FRAMES = 20_000        # the first whole episodes of the split the gain is measured on
EXPLAINED = ("Each axis's estimate per unit of a wrench superposed on that axis through the currents "
             "(Δi = -Jᵀ w / k_t): 1 senses the axis as physics says; near 0, the estimator does not see it "
             "in the currents and reads it off the motion. Worst cross: the largest off-diagonal entry "
             "(N per N, N per Nm, Nm per N or Nm per Nm).\n")
CURRENTS = tuple(f"i{j}" for j in range(1, 7))
POSITIONS = tuple(f"q{j}" for j in range(1, 7))


def joint_effort_of_wrench(model: RobotModel, q: np.ndarray, effort: str = "current") -> np.ndarray:
    """(n, 6 joints, 6 axes): the change of the effort column per unit wrench at the sensor
    (fx fy fz per N, tx ty tz per Nm) at each of the n positions q (n, 6)."""
    if model.ft_site is None:
        raise TrainError("the wrench gain needs the robot's F/T sensor frame; its scene has none")
    fid = model.pin.getFrameId("ft_frame")
    data = model.pin.createData()
    kt = np.asarray(model.params.drive.torque_constant, dtype=float)
    scale = np.ones_like(kt) if effort == "torque" else 1.0 / kt
    out = np.empty((len(q), 6, 6))
    for k, qk in enumerate(np.asarray(q, dtype=float)):
        jac = pin.computeFrameJacobian(model.pin, data, qk, fid, pin.LOCAL)
        out[k] = -jac.T * scale[:, None]
    return out


def release_robot(release: str | Path) -> RobotModel:
    """The robot (its kinematics and drives) whose logs a release was converted from: one
    robot description over all its sources; TrainError where it does not say or says several."""
    sources = read_manifest(release).get("sources") or []
    robots = {(s.get("description"), s.get("tool")) for s in sources if isinstance(s, dict)}
    described = {d for d, _ in robots if d}
    if len(described) != 1:
        said = ", ".join(sorted(described)) or "none"
        raise TrainError(f"{release}: the wrench's path to the joints needs the robot's kinematics, and the release's "
                         f"sources name {said} robot description(s); use a release of one described robot")
    tool = next((t for d, t in sorted(robots, key=str) if t), None)
    return RobotModel.load(SceneConfig(robot=described.pop(), tool=tool))


@dataclass(frozen=True)
class Augmentation:
    """A random wrench superposed on training samples through the robot's kinematics
    (TrainConfig.augment_wrench): its std `scale` per axis in units of the target's std."""

    model: RobotModel
    currents: tuple[int, ...]        # the current columns' indices among the inputs
    positions: tuple[int, ...]       # the positions'
    scale: float

    @classmethod
    def of(cls, release: str | Path, inputs: tuple[str, ...], scale: float) -> Augmentation:
        if scale < 0 or not np.isfinite(scale):
            raise TrainError(f"--augment-wrench {scale:g}: give a std of 0 (off) or more, in units of the "
                             "target's std per axis (1 is as large as the data's own wrenches)")
        if not all(c in inputs for c in CURRENTS + POSITIONS):
            raise TrainError("--augment-wrench needs the currents i1..i6 and positions q1..q6 among the inputs; "
                             f"this input set takes {', '.join(inputs)}")
        return cls(release_robot(release), tuple(inputs.index(c) for c in CURRENTS),
                   tuple(inputs.index(c) for c in POSITIONS), float(scale))

    def per_unit(self, frames: Frames) -> np.ndarray:
        """(n, 6 joints, 6 axes) raw effort change per raw unit of each axis, per frame."""
        return joint_effort_of_wrench(self.model, frames.x[:, list(self.positions)], frames.effort)


def wrench_gain(run: Any, frames: Frames, model: RobotModel, *, force: float = 10.0, torque: float = 1.0
                ) -> np.ndarray:
    """(6, 6) G[estimated axis, applied axis]: the median over the frames of the estimate's
    change per unit of a wrench `force` N / `torque` Nm superposed on one axis at a time,
    through the currents of every frame (the whole episodes of `frames`: sequence models and
    the observer see it as a constant wrench from the episode's start)."""
    inputs = tuple(run.inputs)
    if not all(c in inputs for c in CURRENTS + POSITIONS):
        raise TrainError(f"the wrench gain needs the currents i1..i6 and positions q1..q6 among the model's inputs; "
                         f"{run.path} takes {', '.join(inputs)}")
    ci = [inputs.index(c) for c in CURRENTS]
    qi = [inputs.index(c) for c in POSITIONS]
    per_unit = joint_effort_of_wrench(model, frames.x[:, qi], frames.effort)
    idx, base = predict(run, frames)
    gain = np.empty((6, 6))
    for a in range(6):
        size = force if a < 3 else torque
        x = frames.x.copy()
        x[:, ci] += (per_unit[:, :, a] * size).astype(x.dtype)
        idx_a, moved = predict(run, Frames(x, frames.y, frames.starts, frames.episodes, frames.period, frames.effort))
        if not np.array_equal(idx_a, idx):
            raise TrainError(f"{run.path}: the estimator scored other frames with the wrench superposed")
        gain[:, a] = np.median((moved - base) / size, axis=0)
    return gain


def episodes_upto(frames: Frames, max_frames: int) -> Frames:
    """The first whole episodes of `frames` holding at most max_frames (at least one)."""
    starts = frames.starts
    k = max(1, int(np.searchsorted(starts, max_frames, side="right")) - 1)
    end = int(starts[k])
    return Frames(frames.x[:end], frames.y[:end], starts[:k + 1], frames.episodes[:k], frames.period, frames.effort)


def markdown(gains: dict[str, np.ndarray]) -> str:
    """The gains' diagonals, one row per estimator (1: the axis sensed as physics says)."""
    head = "| Model | " + " | ".join(a.capitalize() for a in AXES) + " | worst cross |\n"
    head += "|---|" + "---:|" * 7 + "\n"
    rows = []
    for label, g in gains.items():
        cross = np.abs(g - np.diag(np.diag(g)))
        rows.append(f"| {label} | " + " | ".join(f"{v:.2f}" for v in np.diag(g)) + f" | {cross.max():.2f} |")
    return head + "\n".join(rows) + "\n"
