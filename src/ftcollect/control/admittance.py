"""Admittance force control on a position-controlled robot (the paper's Fig. 7).

Each control period:

    w        = the wrench the tool applies to the environment, in the task frame
               (minus what the WrenchSource gives, moved to the tool tip and rotated)
    e        = S (w_ref - w)                       S: the force-controlled axes (hybrid scheme)
    M a + D v + K x = e                            a virtual mass-damper(-spring) per axis
    p_cmd    = p_nom + R_F x[:3],  R_cmd = R_F exp(x[3:]) R_F^T R_nom     (about the tip, or
               the compliance centre c beyond it: p_cmd += c (z_nom - z_cmd))
    q_cmd    = one differential-IK step from the last command to (R_cmd, p_cmd)

x is the offset of the commanded tool pose from the nominal one (what the recipe's motion
says), in the task frame F: fixed in the base (e.g. a plate's contact frame, z into the
plate) or moving with the tool (the pin-tip frame). Axes outside S follow the nominal pose;
their offset decays with the spring (or stays, with K = 0). The velocity is integrated
implicitly in the damping, stable for any D > 0, and limited, as is the offset.

Reference and measured wrench are what the tool applies (pressing on a plate with 10 N is
+10 N along the contact frame's z), so a positive error moves the tool along that axis.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import pinocchio as pin

from ftcollect.control.wrench import WrenchSource
from ftcollect.errors import ControlError
from ftcollect.kernels import clip_halves, within_box
from ftcollect.planners.diff_ik import DifferentialIK
from ftcollect.robot import RobotState
from ftcollect.robots.model import RobotModel

Vec6 = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class AdmittanceGains:
    """Per task axis (x, y, z, rx, ry, rz): kg / kg m^2, N s/m / Nm s/rad, N/m / Nm/rad."""

    mass: Vec6 = (2.0, 2.0, 2.0, 0.02, 0.02, 0.02)
    damping: Vec6 = (4000.0, 4000.0, 4000.0, 5.0, 5.0, 5.0)
    stiffness: Vec6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    max_speed: float = 0.03             # m/s of the offset
    max_angular_speed: float = 0.3      # rad/s
    max_offset: float = 0.08            # m from the nominal pose
    max_rotation: float = 0.3           # rad

    def __post_init__(self) -> None:
        if min(self.mass) <= 0 or min(self.damping) <= 0 or min(self.stiffness) < 0:
            raise ControlError(f"admittance masses and damping must be > 0 and stiffness >= 0 on every axis; "
                               f"got mass {self.mass}, damping {self.damping}, stiffness {self.stiffness}")

    def as_dict(self) -> dict:
        return asdict(self)


class Admittance:
    """The virtual mass-damper-spring of the six task axes."""

    def __init__(self, gains: AdmittanceGains, period: float) -> None:
        self.period = period
        self.set_gains(gains)
        self.x = np.zeros(6)
        self.v = np.zeros(6)

    def set_gains(self, gains: AdmittanceGains) -> None:
        self.gains = gains
        m = np.asarray(gains.mass, dtype=float)
        d = np.asarray(gains.damping, dtype=float)
        self._k = np.asarray(gains.stiffness, dtype=float)
        self._spring = bool(self._k.any())
        den = m + self.period * d
        self._keep, self._gain = m / den, self.period / den      # v' = keep v + gain (e - k x)
        self._speed = (gains.max_speed, gains.max_angular_speed)
        self._reach = (gains.max_offset, gains.max_rotation)

    def reset(self) -> None:
        self.x[:] = 0.0
        self.v[:] = 0.0

    def update(self, error: np.ndarray) -> np.ndarray:
        """Advance one period under the wrench error (6,); returns the offset x (6,)."""
        dt = self.period
        force = error - self._k * self.x if self._spring else error
        v = self._keep * self.v + self._gain * force
        clip_halves(v, *self._speed)
        x = self.x + dt * v
        clip_halves(x, *self._reach)
        self.v = (x - self.x) / dt              # what the limits let through
        self.x = x
        return x


@dataclass(frozen=True, slots=True)
class _Walls:
    """The box the commanded tip stays in (m, base frame), and its corners as float lists for
    the per-period test (kernels.within_box)."""

    lo: np.ndarray
    hi: np.ndarray
    lo_list: list[float] = field(init=False)
    hi_list: list[float] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "lo_list", self.lo.tolist())
        object.__setattr__(self, "hi_list", self.hi.tolist())


class ForceController:
    """Admittance control of the tool tip of `model` from a WrenchSource.

    `task_rotation` fixes the task frame in the base (3, 3); None makes it the nominal tool
    frame (it moves with the tool). `selection`: the force-controlled axes. `bounds`: a box
    (lo, hi, base frame, m) the commanded tip never leaves; the offset stops at its walls.
    `compliance_centre`: the point this far (m) beyond the tip along the tool's z axis is
    where the virtual spring-damper sits, as in a remote-centre compliance: torques are
    measured about it, the linear offset moves it and rotations turn about it, so that a
    force through it only translates and a moment about it only rotates.
    """

    def __init__(self, model: RobotModel, source: WrenchSource, gains: AdmittanceGains, period: float,
                 *, selection: tuple[bool, ...] = (True,) * 6, task_rotation: np.ndarray | None = None,
                 frame: str = "tool_tip", bounds: tuple[np.ndarray, np.ndarray] | None = None,
                 compliance_centre: float = 0.0) -> None:
        self.model = model
        self.source = source
        self.period = period
        self.admittance = Admittance(gains, period)
        self.selection = np.asarray(selection, dtype=float)
        self.task_rotation = None if task_rotation is None else np.asarray(task_rotation, dtype=float)
        self.ik = DifferentialIK(model, frame)
        r_ft, p_ft = model.frame_pose(np.zeros(model.nq), "ft_frame")
        r_tip, p_tip = model.frame_pose(np.zeros(model.nq), frame)
        self._r_tip_ft = r_tip.T @ r_ft                   # the sensor frame in the tip frame
        # the point torques are taken about: the tip, or `compliance_centre` m beyond it along
        # the frame's z (for a pin: inside the hole, where a remote-centre compliance sits)
        tip = r_ft.T @ (p_tip - p_ft + r_tip[:, 2] * compliance_centre)
        # the wrench about the tip, from the one about the sensor origin: t - tip x f
        self._to_tip = np.eye(6)
        self._to_tip[3:, :3] = -np.array([[0.0, -tip[2], tip[1]], [tip[2], 0.0, -tip[0]],
                                          [-tip[1], tip[0], 0.0]])
        self.compliance_centre = float(compliance_centre)
        self.bounds = bounds
        self.q_cmd: np.ndarray | None = None
        self.pose_cmd: tuple[np.ndarray, np.ndarray] | None = None   # the last commanded (R, p)
        self.wrench = np.zeros(6)      # the last measured applied wrench, task frame
        self.error = np.zeros(6)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(lo, hi) (3,) m, base frame: the box the commanded tip stays in, or None."""
        return self._box

    @bounds.setter
    def bounds(self, box: tuple[np.ndarray, np.ndarray] | None) -> None:
        self._box = None if box is None else (np.asarray(box[0], float), np.asarray(box[1], float))
        self._walls = None if self._box is None else _Walls(*self._box)

    def reset(self, q: np.ndarray) -> None:
        """Start from the robot at q: no offset, the command where the robot is."""
        self.admittance.reset()
        self.q_cmd = np.array(q, dtype=float)

    def rebase(self) -> tuple[np.ndarray, np.ndarray]:
        """Make the last commanded pose the nominal one: the offset restarts from zero, its
        velocity kept. Returns that pose, for the caller to command from. With the task frame
        moving with the tool, its axes then turn with what the admittance has turned (a pin
        pushed along its own axis, not along the axis it started with); with springs, they
        pull toward the new pose from then on."""
        if self.pose_cmd is None:
            raise ControlError("rebase() before the first command(): there is no commanded pose to rebase on")
        self.admittance.x[:] = 0.0
        r, p = self.pose_cmd
        # re-orthonormalized: rebased every few periods, products of rotations would drift
        r = pin.Quaternion(r).normalized().toRotationMatrix()
        self.pose_cmd = (r, p)
        return r, p

    def applied_wrench(self, state: RobotState, frame: np.ndarray) -> np.ndarray:
        """What the tool applies, about the tip, in `frame` (3, 3 in base), from the source."""
        r_ft = self.ik.rotation(state.position) @ self._r_tip_ft
        w = self._to_tip @ self.source.wrench(state, r_ft)
        # both halves rotated to the task frame at once; minus: what the tool applies
        return -(w.reshape(2, 3) @ (r_ft.T @ frame)).ravel()

    def command(self, state: RobotState, nominal: tuple[np.ndarray, np.ndarray],
                reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, qd) setpoint for the next period: nominal tool pose (R, p) plus the admittance
        offset driven by reference - measured applied wrench (task frame)."""
        if self.q_cmd is None:
            self.reset(state.position)
        assert self.q_cmd is not None
        r_nom, p_nom = nominal
        frame = r_nom if self.task_rotation is None else self.task_rotation
        self.wrench = self.applied_wrench(state, frame)
        self.error = self.selection * (np.asarray(reference, dtype=float) - self.wrench)
        x = self.admittance.update(self.error)
        p = p_nom + frame @ x[:3]
        rotated = any(x.tolist()[3:])        # (a NaN counts as turned, and fails the IK)
        if not rotated:
            r = r_nom
        elif self.task_rotation is None:     # frame is r_nom: R_F exp(x) R_F^T R_nom = R_nom exp(x)
            r = r_nom @ pin.exp3(x[3:])
        else:
            r = frame @ pin.exp3(x[3:]) @ frame.T @ r_nom
        if rotated and self.compliance_centre:
            # turned about the compliance centre, not the tip: the tip swings about it
            p = p + (r_nom[:, 2] - r[:, 2]) * self.compliance_centre
        walls = self._walls
        if walls is not None and not within_box(p.tolist(), walls.lo_list, walls.hi_list):
            # at a wall: stop there, no push into it
            inside = np.clip(p, walls.lo, walls.hi)
            a = self.admittance                        # x is a.x: clamp it, and v with it
            before = x[:3] - a.v[:3] * self.period
            x[:3] = frame.T @ (inside - p_nom)
            a.v[:3] = (x[:3] - before) / self.period
            p = inside
        q = self.ik.step(self.q_cmd, r, p)
        qd = (q - self.q_cmd) / self.period
        self.q_cmd = q
        self.pose_cmd = (r, p)
        return q, qd
