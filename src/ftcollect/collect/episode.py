"""One episode of a recipe: its seed, its log's name and metadata, and `Episode`, the context
that builds what every recipe needs, writes the episode's first and last events and says
what the episode did.

An episode is one MCAP log, seeded from (run seed, episode index) only, so that episodes
run the same in one process or in several.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from ftcollect.collect.config import RecipeConfig
from ftcollect.collect.tick_loop import TickLoop, stamp_ns
from ftcollect.control.safety import SafetyMonitor
from ftcollect.errors import HardwareFault, IKError, Interrupted, PlanningError, RecipeError
from ftcollect.logfile import LogWriter, effort_record
from ftcollect.logfile import tap as live_tap
from ftcollect.planners import (ArmIK, CollisionChecker, IKClass, JointLimits, JointPlanner, PoseSampler, get_class,
                               load_ik_classes)
from ftcollect.robot import Backend, Described, GroundTruth, Robot, Simulated, effort_quantity_of
from ftcollect.robots.model import RobotModel
from ftcollect.robots.scene import SceneConfig

# what ends an episode early without failing the run: logged as the episode's stop reason
STOPS = (IKError, PlanningError, RecipeError)


@dataclass(frozen=True)
class EpisodeSpec:
    index: int
    seed: int
    frames: int


def episode_specs(seed: int, frames: int, episode_frames: int) -> list[EpisodeSpec]:
    """The episodes of a run: each seeded from (run seed, index) only."""
    if frames < 1 or episode_frames < 1:
        raise RecipeError("frames and episode frames must be at least 1")
    specs, left, k = [], frames, 0
    while left > 0:
        s = int(np.random.SeedSequence([seed, k]).generate_state(1)[0])
        specs.append(EpisodeSpec(index=k, seed=s, frames=min(left, episode_frames)))
        left -= episode_frames
        k += 1
    return specs


@dataclass(frozen=True)
class EpisodeResult:
    index: int
    path: Path | str                  # the log; a URL where it went to an object store (distributed/)
    frames: int
    segments: int                     # planned free-space motions
    plan_failures: int
    stop_reason: str | None
    wall_s: float
    counts: dict[str, int] = field(default_factory=dict)   # recipe-specific tallies
    written: bool = True              # False: interrupted before its first frame, so no log


def check_region(config: RecipeConfig) -> None:
    """The config's IK class exists and its region has reachable poses: one draw of the
    first episode's sampler says so (IKClassError or IKError otherwise)."""
    classes = load_ik_classes(config.classes_file, config.robot)
    c = get_class(classes, config.ik_class)
    model = RobotModel.load(c.scene(config.tool, holes=False))
    first = episode_specs(config.seed, config.frames, config.episode_frames)[0]
    PoseSampler(c, classes, model, seed=first.seed).sample()


def log_path(out_dir: Path, recipe: str, config: RecipeConfig, spec: EpisodeSpec) -> Path:
    """NAME of an episode's log: RECIPE_ikCLASS_sSEED_eINDEX.mcap."""
    return out_dir / f"{recipe}_ik{config.ik_class}_s{config.seed}_e{spec.index:04d}.mcap"


def log_metadata(recipe: str, config: RecipeConfig, spec: EpisodeSpec, model: RobotModel,
                 **extra: Any) -> dict[str, Any]:
    """The `ftcollect` metadata record of an episode's log (logfile/format.py)."""
    tool = model.tool
    return {
        "recipe": recipe, "config": asdict(config), "ik_class": config.ik_class,
        "seed": config.seed, "episode": spec.index, "episode_seed": spec.seed,
        "robot": model.params.name, "model_hash": model.model_hash,
        # what the arm was planned with: "vs060", "ur5e" or a description directory's path
        "description": model.scene.robot,
        "tool": {"name": tool.name, "mass": tool.mass, "com": tool.com.tolist(), "tip": tool.tip.tolist()},
        "ft_frame": "ft_frame", "control_period": config.control_period, **extra,
    }


def robot_metadata(robot: Robot) -> dict[str, Any]:
    """What an episode's log metadata says of its robot (connected: a real robot reports
    itself over its link): "effort", what its states' effort is ({"quantity", "unit"}:
    logfile/format.py), for a Described robot "hardware", its description(), and for a
    Simulated one "simulator", its simulation() (the drives' realism profile)."""
    out: dict[str, Any] = {"effort": effort_record(effort_quantity_of(robot))}
    if isinstance(robot, Described):
        out["hardware"] = robot.description()
    if isinstance(robot, Simulated):
        out["simulator"] = robot.simulation()
    return out


class Episode:
    """What one episode of `recipe` works with, built from its config and spec.

    Use as a context manager around the recipe's phases: entering connects the robot and
    opens the log; leaving (also on an error or Ctrl-C) lets go of the tool, writes the end
    event RECIPE_end (frames, stop, segments, plan_failures and the recipe's counts), and
    closes the log and the robot. A planning, IK or recipe error inside ends the episode with that error as its
    stop reason; a Ctrl-C or SIGTERM (Interrupted) with stop "interrupted", and an episode
    interrupted before its first recorded frame leaves no log. Attributes:

    model, robot, operator: from the backend, for the episode's scene and seed
    checker, planner, ik: collision checking, joint planning and IK on that scene
    limits, approach_limits: the recorded and the unrecorded moves' joint limits
    rng: the episode's random draws (seeded from the spec)
    loop: the tick loop (log, safety monitor, reference), done after spec.frames frames
    reference: the reference wrench (6,), task frame, which the force controller tracks and
        the log holds when the recipe names its frame (reference_frame)
    segments, plan_failures, counts: what the episode did, for its end event and result
    """

    def __init__(self, recipe: str, config: RecipeConfig, spec: EpisodeSpec, out_dir: Path, backend: Backend,
                 ik_class: IKClass, scene: SceneConfig, *, reference_frame: str | None = None,
                 counts: tuple[str, ...] = ()) -> None:
        self.begin = time.perf_counter()
        self.recipe, self.config, self.spec, self.ik_class = recipe, config, spec, ik_class
        self.period = config.control_period
        # the run's robot time before this episode (a simulator's drives warm up by it)
        run_time_s = spec.index * config.episode_frames * config.control_period
        self.model, self.robot, self.operator = backend(scene, spec.seed, config.control_period,
                                                        run_time_s=run_time_s)
        self.operator.hands_off()
        model = self.model
        self.checker = CollisionChecker(model)
        self.planner = JointPlanner(self.checker)
        self.limits = JointLimits.low_speed(model.params, config.speed_fraction)
        self.approach_limits = JointLimits.low_speed(model.params, config.approach_speed_fraction)
        self.ik = ik = ArmIK(model)
        self.box = (ik_class.box_min, ik_class.box_max)
        self.monitor = SafetyMonitor(model.position_limits, model.params.velocity_limit, self.period,
                                     config.safety_limits(), tip_position=self.tip, box=self.box)
        self.rng = np.random.default_rng(spec.seed)
        self.path = log_path(out_dir, recipe, config, spec)
        self.reference_frame = reference_frame
        self.reference = np.zeros(6)        # logged on /reference/wrench when there is a frame
        self.segments = self.plan_failures = 0
        self.counts = {name: 0 for name in counts}
        self.stop: str | None = None
        self.frames = 0
        self.written = True                 # False: interrupted before its first frame, no log
        self._ready = False                 # the operator was told the arm is about to move

    def tip(self, q: np.ndarray) -> np.ndarray:
        """The tool tip's position (3,) m at q, base frame."""
        return self.ik.forward(q)[1]

    @property
    def done(self) -> bool:
        return self.loop.done

    def event(self, name: str, **fields: Any) -> None:
        """A phase change on /events, stamped with the latest sample."""
        self.loop.event(name, **fields)

    def start(self) -> None:
        """The recorded part begins (after the unrecorded approach): RECIPE_start."""
        self.event(f"{self.recipe}_start", ik_class=self.config.ik_class, episode=self.spec.index)

    def __enter__(self) -> Episode:
        extra: dict[str, Any] = {} if self.reference_frame is None else {"reference_frame": self.reference_frame}
        self.robot.__enter__()
        try:
            extra.update(robot_metadata(self.robot))             # read over the link: after connecting
            self.log = LogWriter(self.path, log_metadata(self.recipe, self.config, self.spec, self.model, **extra),
                                 self.model.joint_names, with_truth=isinstance(self.robot, GroundTruth),
                                 with_reference=self.reference_frame is not None,
                                 reference_frame=self.reference_frame or "task")
            self.log.__enter__()
            live_tap.scene(self.model.xml)          # a live viewer draws this scene (--live)
        except BaseException:
            self.robot.__exit__(None, None, None)
            raise
        self.loop = TickLoop(self.robot, self.monitor, self.log, None if self.reference_frame is None else self.reference,
                             frames=self.spec.frames)
        return self

    def ready(self) -> None:
        """Before the episode's first motion: the operator is told what the arm will do (a
        person confirms; the simulator goes on at once). Once per episode."""
        if self._ready:
            return
        self._ready = True
        c = self.config
        self.operator.ready(f"Episode {self.spec.index}: {self.recipe} on IK class {c.ik_class}, "
                            f"{self.spec.frames * self.period:.0f} s recorded. The arm first moves to the class's "
                            f"region at {100 * c.approach_speed_fraction:.0f} % of its speed limits, then at "
                            f"{100 * c.speed_fraction:.0f} %.")

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> bool:
        interrupted = kind is not None and issubclass(kind, Interrupted)
        stopped = kind is not None and issubclass(kind, STOPS)
        try:
            self.frames = self.loop.frames
            if interrupted:
                self.stop = "interrupted"
            elif kind is not None and issubclass(kind, HardwareFault):
                self.stop = f"fault: {exc}"   # the arm is stopped (robot.__exit__); the run ends
            elif stopped:
                self.stop = str(exc) or self.loop.stop
            elif kind is not None:          # a bug: the log says so, and the error goes on up
                self.stop = f"error: {kind.__name__}: {exc}"
            else:
                self.stop = self.loop.stop
            self.operator.hands_off()
            if interrupted and self.frames == 0:
                self.written = False
                self.log.discard()           # nothing recorded yet: no file
            else:
                link = {"link": self.robot.counters()} if isinstance(self.robot, Described) else {}
                self.log.event(stamp_ns(self.robot.read_state().stamp), f"{self.recipe}_end", frames=self.frames,
                               stop=self.stop, segments=self.segments, plan_failures=self.plan_failures,
                               **self.counts, **link)
        finally:
            try:
                self.log.__exit__(kind, exc, tb)
            finally:
                self.robot.__exit__(kind, exc, tb)
        return stopped or interrupted

    def result(self, **counts: int) -> EpisodeResult:
        """What the episode did (after it ended); `counts` adds tallies its log does not hold."""
        return EpisodeResult(index=self.spec.index, path=self.path, frames=self.frames, segments=self.segments,
                             plan_failures=self.plan_failures, stop_reason=self.stop,
                             wall_s=time.perf_counter() - self.begin, counts={**self.counts, **counts},
                             written=self.written)
