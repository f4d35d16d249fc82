"""hgds: the hand-guiding recipe (the paper's HGDS, Sec. III-A). The tool complies with the
operator's hand under the admittance law in 3-D (orientation too, optionally), within the
class box: the robot's motion follows the wrench, which is what makes these data unlike
fsds.

After a planned, unrecorded move to the class's nominal posture and the recorded still
hold (the F/T tare), the operator guides (the sim's guiding hand; on a real robot, a
person) while the controller, fed by the tared F/T sensor, moves the tip along the force.
The reference is zero (logged on /reference/wrench, base frame at the tip); the tip stops
at the box's walls. Runs on any Robot + Operator pair a backend builds.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ftcollect.collect.config import RecipeConfig
from ftcollect.collect.episode import Episode, EpisodeResult, EpisodeSpec
from ftcollect.collect.phases.force import comply
from ftcollect.collect.phases.moves import approach, hold_still
from ftcollect.collect.pool import Progress, RunSummary, collect
from ftcollect.control.admittance import AdmittanceGains, ForceController
from ftcollect.planners import get_class, load_ik_classes
from ftcollect.robot import Backend

if TYPE_CHECKING:
    from ftcollect.distributed.executor import RayExecutor

# a light hand moves the tool: 10 N -> 4 cm/s, at most 5 cm/s; the wrist turns at 2 Nm -> 0.5 rad/s
GUIDING = AdmittanceGains(mass=(2.0,) * 3 + (0.02,) * 3, damping=(250.0,) * 3 + (4.0,) * 3,
                          max_speed=0.05, max_angular_speed=0.5, max_offset=1.0, max_rotation=0.5)
TRANSLATION = (True, True, True, False, False, False)


@dataclass(frozen=True)
class HgdsConfig(RecipeConfig):
    orientation: bool = False          # comply in orientation too (a twisting hand turns the wrist)
    gains: AdmittanceGains = GUIDING
    approach_fraction: float | None = 0.3


def run_episode(config: HgdsConfig, spec: EpisodeSpec, out_dir: Path, backend: Backend) -> EpisodeResult:
    """One episode: to the class's nominal posture (not recorded), the still hold (the F/T
    tare), then the operator guides the tool until spec.frames are recorded."""
    c = get_class(load_ik_classes(config.classes_file, config.robot), config.ik_class)
    with Episode("hgds", config, spec, out_dir, backend, c, c.scene(config.tool, holes=False),
                 reference_frame="base_at_tip") as ep:
        nominal_q = np.asarray(c.nominal, dtype=float)
        approach(ep, nominal_q, f"the nominal posture of IK class {c.id}", seed=spec.seed)
        ep.start()
        source = hold_still(ep, nominal_q)
        fc = ForceController(ep.model, source, config.gains, ep.period,
                             selection=(True,) * 6 if config.orientation else TRANSLATION,
                             task_rotation=np.eye(3), bounds=(c.box_min, c.box_max))
        s = ep.robot.read_state()
        fc.reset(s.position)
        ep.operator.guide(spec.seed)
        ep.event("guide_start", orientation=config.orientation)
        comply(ep, fc, fc.ik.pose(s.position))
    return ep.result()


def collect_hgds(config: HgdsConfig, out_dir: str | Path, backend: Backend, *, workers: int = 1,
                 progress: Progress | None = None, executor: RayExecutor | None = None) -> RunSummary:
    """Run all episodes (in `workers` processes, or on `executor`'s Ray cluster) and return
    what they wrote."""
    get_class(load_ik_classes(config.classes_file, config.robot), config.ik_class)
    return collect(run_episode, "hgds", config, out_dir, backend, workers=workers, progress=progress,
                   executor=executor)
