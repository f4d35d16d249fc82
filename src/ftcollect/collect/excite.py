"""excite: the identification recipe. Hands off, the arm runs an exciting trajectory (finite
Fourier series per joint, planners/excitation.py) around a random posture of one IK class,
sized to the class's region, the joint limits and the recipe's speed limits, so that
`ftcollect identify` separates what fsds's planned moves at one cruise speed leave
entangled: viscous from Coulomb friction, and the inertial parameters from each other.

Each episode: several random postures of the class are drawn and the trajectory around each
is sized and checked before the robot is connected (every sample within the joint limits
less `joint_clearance`, the speed and acceleration limits, collision-free, the tool tip
within the class's box grown by the safety monitor's margin less `clearance`, on the
class's IK branch); the posture that lets the joints move furthest is taken.
A planned, unrecorded move goes there, the recorded still hold tares the F/T sensor, and the
trajectory runs until spec.frames are recorded, ending at rest where it began. Runs on any
Robot + Operator pair a backend builds.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ftcollect.collect.config import RecipeConfig
from ftcollect.collect.episode import STOPS, Episode, EpisodeResult, EpisodeSpec, check_region
from ftcollect.collect.phases.moves import approach, hold_still, setpoints
from ftcollect.collect.pool import Progress, RunSummary, collect
from ftcollect.errors import RecipeError
from ftcollect.planners import JointTrajectory, PoseSampler, classify, get_class, load_ik_classes
from ftcollect.planners.excitation import ExcitationCheck, FourierExcitation, fit_scales
from ftcollect.robot import Backend

if TYPE_CHECKING:
    from ftcollect.distributed.executor import RayExecutor


@dataclass(frozen=True)
class ExciteConfig(RecipeConfig):
    speed_fraction: float = 0.5        # of the robot's velocity/acceleration limits
    harmonics: int = 5                 # of the Fourier series
    base_frequency: float = 0.2        # Hz: a 5 s period, harmonics up to 1 Hz
    ramp_s: float = 2.5                # s over which the motion rises from rest and falls back
    centres: int = 4                   # random postures tried per episode (the furthest-moving is run)
    min_scale: float = 0.05            # a joint moving less than this share of its limits is no excitation
    approach_fraction: float | None = 0.3   # the unrecorded move to the centre, as hgds's
    # what the excitation keeps clear of where the safety monitor stops the arm (the class's
    # box grown by its workspace margin; the joint limits), for the servo's tracking error
    clearance: float = 0.02            # m
    joint_clearance: float = 0.05      # rad
    max_frequency: float = 2.0         # Hz: the top harmonic, well below the servo's bandwidth


def plan_excitation(ep: Episode, config: ExciteConfig, count: int, sampler: PoseSampler,
                    classes: dict) -> tuple[FourierExcitation, np.ndarray, JointTrajectory]:
    """The excitation, its joints' scales and its `count` setpoints around the best of
    config.centres random postures, every setpoint checked; RecipeError when no posture lets
    every joint move."""
    c = ep.ik_class
    limits = ep.model.position_limits + np.array([config.joint_clearance, -config.joint_clearance])
    check = ExcitationCheck(limits, ep.limits, ep.checker, ep.tip, ep.box,
                            max(ep.monitor.limits.workspace_margin - config.clearance, 0.0),
                            lambda q: classify(q, classes, ep.ik) == c.id)
    best: tuple[float, FourierExcitation, np.ndarray] | None = None
    for _ in range(config.centres):
        centre = sampler.sample().q
        excitation = FourierExcitation.random(centre, ep.limits, ep.rng, harmonics=config.harmonics,
                                              base_frequency=config.base_frequency, ramp_s=config.ramp_s)
        scale = fit_scales(excitation, check, ep.period, count)
        if scale.min() < config.min_scale:
            continue
        score = float(scale.sum())
        if best is None or score > best[0]:
            best = (score, excitation, scale)
    if best is None:
        raise RecipeError(f"IK class {c.id}: no posture of {config.centres} drawn lets every joint move "
                          f"{100 * config.min_scale:g} % of its limits inside the class's box; give the class a "
                          "larger box, or draw more postures (ExciteConfig.centres)")
    return best[1], best[2], best[1].sample(best[2], ep.period, count)


def run_episode(config: ExciteConfig, spec: EpisodeSpec, out_dir: Path, backend: Backend) -> EpisodeResult:
    """One episode: the excitation planned and checked before the robot is connected (seconds
    of checks a real arm's link need not wait through), then to its centre (not recorded),
    the still hold (the F/T tare), and the excitation until spec.frames are recorded."""
    classes = load_ik_classes(config.classes_file, config.robot)
    c = get_class(classes, config.ik_class)
    ep = Episode("excite", config, spec, out_dir, backend, c, c.scene(config.tool, holes=False))
    still = int(round(config.still_s / ep.period))
    count = spec.frames - still
    planned: tuple[FourierExcitation, np.ndarray, JointTrajectory] | None = None
    refused: Exception | None = None
    try:
        if count < 2:
            raise RecipeError(f"an excite episode of {spec.frames} frames leaves no time to move after its "
                              f"{still}-frame still hold: record more frames per episode")
        sampler = PoseSampler(c, classes, ep.model, seed=spec.seed, checker=ep.checker)
        planned = plan_excitation(ep, config, count, sampler, classes)
    except STOPS as exc:                      # no posture, no room: the episode's stop
        refused = exc
    with ep:
        if refused is not None or planned is None:
            raise refused or RecipeError("no excitation planned")     # the episode's stop, logged
        excitation, scale, traj = planned
        approach(ep, excitation.centre, "the excitation's centre", seed=spec.seed)
        ep.start()
        ep.event("excitation", centre=excitation.centre.tolist(), scale=scale.tolist(),
                 base_frequency=config.base_frequency, harmonics=config.harmonics)
        hold_still(ep, excitation.centre)
        ep.loop.run(setpoints(traj))           # the setpoints checked, as many as the frames left
    return ep.result()


def check_run(config: ExciteConfig) -> None:
    """What can be known wrong before the robot moves: the class, its region and the
    recipe's numbers (collect() checks the output directory and the files)."""
    if config.harmonics < 1 or config.base_frequency <= 0 or config.ramp_s <= 0 or config.centres < 1:
        raise RecipeError(f"excite needs at least one harmonic, one centre and a positive base frequency and "
                          f"ramp; got harmonics={config.harmonics}, base_frequency={config.base_frequency}, "
                          f"ramp_s={config.ramp_s}, centres={config.centres}")
    top = config.harmonics * config.base_frequency
    if top > config.max_frequency:
        raise RecipeError(f"excite's top harmonic would be {top:g} Hz ({config.harmonics} x {config.base_frequency:g} "
                          f"Hz), above {config.max_frequency:g} Hz: the servo would not follow it as planned; lower "
                          "--base-frequency or --harmonics")
    check_region(config)


def collect_excite(config: ExciteConfig, out_dir: str | Path, backend: Backend, *, workers: int = 1,
                   progress: Progress | None = None, executor: RayExecutor | None = None) -> RunSummary:
    """Run all episodes (in `workers` processes, or on `executor`'s Ray cluster) and return
    what they wrote."""
    check_run(config)
    return collect(run_episode, "excite", config, out_dir, backend, workers=workers, progress=progress,
                   executor=executor)
