"""What every recipe shares: episodes seeded from (run seed, index), the output checks, and
running the episodes in one process or several.

An episode is one MCAP log. Episodes are independent, so they run the same in one process
or in `workers` forked ones.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from ftcollect.errors import LogError
from ftcollect.collect.runner import TickLoop, stamp_ns
from ftcollect.control.safety import SafetyLimits
from ftcollect.control.wrench import FTWrenchSource
from ftcollect.errors import FtcollectError, RecipeError
from ftcollect.planners import JointLimits, JointPlanner, PlanningError, time_parametrize
from ftcollect.robots.scene import ToolName

Backend = Callable[..., tuple[Any, Any, Any]]    # (scene, seed, control_period) -> (model, robot, operator)



@dataclass(frozen=True)
class EpisodeSpec:
    index: int
    seed: int
    frames: int


@dataclass(frozen=True)
class EpisodeResult:
    index: int
    path: Path
    frames: int
    segments: int                     # planned free-space motions
    plan_failures: int
    stop_reason: str | None
    wall_s: float
    counts: dict[str, int] = field(default_factory=dict)   # recipe-specific tallies


def episode_specs(seed: int, frames: int, episode_frames: int) -> list[EpisodeSpec]:
    """The episodes of a run: each seeded from (run seed, index) only."""
    if frames < 1 or episode_frames < 1:
        raise FtcollectError("frames and episode frames must be at least 1")
    specs, left, k = [], frames, 0
    while left > 0:
        s = int(np.random.SeedSequence([seed, k]).generate_state(1)[0])
        specs.append(EpisodeSpec(index=k, seed=s, frames=min(left, episode_frames)))
        left -= episode_frames
        k += 1
    return specs


def check_output(out_dir: Path, paths: Sequence[Path]) -> None:
    """The output directory is writable and none of the logs exists yet."""
    probe = out_dir / ".ftcollect_write_test"
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise LogError(f"cannot write to {out_dir}: {exc.strerror}; choose a writable --out") from exc
    for p in paths:
        if p.exists() or p.with_name(p.name + ".active").exists():
            raise LogError(f"{p} exists; logs are never overwritten: choose another --out or --seed")


@dataclass(frozen=True)
class RecipeConfig:
    """What every recipe's config holds (and every recipe command's options set); each
    recipe's config adds its own fields and its tool's default."""

    ik_class: int = 1
    frames: int = 6000                 # recorded frames in all, over all episodes
    episode_frames: int = 6000         # frames per episode (one log each), 60 s at 100 Hz
    seed: int = 0
    control_period: float = 0.010      # s
    tool: ToolName = "sphere50"
    classes_file: str | None = None    # the IK class file; None: the robot's
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    speed_fraction: float = 0.1        # of the robot's velocity/acceleration limits, recorded moves
    # of the limits, the unrecorded move to the start; None: 3x speed_fraction, at most 1
    approach_fraction: float | None = None
    still_s: float = 1.0               # s of the recorded hands-off hold at the start: the F/T tare

    @property
    def approach_speed_fraction(self) -> float:
        return min(1.0, 3 * self.speed_fraction) if self.approach_fraction is None else self.approach_fraction

    def safety_limits(self) -> SafetyLimits:
        """What the safety monitor of an episode stops at."""
        return self.safety


@dataclass(frozen=True)
class RunSummary:
    episodes: list[EpisodeResult]
    wall_s: float
    control_period: float

    @property
    def frames(self) -> int:
        return sum(e.frames for e in self.episodes)

    @property
    def real_time_factor(self) -> float:
        return self.frames * self.control_period / self.wall_s if self.wall_s > 0 else 0.0

    def count(self, name: str) -> int:
        return sum(e.counts.get(name, 0) for e in self.episodes)


Job = TypeVar("Job")


def run_episodes(jobs: Sequence[Job], run_one: Callable[[Job], EpisodeResult], control_period: float, *,
                 workers: int = 1, progress: Callable[[EpisodeResult], None] | None = None) -> RunSummary:
    """Run `run_one` on every job (in `workers` processes), in order."""
    begin = time.perf_counter()
    results: list[EpisodeResult] = []
    if workers <= 1:
        for job in jobs:
            results.append(run_one(job))
            if progress:
                progress(results[-1])
    else:
        with _pool_context().Pool(workers) as pool:
            for r in pool.imap(run_one, jobs):
                results.append(r)
                if progress:
                    progress(r)
    return RunSummary(episodes=results, wall_s=time.perf_counter() - begin, control_period=control_period)


def _pool_context():
    # fork where the platform has it: the workers inherit the imported libraries (MuJoCo,
    # Pinocchio, OMPL, the ROS type store) instead of importing them again (~1 s each)
    methods = mp.get_all_start_methods()
    return mp.get_context("fork" if "fork" in methods else "spawn")


def log_path(out_dir: Path, recipe: str, config: Any, spec: EpisodeSpec) -> Path:
    """NAME of an episode's log: RECIPE_ikCLASS_sSEED_eINDEX.mcap."""
    return out_dir / f"{recipe}_ik{config.ik_class}_s{config.seed}_e{spec.index:04d}.mcap"


def log_metadata(recipe: str, config: Any, spec: EpisodeSpec, model: Any, **extra: Any) -> dict[str, Any]:
    """The `ftcollect` metadata record of an episode's log."""
    tool = model.tool
    return {
        "recipe": recipe, "config": asdict(config), "ik_class": config.ik_class,
        "seed": config.seed, "episode": spec.index, "episode_seed": spec.seed,
        "robot": model.params.name, "model_hash": model.model_hash,
        "tool": {"name": tool.name, "mass": tool.mass, "com": tool.com.tolist(), "tip": tool.tip.tolist()},
        "ft_frame": "ft_frame", "control_period": config.control_period, **extra,
    }


def hold_still(loop: TickLoop, model: Any, q: np.ndarray, seconds: float, period: float,
               limit: int) -> FTWrenchSource:
    """The recorded, hands-off hold each episode starts with (events still_start/still_end):
    what the converter removes the F/T bias on, and the tared sensor a force controller uses."""
    log = loop.log
    assert log is not None
    robot = loop.robot
    readings, rotations = [], []

    def held() -> Iterator[tuple[np.ndarray, None]]:
        for _ in range(int(round(seconds / period))):
            s = robot.read_state()
            if s.wrench is not None:
                readings.append(s.wrench)
                rotations.append(model.sensor_rotation(s.position))
            yield q, None
    log.event(stamp_ns(loop.state.stamp), "still_start")
    loop.run(held(), limit=limit)
    log.event(stamp_ns(loop.state.stamp), "still_end")
    if not readings:
        return FTWrenchSource(model.tool)
    return FTWrenchSource.tared(model.tool, np.array(readings), np.array(rotations))


RunEpisode = Callable[[Any, EpisodeSpec, Path, Backend], EpisodeResult]


def collect(run_episode: RunEpisode, recipe: str, config: Any, out_dir: str | Path, backend: Backend, *,
            workers: int = 1, progress: Callable[[EpisodeResult], None] | None = None) -> RunSummary:
    """Check the output, then run every episode of `config` (a recipe config with seed,
    frames and episode_frames) with the recipe's `run_episode(config, spec, out_dir,
    backend)`, a module-level function (worker processes receive it by name), in `workers`
    processes."""
    out = Path(out_dir)
    specs = episode_specs(config.seed, config.frames, config.episode_frames)
    check_output(out, [log_path(out, recipe, config, s) for s in specs])
    jobs = [(run_episode, config, spec, out, backend) for spec in specs]
    return run_episodes(jobs, _run_job, config.control_period, workers=workers, progress=progress)


def _run_job(job: tuple[RunEpisode, Any, EpisodeSpec, Path, Backend]) -> EpisodeResult:
    run_episode, *args = job
    return run_episode(*args)


def move_planned(loop: TickLoop, planner: JointPlanner, goal: np.ndarray, limits: JointLimits, period: float,
                 seed: int, *, record: bool = True, limit: int | None = None) -> bool:
    """Plan from where the robot is to `goal`, time it and run it (recorded through `loop`,
    or not); the reference, if any, is zero meanwhile. False when no plan was found."""
    robot = loop.robot
    try:
        plan = planner.plan(robot.read_state().position, goal, seed=seed)
    except PlanningError:
        return False
    traj = time_parametrize(plan.waypoints, limits, period)
    if loop.reference is not None:
        loop.reference[:] = 0.0
    (loop if record else TickLoop(robot)).run(zip(traj.q, traj.qd), limit=limit if record else None)
    return True
