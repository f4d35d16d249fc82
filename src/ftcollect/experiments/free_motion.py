"""free-motion: the online free-motion test (the paper's Sec. V-A, Table II).

The fsds recipe's episode, unchanged (random planned motions of one IK class, the operator
pushing on the tool at random), on seeds the estimators were not trained on: every
estimator runs online on every frame, side by side on the same motion (nothing closes a
force loop on them, so one run serves all), and is scored against the F/T sensor.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ftcollect.collect.episode import Episode, EpisodeResult, EpisodeSpec, check_region
from ftcollect.collect.fsds import FsdsConfig
from ftcollect.collect.phases.moves import hold_still, planned_motions, run_unrecorded, setpoints
from ftcollect.collect.pool import Progress, RunSummary, collect
from ftcollect.experiments.estimators import check_period
from ftcollect.experiments.common import Estimators, finish, observe
from ftcollect.planners import PoseSampler, get_class, load_ik_classes
from ftcollect.robot import Backend


@dataclass(frozen=True)
class FreeMotionConfig(FsdsConfig, Estimators):
    seed: int = 1000                   # not the recipes' default: test motions, not training ones
    controller: str = "none"           # nothing closes a loop on the estimators


def run_episode(config: FreeMotionConfig, spec: EpisodeSpec, out_dir: Path, backend: Backend) -> EpisodeResult:
    classes = load_ik_classes(config.classes_file, config.robot)
    c = get_class(classes, config.ik_class)
    ft = None
    with Episode("free-motion", config, spec, out_dir, backend, c, c.scene(config.tool, holes=False)) as ep:
        trace = observe(ep, config)
        sampler = PoseSampler(c, classes, ep.model, seed=spec.seed, checker=ep.checker)
        motions = planned_motions(ep, lambda: sampler.sample().q)
        run_unrecorded(ep, next(motions))
        ep.start()
        ft = hold_still(ep, ep.robot.read_state().position)
        trace.phase = "motion"
        if config.pushes:
            ep.operator.push_randomly(spec.seed)
        while not ep.done:
            ep.loop.run(setpoints(next(motions)))
    finish(ep, trace, ft, {"passed": ep.stop is None})
    return ep.result()


def collect_free_motion(config: FreeMotionConfig, out_dir: str | Path, backend: Backend, *, workers: int = 1,
                        progress: Progress | None = None) -> RunSummary:
    check_region(config)
    check_period(config.estimators, config.labels, config.control_period)
    return collect(run_episode, "free-motion", config, out_dir, backend, workers=workers, progress=progress)
