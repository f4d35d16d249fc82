"""spiral: in-contact spiral sliding under force control (the paper's Sec. V-B, Table III).

On the plate of one IK class: a planned move above a point of the plate with the pin tilted
10 degrees from the plate's normal (a random axis and yaw, from the episode's seed); the F/T
tare; the press under admittance control of the normal force to 20 N until the loop's force
is stable there (within 10 % for 0.5 s: the paper slides "once the force was stabilized");
the hold, still and pressed (the paper's static 3-8 s), then a slide along an Archimedean spiral r = pitch * θ / 2π
out from the contact point at constant speed along the curve, a trajectory the csds recipe
never makes (it slides straight), the normal force still controlled; and lift-off.

The force loop closes on the experiment's controller: an estimator, or the F/T sensor (the
reference run). The sensor stays mounted and is the measurement: the outcome is the normal
force the tool applied as the sensor measured it, its RMS error from the reference over the
hold and the spiral, and whether the task was done (contact made, the spiral completed, the
error within `tolerance` of the reference). An estimator that does not sense the contact
never finds the plate: the press pushes its commanded tip down to `max_press_depth` (5 mm) into
the plate (the arm's compliance and the force ceiling of the safety monitor stop it there or
before), then backs up.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ftcollect.collect.config import RecipeConfig
from ftcollect.collect.csds import NORMAL, PRESS, Plane
from ftcollect.collect.episode import Episode, EpisodeResult, EpisodeSpec
from ftcollect.collect.phases.force import ContactCycle, lift_off
from ftcollect.collect.phases.moves import approach, hold_still
from ftcollect.collect.pool import Progress, RunSummary, collect
from ftcollect.control.admittance import AdmittanceGains, ForceController
from ftcollect.control.safety import SafetyLimits
from ftcollect.errors import IKError, RecipeError
from ftcollect.experiments.estimators import check_period
from ftcollect.experiments.common import Estimators, finish, loop_source, observe, rms
from ftcollect.experiments.trace import TraceData
from ftcollect.planners import IKClass, get_class, load_ik_classes
from ftcollect.robot import Backend
from ftcollect.robots.scene import ToolName


@dataclass(frozen=True)
class SpiralConfig(RecipeConfig, Estimators):
    tool: ToolName = "pin20"
    force: float = 20.0                # N, the normal reference
    contact_angle_deg: float = 10.0    # the pin's tilt from the plate's normal
    max_yaw_deg: float = 30.0          # about the normal, from the class's nominal
    hold_s: float = 5.0                # s pressed and still before the spiral
    turns: float = 2.0
    pitch: float = 0.010               # m between the spiral's turns
    slide_speed: float = 0.01          # m/s along the spiral
    approach_height: float = 0.015     # m above the plate where the press starts
    approach_speed: float = 0.005      # m/s
    contact_threshold: float = 1.0     # N of (estimated) normal force that means contact
    # the hold starts once the force is stable (the paper: "slid ... once the force was
    # stabilized"): the loop's normal force within settle_band of the reference for settle_s
    settle_s: float = 0.5
    settle_band: float = 0.1           # of the reference
    settle_timeout_s: float = 8.0
    max_press_depth: float = 0.005     # m below the plate's surface the commanded tip may press
    approach_timeout_s: float = 8.0
    plate_margin: float = 0.03         # m kept from the plate's edges
    gains: AdmittanceGains = AdmittanceGains()
    contact_ceiling: float = 80.0      # N: the safety monitor stops beyond this F/T magnitude
    tolerance: float = 0.2             # of the reference: the RMS normal-force error that passes

    def safety_limits(self) -> SafetyLimits:
        return SafetyLimits(**{**asdict(self.safety), "max_force": min(self.safety.max_force, self.contact_ceiling)})

    def __post_init__(self) -> None:
        if not 0 < self.force < self.contact_ceiling:
            raise RecipeError(f"--force {self.force} N must be above 0 and below the contact ceiling "
                              f"{self.contact_ceiling} N")
        if self.turns <= 0 or self.pitch <= 0 or self.slide_speed <= 0 or self.hold_s < 0:
            raise RecipeError("the spiral needs turns > 0, pitch > 0, slide speed > 0 and hold >= 0")

    @property
    def radius(self) -> float:
        return self.turns * self.pitch


def spiral(pitch: float, turns: float, speed: float, period: float) -> np.ndarray:
    """(k, 2) m: points of the Archimedean spiral r = pitch θ / 2π from its centre, one per
    period at `speed` m/s along the curve."""
    theta = np.linspace(0.0, 2 * np.pi * turns, 20000)
    r = pitch * theta / (2 * np.pi)
    xy = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    along = np.arange(1, int(np.ceil(s[-1] / (speed * period))) + 1) * speed * period
    along = np.minimum(along, s[-1])
    return np.stack([np.interp(along, s, xy[:, 0]), np.interp(along, s, xy[:, 1])], axis=1)


def _start(ep: Episode, cfg: SpiralConfig, plane: Plane, c: IKClass, radius: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(centre uv, tool rotation, q above the centre, tip clearance) with the whole spiral
    reachable on the class's branch."""
    nominal, branch = np.asarray(c.nominal, dtype=float), c.branch
    r_nom, _ = ep.ik.forward(nominal)
    x = plane.rotation.T @ r_nom[:, 0]
    yaw0 = float(np.arctan2(x[1], x[0]))
    room = plane.half - cfg.radius
    if np.any(room < 0):
        raise RecipeError(f"a spiral of radius {cfg.radius * 1e3:.0f} mm does not fit on the plate of IK class "
                          f"{ep.config.ik_class} (half size {np.round(plane.half * 1e3).tolist()} mm inside the margin)")
    tilt = np.radians(cfg.contact_angle_deg)
    ring = cfg.radius * np.array([[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 9)[:-1]])
    for _ in range(100):
        uv = ep.rng.uniform(-room, room)
        yaw = yaw0 + np.radians(ep.rng.uniform(-cfg.max_yaw_deg, cfg.max_yaw_deg))
        axis = ep.rng.uniform(0, 2 * np.pi)
        rot = plane.rotation @ pin.exp3(np.array([0.0, 0.0, yaw])) @ pin.exp3(
            tilt * np.array([np.cos(axis), np.sin(axis), 0.0]))
        lift = radius * float(np.sin(tilt))           # the tip above the plate when the edge touches
        try:
            q = ep.ik.solve(rot, plane.point(uv) + plane.normal * (cfg.approach_height + lift), branch=branch,
                            seed=nominal, refine=False).q
            for p in ring:
                ep.ik.solve(rot, plane.point(uv + p) + plane.normal * lift, branch=branch, seed=q, refine=False)
        except IKError:
            continue
        return uv, rot, q, lift
    raise RecipeError(f"no reachable spiral on the plate of IK class {ep.config.ik_class} in 100 draws")


def run_episode(config: SpiralConfig, spec: EpisodeSpec, out_dir: Path, backend: Backend) -> EpisodeResult:
    """One spiral: above the plate (not recorded), the tare, press, hold, spiral, lift-off."""
    cfg, c = config, get_class(load_ik_classes(config.classes_file, config.robot), config.ik_class)
    plane = Plane.of(c, cfg.plate_margin)
    scene = c.scene(cfg.tool, holes=False, plate_contact="plane")
    ft = None
    outcome: dict = {"touched": False, "completed": False}
    with Episode("spiral", cfg, spec, out_dir, backend, c, scene, reference_frame="plate_contact") as ep:
        trace = observe(ep, cfg)
        uv, rot, q_above, lift = _start(ep, cfg, plane, c, ep.model.tool.radius)
        point = plane.point(uv)
        outcome.update(point=point, contact_angle_deg=cfg.contact_angle_deg)
        approach(ep, q_above, "above the plate")
        ep.start()
        ft = hold_still(ep, q_above)
        fc = ForceController(ep.model, loop_source(cfg, trace, ft, spec.seed), cfg.gains, ep.period, selection=PRESS,
                             task_rotation=plane.rotation)
        fc.reset(ep.robot.read_state().position)
        cycle = ContactCycle(rot, point + plane.normal * (cfg.approach_height + lift))
        ep.reference[:] = [0.0, 0.0, cfg.force, 0.0, 0.0, 0.0]
        trace.phase = "press"
        ep.event("press")
        _press(ep, fc, cycle, plane, cfg)
        outcome["touched"] = cycle.touched
        if cycle.touched and not ep.done:
            ep.event("contact")
            trace.phase = "settle"
            outcome["settled_s"] = _settle(ep, fc, cycle, cfg)
            ep.event("settled" if outcome["settled_s"] is not None else "not_settled")
            trace.phase = "hold"
            ep.event("hold_start")
            ep.loop.run(_pressed(ep, fc, cycle, [cycle.p] * int(round(cfg.hold_s / ep.period))))
            if not ep.done:
                trace.phase = "spiral"
                ep.event("spiral_start", radius=cfg.radius, turns=cfg.turns)
                path = spiral(cfg.pitch, cfg.turns, cfg.slide_speed, ep.period)
                p0 = cycle.p.copy()
                ran = ep.loop.run(_pressed(ep, fc, cycle, [p0 + plane.rotation[:, :2] @ uv_ for uv_ in path]))
                outcome["completed"] = ran == len(path)
                ep.event("spiral_end")
            if not ep.done:
                trace.phase = "lift"
                lift_off(ep, fc, cycle, plane.normal * (cfg.approach_speed * ep.period),
                         int(round(cfg.approach_height / cfg.approach_speed / ep.period)))
        elif not ep.done:
            ep.event("no_contact")                   # back up, position controlled
            trace.phase = "lift"
            lift_off(ep, fc, cycle, plane.normal * (cfg.approach_speed * ep.period),
                     int(round((cfg.approach_height + cfg.max_press_depth) / cfg.approach_speed / ep.period)))
    finish(ep, trace, ft, outcome, lambda data: _score(ep, cfg, plane, data, outcome))
    return ep.result(touched=int(outcome["touched"]), completed=int(outcome["completed"]))


def _press(ep: Episode, fc: ForceController, cycle: ContactCycle, plane: Plane, cfg: SpiralConfig) -> None:
    """The recipes' press (the nominal pose down along the normal until the controller's
    wrench says contact), its commanded tip kept within max_press_depth below the plate's
    surface: a controller that does not sense the contact is not pushed further into it."""
    step = -plane.normal * (cfg.approach_speed * ep.period)
    floor = float(plane.origin @ plane.rotation[:, 2]) + cfg.max_press_depth     # depth along z into the plate

    def pressing() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        for _ in range(int(round(cfg.approach_timeout_s / ep.period))):
            s = ep.robot.read_state()
            cycle.p = cycle.p + step
            command = fc.command(s, (cycle.rotation, cycle.p), ep.reference)
            touched = fc.wrench[NORMAL] > cfg.contact_threshold
            assert fc.pose_cmd is not None
            yield command
            if touched:
                cycle.touched = True
                return
            if float(fc.pose_cmd[1] @ plane.rotation[:, 2]) > floor:
                ep.event("press_limit", depth_mm=cfg.max_press_depth * 1e3)
                return
    ep.loop.run(pressing())


def _settle(ep: Episode, fc: ForceController, cycle: ContactCycle, cfg: SpiralConfig) -> float | None:
    """Pressed at the contact point until the loop's normal force has stayed within
    settle_band of the reference for settle_s (s from the contact), or settle_timeout_s
    passed (None). An estimator whose bias says contact in the air goes on pressing under
    admittance here until it senses the plate, as the sensor would."""
    need = max(1, int(round(cfg.settle_s / ep.period)))
    band = cfg.settle_band * cfg.force
    state = {"in_band": 0, "k": 0}

    def pressing() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        for _ in range(int(round(cfg.settle_timeout_s / ep.period))):
            s = ep.robot.read_state()
            command = fc.command(s, (cycle.rotation, cycle.p), ep.reference)
            state["in_band"] = state["in_band"] + 1 if abs(fc.wrench[NORMAL] - cfg.force) <= band else 0
            state["k"] += 1
            yield command
            if state["in_band"] >= need:
                return
    ep.loop.run(pressing())
    return state["k"] * ep.period if state["in_band"] >= need else None


def _pressed(ep: Episode, fc: ForceController, cycle: ContactCycle, nominal: list[np.ndarray]
             ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    for p in nominal:
        s = ep.robot.read_state()
        cycle.p = p
        yield fc.command(s, (cycle.rotation, cycle.p), ep.reference)


def normal_force(data: TraceData, plane: Plane, which: str = "measured") -> np.ndarray:
    """(N,) N: the force the tool applied along the plate's normal (into it), from the
    sensor-frame wrench `which` (measured or truth)."""
    w = getattr(data, which)
    assert data.rotations is not None
    return -np.einsum("nij,nj,i->n", data.rotations, w[:, :3], plane.rotation[:, 2])


def _score(ep: Episode, cfg: SpiralConfig, plane: Plane, data: TraceData, outcome: dict[str, Any]
           ) -> dict[str, Any]:
    """The normal force as the sensor measured it over the hold and the spiral, against the
    reference; passed: contact made, the spiral completed without a stop, the RMS error
    within tolerance."""
    pressed = data.mask("hold", "spiral")
    measured = normal_force(data, plane)
    f, truth = measured[pressed], normal_force(data, plane, "truth")[pressed]
    sliding = measured[data.mask("spiral")]
    score: dict[str, Any] = {"reference_n": cfg.force, "tolerance_n": cfg.tolerance * cfg.force,
                             "pressed_frames": int(pressed.sum())}
    if len(f):
        score.update(normal_mean_n=float(f.mean()), normal_rms_error_n=rms(f - cfg.force),
                     normal_max_error_n=float(np.abs(f - cfg.force).max()),
                     spiral_rms_error_n=rms(sliding - cfg.force) if len(sliding) else None,
                     true_normal_rms_error_n=rms(truth - cfg.force) if np.isfinite(truth).all() else None)
    score["passed"] = bool(outcome["touched"] and outcome["completed"] and ep.stop is None and len(f)
                           and score["normal_rms_error_n"] <= cfg.tolerance * cfg.force)
    return score


def collect_spiral(config: SpiralConfig, out_dir: str | Path, backend: Backend, *, workers: int = 1,
                   progress: Progress | None = None) -> RunSummary:
    get_class(load_ik_classes(config.classes_file, config.robot), config.ik_class)
    check_period(config.estimators, config.labels, config.control_period)
    return collect(run_episode, "spiral", config, out_dir, backend, workers=workers, progress=progress)
