"""What an experiment records beside each episode's log: every recorded frame's state, the
F/T measurement and the simulator's truth, and each estimator's online estimate of it.

A `Trace` is a tick-loop observer (TickLoop.observers): on each recorded state it steps the
estimator that closes the force loop, if one does (`EstimatorWrenchSource.observe`: once
per state, in order), and keeps the frame. After the episode `finish(ft)` runs every other
estimator over the kept frames exactly as it would have run online (each from its first
frame, causally, at full precision: the same numbers, without their cost inside a real
arm's control cycle), turns the raw F/T readings into the measurement with the tare the
episode took (the tool's weight and the sensor's bias removed, as the datasets label and as
the controller would have seen it), and `write(path)` writes one CSV row per frame, which any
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

from ftcollect.collect.tick_loop import stamp_ns
from ftcollect.control.wrench import FTWrenchSource
from ftcollect.errors import ExperimentError
from ftcollect.estimators import EstimatorWrenchSource
from ftcollect.logfile import tap as live_tap
from ftcollect.robot import GroundTruth, Robot, RobotState
from ftcollect.robots.model import RobotModel

AXES = ("fx", "fy", "fz", "tx", "ty", "tz")
NAN6 = np.full(6, np.nan)


class Trace:
    """Record every frame of an episode; step the `online` ones of `sources` (label ->
    source) on each, and the others after the episode (finish)."""

    def __init__(self, robot: Robot, sources: dict[str, EstimatorWrenchSource], reference: np.ndarray,
                 online: tuple[str, ...] = ()) -> None:
        self.sources = sources
        self.online = [sources[label] for label in online]
        self._online = tuple(online)
        for source in self.online:
            source.observed = True                  # stepped here only, read by the controller
        self.reference = reference               # the episode's reference, read each frame
        self._truth = robot.true_external_wrench if isinstance(robot, GroundTruth) else None
        self.phase = "still"                     # set by the experiment as it goes
        self.rows: list[tuple[float, str, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self.estimates: list[np.ndarray] = []    # per frame, the online sources' estimates
        self.offsets: dict[str, np.ndarray] = {}   # label -> what the loop took off its estimate

    def __call__(self, s: RobotState) -> None:
        truth = self._truth() if self._truth is not None else NAN6
        raw = s.wrench if s.wrench is not None else NAN6
        self.rows.append((s.stamp, self.phase, s.position.copy(), s.current.copy(), raw.copy(),
                          np.array(truth, dtype=float), self.reference.copy()))
        if self.online:
            estimates = np.array([src.observe(s) for src in self.online]).reshape(-1, 6)
            self.estimates.append(estimates)
            if live_tap.current() is not None:          # a live viewer's (--live): the loop's estimate
                live_tap.values("/estimate/wrench", stamp_ns(s.stamp), estimates[0])

    def online_estimates(self, label: str) -> np.ndarray:
        """(frames so far, 6) of an online source."""
        k = self._online.index(label)
        return np.array([e[k] for e in self.estimates]).reshape(-1, 6)

    def finish(self, model: RobotModel, ft: FTWrenchSource) -> TraceData:
        """The recorded frames as arrays, every estimate, the F/T measurement computed with the
        tare `ft`. An episode of no frame gives empty arrays."""
        n = len(self.rows)
        stamp = np.array([r[0] for r in self.rows], dtype=float)
        q = np.array([r[2] for r in self.rows], dtype=float).reshape(n, 6)
        current = np.array([r[3] for r in self.rows], dtype=float).reshape(n, 6)
        raw = np.array([r[4] for r in self.rows], dtype=float).reshape(n, 6)
        rotations = np.array([model.sensor_rotation(x) for x in q]).reshape(n, 3, 3)
        measured = ft.tool.compensate(raw, rotations, ft.bias) if n else raw
        estimates = {}
        for label, source in self.sources.items():
            if label in self._online:
                estimates[label] = self.online_estimates(label)
            else:                               # as it would have run online, frame by frame
                estimates[label] = np.array([source.estimator.step(q[k], current[k]) for k in range(n)],
                                            dtype=float).reshape(n, 6)
        return TraceData(t=stamp - stamp[0] if n else stamp, phase=np.array([r[1] for r in self.rows], dtype=str),
                         q=q, current=current, measured=measured,
                         truth=np.array([r[5] for r in self.rows], dtype=float).reshape(n, 6),
                         reference=np.array([r[6] for r in self.rows], dtype=float).reshape(n, 6),
                         estimates=estimates, rotations=rotations)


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
    if not rows or rows[0][:2] != ["t", "phase"]:
        raise ExperimentError(f"{path} is not an experiment's trace (its header is not t, phase, ...): run the "
                              "experiment again into an empty --out")
    header, body = rows[0], rows[1:]
    values = np.array([[float(v) if v else np.nan for v in r[2:]] for r in body]).reshape(len(body), len(header) - 2)
    col = {name: k for k, name in enumerate(header[2:])}

    def block(prefix: str) -> np.ndarray:
        return values[:, [col[f"{prefix}{a}"] for a in AXES]]
    labels = list(dict.fromkeys(name[4:-3] for name in header[2:] if name.startswith("est_")))
    return TraceData(t=np.array([float(r[0]) for r in body]), phase=np.array([r[1] for r in body], dtype=str),
                     q=values[:, [col[f"q{j}"] for j in range(1, 7)]],
                     current=values[:, [col[f"i{j}"] for j in range(1, 7)]],
                     measured=block("measured_"), truth=block("true_"), reference=block("reference_"),
                     estimates={label: block(f"est_{label}_") for label in labels})
