"""hgds: the hand-guiding recipe (the paper's HGDS). The tool complies with the operator's
hand under the admittance law in 3-D (orientation too, optionally), within the class box:
the robot's motion follows the wrench, which is what makes these data unlike fsds.

After a planned, unrecorded move to the class's nominal posture and the recorded still
hold (the F/T tare), the operator guides (the sim's guiding hand; on a real robot, a
person) while the controller, fed by the tared F/T sensor, moves the tip along the force.
The reference is zero (logged on /reference/wrench, base frame at the tip); the tip stops
at the box's walls. Runs on any Robot + Operator pair a backend builds.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ftcollect.collect.episodes import (Backend, EpisodeResult, EpisodeSpec, RecipeConfig, RunSummary, collect,
                                        hold_still, log_metadata, log_path)
from ftcollect.logfile import LogWriter
from ftcollect.collect.runner import TickLoop, stamp_ns
from ftcollect.control.admittance import AdmittanceGains, ForceController
from ftcollect.control.safety import SafetyMonitor
from ftcollect.planners import (ArmIK, CollisionChecker, IKError, JointLimits, JointPlanner, PlanningError,
                                get_class, load_ik_classes, time_parametrize)
from ftcollect.robot import GroundTruth

# a light hand moves the tool: 10 N -> 4 cm/s, at most 5 cm/s; the wrist turns at 2 Nm -> 0.5 rad/s
GUIDING = AdmittanceGains(mass=(2.0,) * 3 + (0.02,) * 3, damping=(250.0,) * 3 + (4.0,) * 3,
                          max_speed=0.05, max_angular_speed=0.5, max_offset=1.0, max_rotation=0.5)


@dataclass(frozen=True)
class HgdsConfig(RecipeConfig):
    orientation: bool = False          # comply in orientation too (a twisting hand turns the wrist)
    gains: AdmittanceGains = GUIDING
    approach_fraction: float | None = 0.3


def run_episode(config: HgdsConfig, spec: EpisodeSpec, out_dir: Path, backend: Backend) -> EpisodeResult:
    begin = time.perf_counter()
    cfg = config
    c = get_class(load_ik_classes(cfg.classes_file), cfg.ik_class)
    model, robot, operator = backend(c.scene(cfg.tool, holes=False), spec.seed, cfg.control_period)
    operator.hands_off()
    dt = cfg.control_period
    ik = ArmIK(model)
    monitor = SafetyMonitor(model.position_limits, model.params.velocity_limit, dt, cfg.safety,
                            tip_position=lambda q: ik.forward(q)[1], box=(c.box_min, c.box_max))
    path = log_path(out_dir, "hgds", cfg, spec)
    stop: str | None = None
    segments = 0
    reference = np.zeros(6)
    with robot, LogWriter(path, log_metadata("hgds", cfg, spec, model, reference_frame="base_at_tip"), model.joint_names,
                          with_truth=isinstance(robot, GroundTruth), with_reference=True,
                          reference_frame="base_at_tip") as log:
        loop = TickLoop(robot, monitor, log, reference)
        try:
            goal = np.asarray(c.nominal, dtype=float)
            try:
                plan = JointPlanner(CollisionChecker(model)).plan(robot.read_state().position, goal, seed=spec.seed)
            except PlanningError as exc:
                raise IKError(f"cannot reach the nominal posture of IK class {c.id}: {exc}") from exc
            traj = time_parametrize(plan.waypoints, JointLimits.low_speed(model.params, cfg.approach_speed_fraction), dt)
            TickLoop(robot).run(zip(traj.q, traj.qd))                        # not recorded
            segments += 1
            log.event(stamp_ns(loop.state.stamp), "hgds_start", ik_class=cfg.ik_class, episode=spec.index)
            source = hold_still(loop, model, goal, cfg.still_s, dt, spec.frames)
            selection = (True,) * 6 if cfg.orientation else (True, True, True, False, False, False)
            fc = ForceController(model, source, cfg.gains, dt, selection=selection, task_rotation=np.eye(3),
                                 bounds=(c.box_min, c.box_max))
            s = robot.read_state()
            fc.reset(s.position)
            nominal = fc.ik.pose(s.position)
            operator.guide(spec.seed)
            log.event(stamp_ns(s.stamp), "guide_start", orientation=cfg.orientation)

            def guided() -> Iterator[tuple[np.ndarray, np.ndarray]]:
                while True:
                    yield fc.command(robot.read_state(), nominal, reference)
            loop.run(guided(), limit=spec.frames)
        except IKError as exc:
            stop = str(exc)
        finally:
            frames, stop = loop.frames, stop or loop.stop
            operator.hands_off()
            log.event(stamp_ns(robot.read_state().stamp), "hgds_end", frames=frames, stop=stop)
    return EpisodeResult(index=spec.index, path=path, frames=frames, segments=segments, plan_failures=0,
                         stop_reason=stop, wall_s=time.perf_counter() - begin)


def collect_hgds(config: HgdsConfig, out_dir: str | Path, backend: Backend, *, workers: int = 1,
                 progress: Callable[[EpisodeResult], None] | None = None) -> RunSummary:
    get_class(load_ik_classes(config.classes_file), config.ik_class)
    return collect(run_episode, "hgds", config, out_dir, backend, workers=workers, progress=progress)
