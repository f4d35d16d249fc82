"""fsds: the free-space recipe. Random tool poses of one IK class, joined by planned, timed,
collision-free low-speed motions, while the operator pushes on the tool at random.

Runs on any Robot + Operator pair built by a backend (the simulator's is
`ftcollect.sim.backend.sim_backend`); it never asks which one it drives. Each episode is
one MCAP log. Episodes are independent and seeded from (run seed, episode index), so they
run the same in one process or in several (`workers`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ftcollect.collect.episodes import (Backend, EpisodeResult, EpisodeSpec, RecipeConfig, RunSummary, collect,
                                        hold_still, log_metadata, log_path)
from ftcollect.collect.episodes import episode_specs as specs_of
from ftcollect.logfile import LogWriter
from ftcollect.control.safety import SafetyMonitor
from ftcollect.planners import (ArmIK, CollisionChecker, IKError, JointLimits, JointPlanner,
                                PlanningError, PoseSampler, get_class, load_ik_classes,
                                time_parametrize)
from ftcollect.collect.runner import TickLoop, stamp_ns
from ftcollect.robot import GroundTruth
from ftcollect.robots.model import RobotModel


@dataclass(frozen=True)
class FsdsConfig(RecipeConfig):
    pushes: bool = True


def episode_specs(config: FsdsConfig) -> list[EpisodeSpec]:
    return specs_of(config.seed, config.frames, config.episode_frames)


def episode_path(out_dir: Path, config: FsdsConfig, spec: EpisodeSpec) -> Path:
    return log_path(out_dir, "fsds", config, spec)


def check_run(config: FsdsConfig) -> None:
    """What can be known wrong before the robot moves: the class and its region (collect()
    checks the output directory and the files)."""
    classes = load_ik_classes(config.classes_file)
    c = get_class(classes, config.ik_class)
    # the region must have reachable poses: one draw of the first episode's sampler says so
    model = RobotModel.load(c.scene(config.tool, holes=False))
    PoseSampler(c, classes, model, seed=episode_specs(config)[0].seed).sample()


def run_episode(config: FsdsConfig, spec: EpisodeSpec, out_dir: Path, backend: Backend) -> EpisodeResult:
    """One episode: approach the first pose (not recorded), then record spec.frames frames."""
    begin = time.perf_counter()
    classes = load_ik_classes(config.classes_file)
    c = get_class(classes, config.ik_class)
    model, robot, operator = backend(c.scene(config.tool, holes=False), spec.seed, config.control_period)
    checker = CollisionChecker(model)
    sampler = PoseSampler(c, classes, model, seed=spec.seed, checker=checker)
    planner = JointPlanner(checker)
    limits = JointLimits.low_speed(model.params, config.speed_fraction)
    # the approach to the class region is not recorded: it may go faster
    approach = JointLimits.low_speed(model.params, config.approach_speed_fraction)
    ik = ArmIK(model)
    monitor = SafetyMonitor(model.position_limits, model.params.velocity_limit, config.control_period,
                            config.safety, tip_position=lambda q: ik.forward(q)[1],
                            box=(c.box_min, c.box_max))
    has_truth = isinstance(robot, GroundTruth)
    path = episode_path(out_dir, config, spec)
    segments = failures = 0
    stop: str | None = None
    rng = np.random.default_rng(spec.seed)
    with robot, LogWriter(path, log_metadata("fsds", config, spec, model), model.joint_names, with_truth=has_truth) as log:
        q = robot.read_state().position

        def motions() -> Iterator[tuple[np.ndarray, np.ndarray]]:
            nonlocal q, segments, failures
            while True:
                goal = sampler.sample().q
                try:
                    plan = planner.plan(q, goal, seed=int(rng.integers(2 ** 31)))
                except PlanningError:
                    failures += 1
                    continue                  # the sampler moves on
                traj = time_parametrize(plan.waypoints, approach if segments == 0 else limits,
                                        config.control_period)
                segments += 1
                q = goal
                yield traj.q, traj.qd

        loop = TickLoop(robot, monitor, log)
        try:
            moves = motions()
            TickLoop(robot).run(zip(*next(moves)))           # to the class region, unrecorded
            log.event(stamp_ns(loop.state.stamp), "fsds_start", ik_class=config.ik_class, episode=spec.index)
            # a still, hands-off hold first: what the converter tares the F/T sensor on
            if config.still_s > 0:
                hold_still(loop, model, loop.state.position, config.still_s, config.control_period,
                           spec.frames)
            if config.pushes:
                operator.push_randomly(spec.seed)
            while loop.frames < spec.frames and loop.stop is None:
                seg_q, seg_qd = next(moves)
                loop.run(zip(seg_q, seg_qd), limit=spec.frames)
        except IKError as exc:
            stop = str(exc)
        finally:
            frames, stop = loop.frames, stop or loop.stop
            operator.hands_off()
            log.event(stamp_ns(robot.read_state().stamp), "fsds_end", frames=frames, segments=segments,
                      plan_failures=failures, stop=stop)
    return EpisodeResult(index=spec.index, path=path, frames=frames, segments=segments,
                         plan_failures=failures, stop_reason=stop, wall_s=time.perf_counter() - begin)


FsdsSummary = RunSummary


def collect_fsds(config: FsdsConfig, out_dir: str | Path, backend: Backend, *, workers: int = 1,
                 progress: Callable[[EpisodeResult], None] | None = None) -> RunSummary:
    """Run all episodes (in `workers` processes) and return what they wrote."""
    check_run(config)
    return collect(run_episode, "fsds", config, out_dir, backend, workers=workers, progress=progress)
