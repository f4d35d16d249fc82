"""What an experiment records beside each episode's log: every recorded frame's state, the
F/T measurement and the simulator's truth, and each estimator's online estimate of it.

A `Trace` is a tick-loop observer (TickLoop.observers): on each recorded state it steps
every estimator of the experiment once (`EstimatorWrenchSource.observe`, so that the one
closing the force loop is stepped once, not twice) and keeps the frame. After the episode
`finish(ft)` turns the raw F/T readings into the measurement with the tare the episode took
(the tool's weight and the sensor's bias removed, as the datasets label and as the
controller would have seen it), and `write(path)` writes one CSV row per frame, which any
spreadsheet or pandas opens:

    t, phase, q1..q6, i1..i6, measured_fx..tz, true_fx..tz (the simulator only, else empty),
    reference_fx..tz (task frame), est_<LABEL>_fx..tz for each estimator

`t` is seconds from the episode's first recorded frame on the robot's clock; `phase` the
experiment's phase at that frame (e.g. still, press, hold, spiral).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ftcollect.control.wrench import FTWrenchSource
from ftcollect.errors import ExperimentError
from ftcollect.estimators import EstimatorWrenchSource
from ftcollect.robot import GroundTruth, Robot, RobotState
from ftcollect.robots.model import RobotModel

AXES = ("fx", "fy", "fz", "tx", "ty", "tz")
NAN6 = np.full(6, np.nan)


class Trace:
    """Record every frame of an episode and step `sources` (label -> source) on it."""

    def __init__(self, robot: Robot, sources: dict[str, EstimatorWrenchSource], reference: np.ndarray) -> None:
        self.sources = sources
        self.reference = reference               # the episode's reference, read each frame
        self._truth = robot.true_external_wrench if isinstance(robot, GroundTruth) else None
        self.phase = "still"                     # set by the experiment as it goes
        self.rows: list[tuple[float, str, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self.estimates: list[np.ndarray] = []
        self.offsets: dict[str, np.ndarray] = {}   # label -> what the loop took off its estimate

    def __call__(self, s: RobotState) -> None:
        truth = self._truth() if self._truth is not None else NAN6
        raw = s.wrench if s.wrench is not None else NAN6
        self.rows.append((s.stamp, self.phase, s.position.copy(), s.current.copy(), raw.copy(),
                          np.array(truth, dtype=float), self.reference.copy()))
        self.estimates.append(np.array([src.observe(s) for src in self.sources.values()]).reshape(-1, 6))

    def finish(self, model: RobotModel, ft: FTWrenchSource) -> TraceData:
        """The recorded frames as arrays, the F/T measurement computed with the tare `ft`."""
        if not self.rows:
            raise ExperimentError("the episode recorded no frame: nothing to score (see its log's end event)")
        stamp = np.array([r[0] for r in self.rows])
        q = np.array([r[2] for r in self.rows])
        raw = np.array([r[4] for r in self.rows])
        rotations = np.array([model.sensor_rotation(x) for x in q])
        measured = ft.tool.compensate(raw, rotations, ft.bias)
        return TraceData(t=stamp - stamp[0], phase=np.array([r[1] for r in self.rows]), q=q,
                         current=np.array([r[3] for r in self.rows]), measured=measured,
                         truth=np.array([r[5] for r in self.rows]), reference=np.array([r[6] for r in self.rows]),
                         estimates={label: np.array([e[k] for e in self.estimates])
                                    for k, label in enumerate(self.sources)},
                         rotations=rotations)


@dataclass
class TraceData:
    """An episode's frames (N rows each): what the CSV holds, and the sensor's orientations."""

    t: np.ndarray
    phase: np.ndarray
    q: np.ndarray
    current: np.ndarray
    measured: np.ndarray
    truth: np.ndarray
    reference: np.ndarray
    estimates: dict[str, np.ndarray] = field(default_factory=dict)
    rotations: np.ndarray | None = None

    def mask(self, *phases: str) -> np.ndarray:
        return np.isin(self.phase, phases)

    def write(self, path: Path) -> None:
        header = ["t", "phase", *(f"q{j}" for j in range(1, 7)), *(f"i{j}" for j in range(1, 7)),
                  *(f"measured_{a}" for a in AXES), *(f"true_{a}" for a in AXES), *(f"reference_{a}" for a in AXES),
                  *(f"est_{label}_{a}" for label in self.estimates for a in AXES)]
        blocks = [self.q, self.current, self.measured, self.truth, self.reference, *self.estimates.values()]
        values = np.hstack(blocks)
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            for k in range(len(self.t)):
                w.writerow([f"{self.t[k]:.4f}", self.phase[k],
                            *("" if np.isnan(v) else f"{v:.6g}" for v in values[k])])


def read_trace(path: Path) -> TraceData:
    """A trace CSV back as arrays (the sensor orientations are not in it)."""
    try:
        with path.open(newline="") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise ExperimentError(f"cannot read the trace {path}: {exc.strerror}") from exc
    if len(rows) < 2 or rows[0][:2] != ["t", "phase"]:
        raise ExperimentError(f"{path} is not an experiment's trace (its header is not t, phase, ...): run the "
                              "experiment again into an empty --out")
    header, body = rows[0], rows[1:]
    values = np.array([[float(v) if v else np.nan for v in r[2:]] for r in body]).reshape(len(body), -1)
    col = {name: k for k, name in enumerate(header[2:])}

    def block(prefix: str) -> np.ndarray:
        return values[:, [col[f"{prefix}{a}"] for a in AXES]]
    labels = list(dict.fromkeys(name[4:-3] for name in header[2:] if name.startswith("est_")))
    return TraceData(t=np.array([float(r[0]) for r in body]), phase=np.array([r[1] for r in body]),
                     q=values[:, [col[f"q{j}"] for j in range(1, 7)]],
                     current=values[:, [col[f"i{j}"] for j in range(1, 7)]],
                     measured=block("measured_"), truth=block("true_"), reference=block("reference_"),
                     estimates={label: block(f"est_{label}_") for label in labels})
