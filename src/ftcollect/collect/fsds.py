"""fsds: the free-space recipe (the paper's FSDS, Sec. III-A). Random tool poses of one IK
class, joined by planned, timed, collision-free low-speed motions, while the operator pushes
on the tool at random, so that the motion is independent of the wrench.

Runs on any Robot + Operator pair a backend builds (the simulator's is
`ftcollect.sim.backend.sim_backend`); it never asks which one it drives. Each episode is
one MCAP log.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ftcollect.collect.config import RecipeConfig
from ftcollect.collect.episode import Episode, EpisodeResult, EpisodeSpec, check_region
from ftcollect.collect.phases.moves import hold_still, planned_motions, run_unrecorded, setpoints
from ftcollect.collect.pool import Progress, RunSummary, collect
from ftcollect.planners import PoseSampler, get_class, load_ik_classes
from ftcollect.robot import Backend

if TYPE_CHECKING:
    from ftcollect.distributed.executor import RayExecutor


@dataclass(frozen=True)
class FsdsConfig(RecipeConfig):
    pushes: bool = True                # the operator pushes on the tool at random


def run_episode(config: FsdsConfig, spec: EpisodeSpec, out_dir: Path, backend: Backend) -> EpisodeResult:
    """One episode: to the class region (not recorded), a still hold (the F/T tare), then
    planned motions between random poses of the class, the operator pushing, until
    spec.frames are recorded."""
    classes = load_ik_classes(config.classes_file, config.robot)
    c = get_class(classes, config.ik_class)
    with Episode("fsds", config, spec, out_dir, backend, c, c.scene(config.tool, holes=False)) as ep:
        sampler = PoseSampler(c, classes, ep.model, seed=spec.seed, checker=ep.checker)
        motions = planned_motions(ep, lambda: sampler.sample().q)
        run_unrecorded(ep, next(motions))                    # to the class region
        ep.start()
        hold_still(ep, ep.robot.read_state().position)
        if config.pushes:
            ep.operator.push_randomly(spec.seed)
        while not ep.done:
            ep.loop.run(setpoints(next(motions)))
    return ep.result()


def check_run(config: FsdsConfig) -> None:
    """What can be known wrong before the robot moves: the class and its region (collect()
    checks the output directory and the files)."""
    check_region(config)


def collect_fsds(config: FsdsConfig, out_dir: str | Path, backend: Backend, *, workers: int = 1,
                 progress: Progress | None = None, executor: RayExecutor | None = None) -> RunSummary:
    """Run all episodes (in `workers` processes, or on `executor`'s Ray cluster) and return
    what they wrote."""
    check_run(config)
    return collect(run_episode, "fsds", config, out_dir, backend, workers=workers, progress=progress,
                   executor=executor)
