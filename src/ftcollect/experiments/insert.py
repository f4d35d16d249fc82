"""insert: sensorless pin insertion (the paper's Sec. V-D, Table V: the FSDS base model stuck
at 12 mm, the CSDS+PIDS fine-tuned model reaching 18 mm).

Each episode is one trial of the pids recipe at the class's first hole: a planned move to 3 mm
above it misaligned by 2 mm and 5 degrees in random directions, as the paper's trials (or up
to them, `misalignment = "up-to"`, as the recipe draws them; from the episode's seed, so that
every controller meets the same trials), the F/T tare, then descend, align and insert under
the reference [0, 0, 5 N, 0, 0, 0] in the pin frame, closed on the experiment's controller,
and the retract. The sensor stays mounted and measures; the safety monitor's force ceiling
on it stays armed.

Per trial: the depth the pin's end reached below the rim (from the encoders), the trial's
outcome as the recipe judges it (inserted, jammed, timeout, force_ceiling), the peak force
the sensor measured, and whether it reached `success_depth` (18 mm) without a stop and
without the measured force passing the trial's ceiling.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ftcollect.collect.episode import Episode, EpisodeResult, EpisodeSpec
from ftcollect.collect.phases.insertion import CONTROLLED, Trial, insert, lower, retract
from ftcollect.collect.phases.moves import approach, hold_still
from ftcollect.collect.pids import PRE_HEIGHT, PidsConfig, class_with_holes, start_pose
from ftcollect.collect.pool import Progress, RunSummary, collect
from ftcollect.control.admittance import ForceController
from ftcollect.control.safety import SafetyLimits
from ftcollect.errors import RecipeError
from ftcollect.experiments.estimators import check_period
from ftcollect.experiments.common import Estimators, finish, loop_source, observe, retare
from ftcollect.experiments.trace import TraceData
from ftcollect.robot import Backend


@dataclass(frozen=True)
class InsertConfig(PidsConfig, Estimators):
    # "max": every trial misaligned by max_offset and max_tilt_deg exactly, in random
    # directions (the paper's trials: 2 mm and 5 degrees); "up-to": drawn up to them, as pids
    misalignment: str = "up-to"

    def __post_init__(self) -> None:
        if self.misalignment not in ("max", "up-to"):
            raise RecipeError(f"misalignment {self.misalignment!r}: 'max' or 'up-to'")

    def safety_limits(self) -> SafetyLimits:
        """The monitor stops at the trial's force ceiling as the sensor measures it: the
        recipe judges its ceiling on the controller's wrench, which is the estimate here."""
        return SafetyLimits(**{**asdict(self.safety), "max_force": min(self.safety.max_force, self.force_ceiling)})


def run_episode(config: InsertConfig, spec: EpisodeSpec, out_dir: Path, backend: Backend) -> EpisodeResult:
    """One trial: above the hole (not recorded), the tare, lower, insert, retract."""
    c = class_with_holes(config)
    hole = c.holes[0]
    ft, trial = None, None
    outcome: dict[str, Any] = {"outcome": None}
    with Episode("insert", config, spec, out_dir, backend, c, c.scene(config.tool), reference_frame="pin_tip") as ep:
        trace = observe(ep, config)
        rot, p_start, q_start, drawn = start_pose(ep, config, c, hole, exact=config.misalignment == "max")
        outcome.update(drawn)
        approach(ep, q_start, "above the hole")
        ep.start()
        ft = hold_still(ep, q_start)
        source = loop_source(config, trace, ft, spec.seed)
        fc = ForceController(ep.model, source, config.descend, ep.period,
                             selection=CONTROLLED, compliance_centre=config.compliance_centre)
        trace.phase = "lower"
        lower(ep, fc, rot, p_start, PRE_HEIGHT, config.retract_speed)
        if not ep.done and fc.q_cmd is not None:
            retare(ep, trace, config, source, fc.q_cmd)          # 3 mm above the rim
        if not ep.done:
            ep.event("trial_start", **drawn)
            trial = Trial(rim=float(hole.pos[2]), into_bore=float(hole.pos[2]) - hole.chamfer - 0.0005,
                          rotation=rot, p=p_start)
            trace.phase = "trial"
            insert(ep, fc, trial, config)
            outcome.update(outcome=trial.outcome, seconds=trial.k * ep.period)
            if trial.outcome is not None:
                ep.event("success" if trial.outcome == "inserted" else "failure", outcome=trial.outcome,
                         depth_mm=trial.depth * 1e3, seconds=trial.k * ep.period)
                trace.phase = "retract"
                retract(ep, fc, trial, config, PRE_HEIGHT)
    finish(ep, trace, ft, outcome, lambda data: _score(ep, config, float(hole.pos[2]), data, outcome))
    return ep.result(inserted=int(outcome.get("passed", False)))


def _score(ep: Episode, cfg: InsertConfig, rim: float, data: TraceData, outcome: dict[str, Any]) -> dict[str, Any]:
    trying = data.mask("trial")
    if not trying.any():
        return {"depth_mm": None, "passed": False}
    depth = rim - np.array([ep.ik.forward(q)[1][2] for q in data.q[trying]])
    force = np.linalg.norm(data.measured[trying, :3], axis=1)
    torque = np.linalg.norm(data.measured[trying, 3:], axis=1)
    deepest = float(depth.max())
    passed = (outcome["outcome"] == "inserted" and deepest >= cfg.success_depth - 1e-9 and ep.stop is None
              and float(force.max()) <= cfg.force_ceiling)
    return {"depth_mm": deepest * 1e3, "final_depth_mm": float(depth[-1]) * 1e3,
            "success_depth_mm": cfg.success_depth * 1e3, "peak_force_n": float(force.max()),
            "peak_torque_nm": float(torque.max()), "passed": bool(passed)}


def collect_insert(config: InsertConfig, out_dir: str | Path, backend: Backend, *, workers: int = 1,
                   progress: Progress | None = None) -> RunSummary:
    class_with_holes(config)
    check_period(config.estimators, config.labels, config.control_period)
    return collect(run_episode, "insert", config, out_dir, backend, workers=workers, progress=progress)
