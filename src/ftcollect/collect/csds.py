"""csds: the contact-sliding recipe (the paper's CSDS). On the plate of one IK class, per
contact point:

1. a planned free-space motion to a pose above the point, the pin tilted by a random
   contact angle about a random axis of the plate (and a random yaw about its normal);
2. approach: the nominal pose descends along the normal under admittance control of the
   normal force until contact, then stops there;
3. hold: the normal-force reference is drawn from `force_range` and re-drawn every
   `redraw_s`, for `hold_s`;
4. slide: the nominal pose moves in a straight line to the next point, the force still
   controlled and re-drawn (sliding friction is not controlled);
5. disengage: the normal axis goes back to position control and the tool lifts off.

The controller's wrench comes from a WrenchSource: the tared F/T sensor here, an estimator
for sensorless control. The task frame is the plate's contact frame, z into the plate; the
reference is what the tool applies, [0, 0, f, 0, 0, 0], logged on /reference/wrench each
frame with phase events on /events. Runs on any Robot + Operator pair a backend builds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ftcollect.collect.config import RecipeConfig
from ftcollect.collect.episode import Episode, EpisodeResult, EpisodeSpec
from ftcollect.collect.phases.force import ContactCycle, RandomForce, hold, lift_off, press, slide
from ftcollect.collect.phases.moves import approach, hold_still, move
from ftcollect.collect.pool import Progress, RunSummary, collect
from ftcollect.control.admittance import AdmittanceGains, ForceController
from ftcollect.control.safety import SafetyLimits
from ftcollect.errors import IKError, RecipeError
from ftcollect.planners import ArmIK, IKClass, get_class, load_ik_classes
from ftcollect.robot import Backend

if TYPE_CHECKING:
    from ftcollect.distributed.executor import RayExecutor
from ftcollect.robots.scene import ToolName

NORMAL = 2                                     # the contact frame's z: into the plate
PRESS = (False, False, True, False, False, False)


@dataclass(frozen=True)
class CsdsConfig(RecipeConfig):
    tool: ToolName = "pin20"
    force_range: tuple[float, float] = (4.0, 30.0)     # N, the normal reference
    redraw_s: float = 0.2              # s between reference draws
    hold_s: float = 30.0               # s pressing at each point
    max_contact_angle_deg: float = 15.0
    max_yaw_deg: float = 30.0          # about the plate normal, from the class's nominal
    slide_speed: float = 0.01          # m/s
    max_slide: float = 0.08            # m to the next point
    approach_height: float = 0.015     # m above the plate where a contact starts and ends
    approach_speed: float = 0.005      # m/s down to contact and back up
    contact_threshold: float = 1.0     # N of normal force that means contact
    approach_timeout_s: float = 8.0
    plate_margin: float = 0.03         # m kept from the plate's edges
    gains: AdmittanceGains = AdmittanceGains()
    contact_ceiling: float = 80.0      # N: the safety monitor stops beyond this F/T magnitude

    def safety_limits(self) -> SafetyLimits:
        """The monitor stops beyond the contact ceiling too."""
        return SafetyLimits(**{**asdict(self.safety), "max_force": min(self.safety.max_force, self.contact_ceiling)})

    def __post_init__(self) -> None:
        lo, hi = self.force_range
        if not 0 < lo <= hi:
            raise RecipeError(f"force range {self.force_range} must be 0 < low <= high (N)")
        if hi >= self.contact_ceiling:
            raise RecipeError(f"the force range reaches {hi} N, at the contact ceiling {self.contact_ceiling} N")
        if self.redraw_s < self.control_period or self.hold_s < 0 or self.slide_speed <= 0:
            raise RecipeError("redraw_s must be at least one period, hold_s >= 0, slide_speed > 0")


@dataclass(frozen=True)
class Plane:
    """The plate's contact frame: origin on the top face, z into the plate (base frame)."""

    rotation: np.ndarray     # (3, 3)
    origin: np.ndarray       # (3,) m
    half: np.ndarray         # (2,) m, half size minus the margin

    @classmethod
    def of(cls, c: IKClass, margin: float) -> Plane:
        if c.plate is None:
            raise RecipeError(f"IK class {c.id} has no plate: csds needs one (plate = {{...}} in the class file)")
        from scipy.spatial.transform import Rotation
        r_plate = Rotation.from_euler("xyz", c.plate.rpy_deg, degrees=True).as_matrix()
        half = np.asarray(c.plate.size_xy, dtype=float) / 2 - margin
        if np.any(half <= 0):
            raise RecipeError(f"the plate of IK class {c.id} is smaller than twice the margin {margin} m")
        return cls(r_plate @ np.diag([1.0, -1.0, -1.0]), np.asarray(c.plate.pos, dtype=float), half)

    def point(self, uv: np.ndarray) -> np.ndarray:
        return self.origin + self.rotation[:, :2] @ uv

    @property
    def normal(self) -> np.ndarray:          # out of the plate
        return -self.rotation[:, 2]


def check_run(config: CsdsConfig) -> None:
    """What can be known wrong before the robot moves: the class and its plate."""
    c = get_class(load_ik_classes(config.classes_file, config.robot), config.ik_class)
    Plane.of(c, config.plate_margin)


class _Contacts:
    """Contact points, angles and the poses that reach them, from the episode's seed."""

    def __init__(self, config: CsdsConfig, c: IKClass, plane: Plane, ik: ArmIK, radius: float,
                 rng: np.random.Generator) -> None:
        self.config, self.c, self.plane, self.ik, self.radius, self.rng = config, c, plane, ik, radius, rng
        self.rejected = 0
        # the class's nominal tool yaw about the plate normal: where the yaw range is centred
        r_nom, _ = ik.forward(c.nominal)
        x = plane.rotation.T @ r_nom[:, 0]
        self._yaw0 = float(np.arctan2(x[1], x[0]))

    def rotation(self) -> np.ndarray:
        cfg, r = self.config, self.rng
        yaw = self._yaw0 + np.radians(r.uniform(-cfg.max_yaw_deg, cfg.max_yaw_deg))
        tilt = np.radians(r.uniform(0.0, cfg.max_contact_angle_deg))
        axis = r.uniform(0, 2 * np.pi)
        r_tilt = pin.exp3(tilt * np.array([np.cos(axis), np.sin(axis), 0.0]))
        return self.plane.rotation @ pin.exp3(np.array([0.0, 0.0, yaw])) @ r_tilt

    def clearance(self, rotation: np.ndarray) -> float:
        """Height of the tip above the plate when the tool's lowest edge touches it."""
        tilt = float(np.arccos(np.clip(rotation[:, 2] @ self.plane.rotation[:, 2], -1, 1)))
        return self.radius * float(np.sin(tilt))

    def next(self, uv: np.ndarray | None, q_seed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(uv, next uv, tool rotation, q above the point) reachable on the class branch."""
        cfg, plane = self.config, self.plane
        for _ in range(200):
            a = self.rng.uniform(-plane.half, plane.half) if uv is None else uv
            step = self.rng.normal(size=2)
            b = np.clip(a + step / np.linalg.norm(step) * self.rng.uniform(0.3, 1.0) * cfg.max_slide,
                        -plane.half, plane.half)
            rot = self.rotation()
            lift = self.clearance(rot)
            try:
                poses = [(plane.point(p) + plane.normal * (h + lift)) for p, h in
                         ((a, cfg.approach_height), (a, 0.0), (b, 0.0), (b, cfg.approach_height))]
                qs = [self.ik.solve(rot, p, branch=self.c.branch, seed=q_seed, refine=False).q for p in poses]
            except IKError:
                self.rejected += 1
                uv = None
                continue
            return a, b, rot, qs[0]
        raise RecipeError(f"no reachable contact pose on the plate of IK class {self.c.id} in 200 draws")


def run_episode(config: CsdsConfig, spec: EpisodeSpec, out_dir: Path, backend: Backend) -> EpisodeResult:
    """One episode: above the first contact point (not recorded), the still hold (the F/T
    tare), then contact cycles until spec.frames are recorded."""
    cfg, c = config, get_class(load_ik_classes(config.classes_file, config.robot), config.ik_class)
    plane = Plane.of(c, cfg.plate_margin)
    # the pin stays over the plate (points plate_margin inside its edges): its contacts are
    # computed against the plate's top plane (Plate.contact)
    scene = c.scene(cfg.tool, holes=False, plate_contact="plane")
    with Episode("csds", cfg, spec, out_dir, backend, c, scene, reference_frame="plate_contact",
                 counts=("contacts", "no_contact", "references")) as ep:
        contacts = _Contacts(cfg, c, plane, ep.ik, ep.model.tool.radius, ep.rng)
        uv, uv_next, rot, q_above = contacts.next(None, np.asarray(c.nominal))
        approach(ep, q_above, "the first contact point")
        ep.start()
        source = hold_still(ep, ep.robot.read_state().position)
        fc = ForceController(ep.model, source, cfg.gains, ep.period, selection=PRESS, task_rotation=plane.rotation)
        force = RandomForce(ep, NORMAL, *cfg.force_range, every=max(1, int(round(cfg.redraw_s / ep.period))))
        step = plane.normal * (cfg.approach_speed * ep.period)            # per period, out of the plate
        first = True
        while not ep.done:
            if not first:
                # the slide's end is the next contact point, at a new angle
                uv, uv_next, rot, q_above = contacts.next(uv_next, ep.robot.read_state().position)
                if not move(ep, q_above):
                    continue
            first = False
            if ep.done:
                break
            point = plane.point(uv)
            ep.event("approach", point=point.tolist(), contact_angle_deg=float(np.degrees(
                np.arccos(np.clip(rot[:, 2] @ plane.rotation[:, 2], -1, 1)))))
            fc.selection[:] = PRESS
            fc.reset(ep.robot.read_state().position)
            cycle = ContactCycle(rot, point + plane.normal * (cfg.approach_height + contacts.clearance(rot)))
            ep.reference[:] = 0.0
            force.draw()
            press(ep, fc, cycle, -step, NORMAL, cfg.contact_threshold, int(round(cfg.approach_timeout_s / ep.period)))
            if ep.done:
                break
            if not cycle.touched:
                ep.counts["no_contact"] += 1
                ep.event("no_contact")
                continue
            ep.counts["contacts"] += 1
            ep.event("contact")
            hold(ep, fc, cycle, int(round(cfg.hold_s / ep.period)), force)
            if ep.done:
                break
            slide(ep, fc, cycle, cycle.p + plane.point(uv_next) - point, cfg.slide_speed, force,
                  surface_point=plane.point(uv_next))
            if ep.done:
                break
            lift_off(ep, fc, cycle, step, int(round(cfg.approach_height / cfg.approach_speed / ep.period)))
    return ep.result(rejected_poses=contacts.rejected)


def collect_csds(config: CsdsConfig, out_dir: str | Path, backend: Backend, *, workers: int = 1,
                 progress: Progress | None = None, executor: RayExecutor | None = None) -> RunSummary:
    """Run all episodes (in `workers` processes, or on `executor`'s Ray cluster) and return
    what they wrote."""
    check_run(config)
    return collect(run_episode, "csds", config, out_dir, backend, workers=workers, progress=progress,
                   executor=executor)
