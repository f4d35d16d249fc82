"""pids: the pin-insertion recipe (the paper's PIDS). At the holes of one IK class, trial
after trial:

1. a planned free-space motion to 3 mm above a hole, the pin off the hole's axis by a
   random offset (up to `max_offset`) and tilted by a random angle (up to `max_tilt_deg`)
   about a random horizontal axis;
2. descend: admittance control in the pin-tip frame with the reference [0, 0, 5 N, 0, 0, 0]
   (push along the pin, no lateral force, no torque; the twist about the pin is left to
   position control) until the pin touches;
3. align: the same reference with compliant lateral gains, the pin sliding down the hole's
   lead-in until its end is in the bore;
4. insert: a second set of gains (lower in rotation; the push along the pin's present
   axis, which the bore turns: the nominal pose is rebased on the command every 0.1 s) until
   the pin is `success_depth` deep (success), or it stops making progress for `stall_s`
   (a jam), runs out of time or presses beyond the trial's force ceiling (a failure, logged);
5. retract: let go under a zero reference, then lift along the hole's axis with the speed
   ramped up, sideways compliant, the orientation held, waiting while the pin resists; and
   on to the next hole.

The spring-damper sits at a compliance centre 20 mm beyond the pin's end, inside the hole,
as in a remote-centre compliance: torques are measured and rotations made about it. Stuck in
the bore for a second, the pin backs off for 0.3 s (the walls' friction, reversed, unloads
the moment that would turn it into a wedge) and pushes on.
The wrench comes from the tared F/T sensor (a WrenchSource; an estimator for sensorless
insertion). Each frame logs the reference (/reference/wrench, pin-tip frame); phases and
the outcome of every trial are events.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from ftcollect.collect.config import RecipeConfig
from ftcollect.collect.episode import Episode, EpisodeResult, EpisodeSpec
from ftcollect.collect.phases.insertion import CONTROLLED, Trial, insert, lower, retract
from ftcollect.collect.phases.moves import approach, hold_still, move
from ftcollect.collect.pool import Progress, RunSummary, collect
from ftcollect.control.admittance import AdmittanceGains, ForceController
from ftcollect.errors import IKError, Interrupted, RecipeError
from ftcollect.planners import IKClass, get_class, load_ik_classes
from ftcollect.robot import Backend
from ftcollect.robots.scene import Hole, ToolName

if TYPE_CHECKING:
    from ftcollect.distributed.executor import RayExecutor


def _gains(lateral: float, axial: float, rotation: float) -> AdmittanceGains:
    return AdmittanceGains(mass=(2.0,) * 3 + (0.02,) * 3, damping=(lateral, lateral, axial) + (rotation,) * 3,
                           max_speed=0.01, max_angular_speed=0.2, max_offset=0.05, max_rotation=0.2)


# measured on the simulated VS060 with the 0.1 mm-clearance hole (see the README):
DESCEND = _gains(1000.0, 1000.0, 5.0)       # in the air: 5 N -> 5 mm/s
ALIGN = _gains(500.0, 6000.0, 5.0)          # on the lead-in: compliant sideways, firmer along the pin
INSERT = _gains(4000.0, 2000.0, 2.0)        # in the bore: the pin slides on, finding the axis
PRE_HEIGHT = 0.02                           # m: planned to here above the start
DOWN = np.diag([1.0, -1.0, -1.0])           # the pin along -z of the base


@dataclass(frozen=True)
class PidsConfig(RecipeConfig):
    tool: ToolName = "pin20"
    push: float = 5.0                  # N along the pin: the reference
    start_height: float = 0.003        # m above the rim
    max_offset: float = 0.002          # m, centre misalignment
    max_tilt_deg: float = 5.0
    success_depth: float = 0.018       # m below the rim
    trial_timeout_s: float = 40.0
    stall_s: float = 10.0              # no 0.5 mm of progress in this long: jammed
    force_ceiling: float = 120.0       # N: a trial pressing harder ends as a failure
    torque_ceiling: float = 8.0        # Nm at the sensor, likewise (the monitor stops at 15)
    retract_speed: float = 0.01        # m/s, down onto the hole and out of it
    compliance_centre: float = 0.020   # m beyond the pin's end
    descend: AdmittanceGains = DESCEND
    align: AdmittanceGains = ALIGN
    insert: AdmittanceGains = INSERT
    approach_fraction: float | None = 0.1    # as slowly as it moves: the start is 2 cm above a hole


def class_with_holes(config: PidsConfig) -> IKClass:
    c = get_class(load_ik_classes(config.classes_file, config.robot), config.ik_class)
    if not c.holes:
        raise RecipeError(f"IK class {c.id} has no holes: pids needs one (holes = [...] in the class file)")
    return c


def start_pose(ep: Episode, config: PidsConfig, c: IKClass, hole: Hole, *, exact: bool = False
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
    """(R, p, q) of a trial's start start_height above the hole, misaligned by a random
    offset and tilt (up to max_offset and max_tilt_deg; `exact`: those sizes, in random
    directions); and what was drawn. q is the pose PRE_HEIGHT above it, planned to (the
    planner keeps 5 mm from the fixtures)."""
    rng = ep.rng
    for _ in range(50):
        a = rng.uniform(0, 2 * np.pi)
        size = rng.uniform(0, 1, size=2)
        if exact:
            size[:] = 1.0
        offset = size[0] * config.max_offset * np.array([np.cos(a), np.sin(a), 0.0])
        tilt = np.radians(size[1] * config.max_tilt_deg)
        b = rng.uniform(0, 2 * np.pi)
        rot = DOWN @ pin.exp3(tilt * np.array([np.cos(b), np.sin(b), 0.0]))
        rim = np.asarray(hole.pos, dtype=float)
        # the lowest point of the tilted end face is start_height above the rim
        p = rim + offset + [0.0, 0.0, config.start_height + ep.model.tool.radius * np.sin(tilt)]
        try:
            q = ep.ik.solve(rot, p + [0.0, 0.0, PRE_HEIGHT], branch=c.branch, seed=np.asarray(c.nominal),
                            refine=False).q
        except IKError:
            continue
        return rot, p, q, {"offset_mm": float(np.linalg.norm(offset) * 1e3),
                           "tilt_deg": float(np.degrees(tilt)), "hole": rim.tolist()}
    raise RecipeError(f"no reachable start pose above the hole at {hole.pos}")


def run_episode(config: PidsConfig, spec: EpisodeSpec, out_dir: Path, backend: Backend) -> EpisodeResult:
    """One episode: above the first hole (not recorded), the still hold (the F/T tare), then
    insertion trials hole after hole until spec.frames are recorded."""
    c = class_with_holes(config)
    with Episode("pids", config, spec, out_dir, backend, c, c.scene(config.tool), reference_frame="pin_tip",
                 counts=("trials", "inserted", "failed", "unreachable", "unfinished")) as ep:
        holes = list(c.holes)
        rot, p_start, q_start, drawn = start_pose(ep, config, c, holes[0])
        approach(ep, q_start, "the first hole")
        ep.start()
        source = hold_still(ep, q_start)
        fc = ForceController(ep.model, source, config.descend, ep.period, selection=CONTROLLED,
                             compliance_centre=config.compliance_centre)
        while not ep.done:
            hole = holes[ep.counts["trials"] % len(holes)]
            if ep.counts["trials"] > 0:
                rot, p_start, q_start, drawn = start_pose(ep, config, c, hole)
                if not move(ep, q_start):
                    ep.counts["trials"] += 1           # unreachable this time: the next hole
                    ep.counts["unreachable"] += 1
                    continue
            lower(ep, fc, rot, p_start, PRE_HEIGHT, config.retract_speed)
            if ep.done:
                break
            ep.counts["trials"] += 1
            ep.event("trial_start", **drawn)
            # the pin's end 0.5 mm inside the bore is past the lead-in
            trial = Trial(rim=float(hole.pos[2]), into_bore=float(hole.pos[2]) - hole.chamfer - 0.0005,
                          rotation=rot, p=p_start)
            try:
                insert(ep, fc, trial, config)
            except Interrupted:
                ep.counts["unfinished"] += 1               # Ctrl-C mid-trial
                raise
            if trial.outcome is None:                       # the episode ended mid-trial
                ep.counts["unfinished"] += 1
                break
            ok = trial.outcome == "inserted"
            ep.counts["inserted" if ok else "failed"] += 1
            ep.event("success" if ok else "failure", outcome=trial.outcome, depth_mm=trial.depth * 1e3,
                     seconds=trial.k * ep.period)
            retract(ep, fc, trial, config, PRE_HEIGHT)
    return ep.result()


def collect_pids(config: PidsConfig, out_dir: str | Path, backend: Backend, *, workers: int = 1,
                 progress: Progress | None = None, executor: RayExecutor | None = None) -> RunSummary:
    """Run all episodes (in `workers` processes, or on `executor`'s Ray cluster) and return
    what they wrote."""
    class_with_holes(config)
    return collect(run_episode, "pids", config, out_dir, backend, workers=workers, progress=progress,
                   executor=executor)
