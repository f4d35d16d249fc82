"""guide: sensorless hand guiding (the paper's Sec. V-C, Table IV).

At the class's nominal posture, after the F/T tare, the operator guides the tool (the
simulated guiding hand; on a real arm, a person) while the admittance law of the hgds
recipe moves the tip along the force, closed on the experiment's controller: an estimator,
or the sensor (the reference run). The sensor stays mounted and measures what the hand
applies.

The guiding error is how far the tool's motion departs from what the admittance law would
do with the hand's force as the sensor measured it: per frame the ideal velocity
v* = F / D (the law's steady state: its mass over its damping is 8 ms), limited to its
maximum speed and stopped at the box's walls, against the tip's velocity from the encoders;
reported as the RMS of |v - v*| and relative to the RMS of |v*|. A tool that follows the
hand perfectly scores 0; one that stands still (an estimator that senses nothing) scores 1.
Passed: relative error within `tolerance`, and no stop.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ftcollect.collect.config import RecipeConfig
from ftcollect.collect.episode import Episode, EpisodeResult, EpisodeSpec
from ftcollect.collect.hgds import GUIDING, TRANSLATION
from ftcollect.collect.phases.force import comply
from ftcollect.collect.phases.moves import approach, hold_still
from ftcollect.collect.pool import Progress, RunSummary, collect
from ftcollect.control.admittance import AdmittanceGains, ForceController
from ftcollect.experiments.estimators import check_period
from ftcollect.experiments.common import Estimators, finish, loop_source, observe, rms
from ftcollect.experiments.trace import TraceData
from ftcollect.planners import IKClass, get_class, load_ik_classes
from ftcollect.robot import Backend

WALL = 0.002        # m: a tip this close to a wall of the box is at it


@dataclass(frozen=True)
class GuideConfig(RecipeConfig, Estimators):
    gains: AdmittanceGains = GUIDING
    approach_fraction: float | None = 0.3
    tolerance: float = 0.5             # relative guiding error that passes


def run_episode(config: GuideConfig, spec: EpisodeSpec, out_dir: Path, backend: Backend) -> EpisodeResult:
    """To the nominal posture (not recorded), the tare, then guiding until spec.frames."""
    c = get_class(load_ik_classes(config.classes_file, config.robot), config.ik_class)
    ft = None
    with Episode("guide", config, spec, out_dir, backend, c, c.scene(config.tool, holes=False),
                 reference_frame="base_at_tip") as ep:
        trace = observe(ep, config)
        nominal_q = np.asarray(c.nominal, dtype=float)
        approach(ep, nominal_q, f"the nominal posture of IK class {c.id}", seed=spec.seed)
        ep.start()
        ft = hold_still(ep, nominal_q)
        fc = ForceController(ep.model, loop_source(config, trace, ft, spec.seed), config.gains, ep.period,
                             selection=TRANSLATION, task_rotation=np.eye(3), bounds=(c.box_min, c.box_max))
        s = ep.robot.read_state()
        fc.reset(s.position)
        ep.operator.guide(spec.seed)
        trace.phase = "guide"
        ep.event("guide_start", orientation=False)
        comply(ep, fc, fc.ik.pose(s.position))
    finish(ep, trace, ft, {}, lambda data: _score(ep, config, c, data))
    return ep.result()


def _score(ep: Episode, cfg: GuideConfig, c: IKClass, data: TraceData) -> dict[str, Any]:
    guiding = data.mask("guide")
    score: dict[str, Any] = {"guide_frames": int(guiding.sum())}
    if guiding.sum() < 3:
        return {**score, "passed": False}
    assert data.rotations is not None
    tip = np.array([ep.ik.forward(q)[1] for q in data.q])
    v = np.gradient(tip, data.t, axis=0)[guiding]         # the robot's clock: a missed cycle is two periods
    force = np.einsum("nij,nj->ni", data.rotations, data.measured[:, :3])[guiding]   # the hand's, base frame
    ideal = force / np.asarray(cfg.gains.damping[:3])
    speed = np.linalg.norm(ideal, axis=1, keepdims=True)
    ideal *= np.minimum(1.0, cfg.gains.max_speed / np.maximum(speed, 1e-12))
    lo, hi = np.asarray(c.box_min, float), np.asarray(c.box_max, float)
    at = tip[guiding]
    ideal[(at <= lo + WALL) & (ideal < 0)] = 0.0         # the law stops at the walls too
    ideal[(at >= hi - WALL) & (ideal > 0)] = 0.0
    err = rms(np.linalg.norm(v - ideal, axis=1))
    scale = rms(np.linalg.norm(ideal, axis=1))
    relative = err / scale if scale > 0 else float("nan")
    score.update(guiding_error_mm_s=err * 1e3, ideal_speed_rms_mm_s=scale * 1e3,
                 tool_speed_rms_mm_s=rms(np.linalg.norm(v, axis=1)) * 1e3, relative_guiding_error=relative,
                 hand_force_rms_n=rms(np.linalg.norm(force, axis=1)), tolerance=cfg.tolerance,
                 passed=bool(ep.stop is None and relative <= cfg.tolerance))
    return score


def collect_guide(config: GuideConfig, out_dir: str | Path, backend: Backend, *, workers: int = 1,
                  progress: Progress | None = None) -> RunSummary:
    get_class(load_ik_classes(config.classes_file, config.robot), config.ik_class)
    check_period(config.estimators, config.labels, config.control_period)
    return collect(run_episode, "guide", config, out_dir, backend, workers=workers, progress=progress)
