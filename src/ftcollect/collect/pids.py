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

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ftcollect.collect.episodes import (Backend, EpisodeResult, EpisodeSpec, RecipeConfig, RecipeError,
                                        RunSummary, collect, hold_still, log_metadata, log_path, move_planned)
from ftcollect.logfile import LogWriter
from ftcollect.collect.runner import TickLoop, stamp_ns
from ftcollect.control.admittance import AdmittanceGains, ForceController
from ftcollect.control.safety import SafetyMonitor
from ftcollect.planners import (ArmIK, CollisionChecker, IKClass, IKError, JointLimits, JointPlanner,
                                get_class, load_ik_classes)
from ftcollect.robot import GroundTruth
from ftcollect.robots.scene import ToolName


def _gains(lateral: float, axial: float, rotation: float) -> AdmittanceGains:
    return AdmittanceGains(mass=(2.0,) * 3 + (0.02,) * 3, damping=(lateral, lateral, axial) + (rotation,) * 3,
                           max_speed=0.01, max_angular_speed=0.2, max_offset=0.05, max_rotation=0.2)


# measured on the simulated VS060 with the 0.1 mm-clearance hole (see the README):
DESCEND = _gains(1000.0, 1000.0, 5.0)       # in the air: 5 N -> 5 mm/s
ALIGN = _gains(500.0, 6000.0, 5.0)          # on the lead-in: compliant sideways, firmer along the pin
INSERT = _gains(4000.0, 2000.0, 2.0)        # in the bore: the pin slides on, finding the axis
CONTROLLED = (True, True, True, True, True, False)    # the twist about the pin: position
PRE_HEIGHT = 0.02                                      # m: planned to here above the start
LATERAL = (True, True, False, False, False, False)   # the retract's lift: sideways compliant only
RELEASE = (True, True, True, False, False, False)
RELEASE_S = 0.3          # s of letting go before the pin is pulled out
RAMP_S = 0.5             # s to reach the retract speed
PULL_LIMIT = 20.0        # N along the pin: above it the lift waits
UNSTICK_S = 1.0          # s without 0.5 mm of progress in the bore: back off
BACKOFF_S = 0.3          # s of pulling back
BACKOFF_PULL = 2.0       # N
REBASE = 10              # periods: in the bore the push follows the pin's axis this often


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
    retract_speed: float = 0.01        # m/s
    compliance_centre: float = 0.020   # m beyond the pin's end
    descend: AdmittanceGains = DESCEND
    align: AdmittanceGains = ALIGN
    insert: AdmittanceGains = INSERT
    approach_fraction: float | None = 0.1    # as slowly as it moves: the start is 2 cm above a hole


def _class_with_holes(config: PidsConfig) -> IKClass:
    c = get_class(load_ik_classes(config.classes_file), config.ik_class)
    if not c.holes:
        raise RecipeError(f"IK class {c.id} has no holes: pids needs one (holes = [...] in the class file)")
    return c


@dataclass
class _Trial:
    depth: float = -1.0            # m of the pin's end below the rim
    best: float = -1.0
    best_k: int = 0
    k: int = 0
    phase: str = "descend"
    outcome: str | None = None
    backoff_until: int = -1        # period the current back-off ends
    unstuck_k: int = 0             # period of the last back-off's end


def run_episode(config: PidsConfig, spec: EpisodeSpec, out_dir: Path, backend: Backend) -> EpisodeResult:
    begin = time.perf_counter()
    cfg = config
    c = _class_with_holes(cfg)
    model, robot, operator = backend(c.scene(cfg.tool), spec.seed, cfg.control_period)
    operator.hands_off()
    dt = cfg.control_period
    ik = ArmIK(model)
    planner = JointPlanner(CollisionChecker(model))
    limits = JointLimits.low_speed(model.params, cfg.speed_fraction)
    monitor = SafetyMonitor(model.position_limits, model.params.velocity_limit, dt, cfg.safety,
                            tip_position=lambda q: ik.forward(q)[1], box=(c.box_min, c.box_max))
    rng = np.random.default_rng(spec.seed)
    path = log_path(out_dir, "pids", cfg, spec)
    counts = {"trials": 0, "inserted": 0, "failed": 0}
    segments = failures = 0
    stop: str | None = None
    reference = np.zeros(6)
    down = np.diag([1.0, -1.0, -1.0])            # the pin along -z of the base
    with robot, LogWriter(path, log_metadata("pids", cfg, spec, model, reference_frame="pin_tip"), model.joint_names,
                          with_truth=isinstance(robot, GroundTruth), with_reference=True,
                          reference_frame="pin_tip") as log:
        loop = TickLoop(robot, monitor, log, reference)

        def start_pose(hole: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
            """(R, p, q) 3 mm above the hole, misaligned; and what was drawn."""
            for _ in range(50):
                a = rng.uniform(0, 2 * np.pi)
                offset = rng.uniform(0, cfg.max_offset) * np.array([np.cos(a), np.sin(a), 0.0])
                tilt = np.radians(rng.uniform(0, cfg.max_tilt_deg))
                b = rng.uniform(0, 2 * np.pi)
                rot = down @ pin.exp3(tilt * np.array([np.cos(b), np.sin(b), 0.0]))
                rim = np.asarray(hole.pos, dtype=float)
                # the lowest point of the tilted end face is start_height above the rim
                p = rim + offset + [0.0, 0.0, cfg.start_height + model.tool.radius * np.sin(tilt)]
                try:     # planned to 2 cm above: the planner keeps 5 mm from the fixtures
                    q = ik.solve(rot, p + [0.0, 0.0, PRE_HEIGHT], branch=c.branch, seed=np.asarray(c.nominal),
                                 refine=False).q
                except IKError:
                    continue
                return rot, p, q, {"offset_mm": float(np.linalg.norm(offset) * 1e3),
                                   "tilt_deg": float(np.degrees(tilt)), "hole": rim.tolist()}
            raise RecipeError(f"no reachable start pose above the hole at {hole.pos}")

        def lower(rot: np.ndarray, p: np.ndarray) -> None:
            """Straight down from the planned pose to the start, position controlled."""
            fc.selection[:] = False
            fc.reset(robot.read_state().position)
            steps = int(np.ceil(PRE_HEIGHT / cfg.retract_speed / dt))
            loop.run((fc.command(robot.read_state(), (rot, p + [0.0, 0.0, PRE_HEIGHT * (1 - k / steps)]), reference)
                      for k in range(1, steps + 1)), limit=spec.frames)

        def retract(rot: np.ndarray, p: np.ndarray, depth: float) -> None:
            """Out of the hole along its axis: first let go (the push and any wedge relaxed
            under a zero reference along and across the pin), then lift with the speed ramped
            up, sideways compliant with the bore's gains and the orientation held (a pin free
            to turn is turned into a wedge by the walls' friction), the lift held while the
            pin resists being pulled."""
            log.event(stamp_ns(loop.state.stamp), "retract")
            fc.selection[:] = RELEASE
            reference[:] = 0.0
            fc.admittance.set_gains(cfg.insert)
            loop.run((fc.command(robot.read_state(), (rot, p), reference) for _ in range(release)), limit=spec.frames)
            fc.selection[:] = LATERAL
            q_now = fc.q_cmd if fc.q_cmd is not None else robot.read_state().position
            r_now, p_now = fc.ik.pose(q_now)
            fc.reset(q_now)
            lift = depth + cfg.start_height + PRE_HEIGHT

            def lifting() -> Iterator[tuple[np.ndarray, np.ndarray]]:
                height, k = 0.0, 0
                while height < lift:
                    s = robot.read_state()
                    if abs(float(fc.wrench[2])) < PULL_LIMIT:        # held in the bore: wait
                        k += 1
                        height = min(lift, height + cfg.retract_speed * dt * min(1.0, k / ramp))
                    yield fc.command(s, (r_now, p_now + [0.0, 0.0, height]), reference)
            loop.run(lifting(), limit=spec.frames)

        def move_to(q_goal: np.ndarray, record: bool) -> bool:
            nonlocal segments, failures
            ok = move_planned(loop, planner, q_goal, limits, dt, int(rng.integers(2 ** 31)), record=record,
                              limit=spec.frames)
            segments, failures = segments + ok, failures + (not ok)
            return ok

        try:
            holes = list(c.holes)
            rot, p_start, q_start, drawn = start_pose(holes[0])
            if not move_to(q_start, record=False):
                raise RecipeError("cannot plan from the start to the first hole")
            log.event(stamp_ns(loop.state.stamp), "pids_start", ik_class=cfg.ik_class, episode=spec.index)
            source = hold_still(loop, model, q_start, cfg.still_s, dt, spec.frames)
            fc = ForceController(model, source, cfg.descend, dt, selection=CONTROLLED,
                                 compliance_centre=cfg.compliance_centre)
            trial_frames = int(round(cfg.trial_timeout_s / dt))
            release, ramp = int(round(RELEASE_S / dt)), int(round(RAMP_S / dt))
            unstick_after, backoff = int(round(UNSTICK_S / dt)), int(round(BACKOFF_S / dt))
            stall = int(round(cfg.stall_s / dt))
            while loop.frames < spec.frames and loop.stop is None:
                hole = holes[counts["trials"] % len(holes)]
                if counts["trials"] > 0:
                    rot, p_start, q_start, drawn = start_pose(hole)
                    if not move_to(q_start, record=True):
                        counts["trials"] += 1           # unreachable this time: the next hole
                        continue
                lower(rot, p_start)
                if loop.frames >= spec.frames or loop.stop is not None:
                    break
                counts["trials"] += 1
                rim = float(hole.pos[2])
                log.event(stamp_ns(loop.state.stamp), "trial_start", **drawn)
                fc.selection[:] = CONTROLLED
                fc.admittance.set_gains(cfg.descend)
                fc.reset(robot.read_state().position)
                reference[:] = [0.0, 0.0, cfg.push, 0.0, 0.0, 0.0]
                trial = _Trial()
                nominal = [rot, p_start]
                into_bore = rim - hole.chamfer - 0.0005         # the end 0.5 mm inside the bore

                def unstick(trial: _Trial, stamp: float) -> None:
                    """Stuck in the bore (no progress for UNSTICK_S): pull back gently for
                    BACKOFF_S, which reverses the walls' friction and the moment it puts on
                    the pin (pushed on, that moment turns the pin into a wedge), then push on."""
                    if trial.k == trial.backoff_until:
                        reference[2] = cfg.push
                        trial.unstuck_k = trial.k
                    elif trial.k > trial.backoff_until and min(trial.k - trial.best_k,
                                                               trial.k - trial.unstuck_k) > unstick_after:
                        reference[2] = -BACKOFF_PULL
                        trial.backoff_until = trial.k + backoff
                        log.event(stamp_ns(stamp), "back_off", depth_mm=trial.depth * 1e3)

                def inserting() -> Iterator[tuple[np.ndarray, np.ndarray]]:
                    for _ in range(trial_frames):
                        s = robot.read_state()
                        tip = fc.ik.pose(s.position)[1]
                        trial.depth = rim - float(tip[2])
                        if trial.depth > trial.best + 0.0005:
                            trial.best, trial.best_k = trial.depth, trial.k
                        if trial.phase == "descend" and fc.wrench[2] > 1.0:
                            trial.phase = "align"
                            fc.admittance.set_gains(cfg.align)
                            log.event(stamp_ns(s.stamp), "contact")
                        if trial.phase == "align" and tip[2] < into_bore:
                            trial.phase = "insert"
                            fc.admittance.set_gains(cfg.insert)
                            log.event(stamp_ns(s.stamp), "insert", depth_mm=trial.depth * 1e3)
                        if trial.phase == "insert" and trial.k % REBASE == 0:
                            # pushed along the pin as it is now, which the bore has turned
                            # toward its axis: along the start's tilted axis the push would
                            # press the pin into the wall (5 deg: 9 % of it sideways)
                            nominal[:] = fc.rebase()
                        if trial.depth >= cfg.success_depth:
                            trial.outcome = "inserted"
                            return
                        raw = s.wrench if s.wrench is not None else np.zeros(6)
                        if float(np.linalg.norm(fc.wrench[:3])) > cfg.force_ceiling or \
                                float(np.linalg.norm(raw[3:])) > cfg.torque_ceiling:
                            trial.outcome = "force_ceiling"
                            return
                        if trial.phase != "descend" and trial.k - trial.best_k > stall:
                            trial.outcome = "jammed"
                            return
                        if trial.phase == "insert":
                            unstick(trial, s.stamp)
                        trial.k += 1
                        yield fc.command(s, (nominal[0], nominal[1]), reference)
                    trial.outcome = "timeout"
                loop.run(inserting(), limit=spec.frames)
                if trial.outcome is None:                       # the episode ended mid-trial
                    break
                ok = trial.outcome == "inserted"
                counts["inserted" if ok else "failed"] += 1
                log.event(stamp_ns(loop.state.stamp), "success" if ok else "failure", outcome=trial.outcome,
                          depth_mm=trial.depth * 1e3, seconds=trial.k * dt)
                retract(nominal[0], nominal[1], max(trial.depth, 0.0))
        except (IKError, RecipeError) as exc:
            stop = str(exc)
        finally:
            frames, stop = loop.frames, stop or loop.stop
            log.event(stamp_ns(robot.read_state().stamp), "pids_end", frames=frames, stop=stop, **counts)
    return EpisodeResult(index=spec.index, path=path, frames=frames, segments=segments, plan_failures=failures,
                         stop_reason=stop, wall_s=time.perf_counter() - begin, counts=counts)


def collect_pids(config: PidsConfig, out_dir: str | Path, backend: Backend, *, workers: int = 1,
                 progress: Callable[[EpisodeResult], None] | None = None) -> RunSummary:
    _class_with_holes(config)
    return collect(run_episode, "pids", config, out_dir, backend, workers=workers, progress=progress)
