"""What every experiment's episode does around its task: the estimators it observes, the
wrench source that closes its force loop, and what it leaves beside its log.

An experiment's config carries its estimators as artefact paths (experiments/estimators.py),
so that worker processes load their own; `controller` names the one whose wrench closes the
force loop, or `ft`, the sensor itself. The F/T sensor stays mounted throughout: it is the
measurement every estimate is scored against, and the safety monitor's force ceiling.
Each episode leaves NAME.mcap (the log, as a recipe's), NAME.trace.csv (experiments/trace.py)
and NAME.outcome.json (what the task achieved, as its experiment measures it).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Callable
from typing import Any

import numpy as np

from ftcollect.collect.episode import Episode
from ftcollect.control.wrench import FTWrenchSource, WrenchSource
from ftcollect.errors import ExperimentError
from ftcollect.experiments.estimators import SENSOR, sources
from ftcollect.experiments.trace import Trace, TraceData
from ftcollect.robot import RobotState


@dataclass(frozen=True)
class Estimators:
    """The fields an experiment's config adds to its recipe's."""

    estimators: tuple[str, ...] = ()   # artefacts (estimators.artefact), each stepped on every frame
    labels: tuple[str, ...] = ()       # one per estimator, as the tables name it
    controller: str = SENSOR           # the label whose wrench closes the force loop; ft: the sensor
    # the loop's estimate less its mean over the tare hold (the external wrench is zero there,
    # as the F/T sensor's tare takes it), as the sensor's bias is removed
    tare_estimate: bool = False
    # the loop's estimate low-passed in the estimator's band (EstimatorWrenchSource); False:
    # as it comes, which a network's estimate in an admittance loop is not safe to be
    smooth_estimate: bool = True
    # (N, Nm): the loop closed on the sensor plus white Gaussian noise of these std per force
    # and torque axis, fresh each frame: what an unbiased estimator of that error would give;
    # the task's tolerance to estimation error, measured (the sensor's own run when zero)
    sensor_noise: tuple[float, float] = (0.0, 0.0)

    @property
    def controller_label(self) -> str:
        """The controller as the outcome names it: the sensor with its added noise, if any."""
        f, t = self.sensor_noise
        if self.controller == SENSOR and (f or t):
            return f"{SENSOR}+noise-{f:g}N-{t:g}Nm"
        return self.controller


def observe(ep: Episode, config: Estimators) -> Trace:
    """The episode's frames kept, the estimator closing the loop stepped on each as it comes
    (the others over them after the episode: Trace.finish)."""
    online = (config.controller,) if config.controller in config.labels else ()
    trace = Trace(ep.robot, sources(config.estimators, config.labels, ep.robot, smooth=config.smooth_estimate),
                  ep.reference, online)
    ep.loop.observers.append(trace)
    return trace


def loop_source(config: Estimators, trace: Trace, ft: FTWrenchSource, seed: int) -> WrenchSource:
    """The wrench the force controller runs on: the tared sensor (plus sensor_noise, its
    draws from `seed`), or the named estimator (less its mean over the tare hold, with
    tare_estimate). Called after the hold."""
    if config.controller == SENSOR:
        f, t = config.sensor_noise
        return _Noisy(ft, np.array([f] * 3 + [t] * 3), seed) if f or t else ft
    if any(config.sensor_noise):
        raise ExperimentError(f"--sensor-noise adds noise to the F/T sensor in the loop; the loop here is closed "
                              f"on {config.controller}: give it with the sensor's run only")
    source = trace.sources[config.controller]
    if not config.tare_estimate:
        return source
    estimates = trace.online_estimates(config.controller)
    still = np.array([phase == "still" for _, phase, *_ in trace.rows], dtype=bool)
    offset = estimates[still].mean(axis=0) if still.any() else np.zeros(6)
    trace.offsets[config.controller] = offset
    return _Less(source, offset)


def retare(ep: Episode, trace: Trace, config: Estimators, source: WrenchSource, q: np.ndarray,
           seconds: float = 0.5) -> None:
    """With tare_estimate, the tare again where the task begins: hold q still for `seconds`
    (recorded, phase "retare") and take the loop's estimate's mean over the hold as its
    offset from then on. The external wrench is zero there too, and the arm is where the
    contact will be made, not where the episode's tare hold was (an estimator's error
    depends on the pose)."""
    if not isinstance(source, _Less):
        return
    phase, trace.phase = trace.phase, "retare"
    first = len(trace.rows)
    ep.loop.run((q, None) for _ in range(max(1, int(round(seconds / ep.period)))))
    trace.phase = phase
    held = trace.online_estimates(config.controller)[first:]
    if len(held):
        source.offset = held.mean(axis=0)
        trace.offsets[config.controller] = source.offset


class _Noisy:
    """A wrench source plus white Gaussian noise of std `sigma` (6,), one draw per state."""

    def __init__(self, source: WrenchSource, sigma: np.ndarray, seed: int) -> None:
        self.source, self.sigma = source, sigma
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 0x6E6F]))
        self._stamp, self._noise = -np.inf, np.zeros(6)

    def wrench(self, state: RobotState, rotation: np.ndarray) -> np.ndarray:
        if state.stamp > self._stamp:
            self._stamp, self._noise = state.stamp, self.rng.normal(0.0, 1.0, 6) * self.sigma
        return self.source.wrench(state, rotation) + self._noise


class _Less:
    """A wrench source less a constant offset."""

    def __init__(self, source: WrenchSource, offset: np.ndarray) -> None:
        self.source, self.offset = source, np.asarray(offset, dtype=float)

    def wrench(self, state: RobotState, rotation: np.ndarray) -> np.ndarray:
        return self.source.wrench(state, rotation) - self.offset


def finish(ep: Episode, trace: Trace, ft: FTWrenchSource | None, outcome: dict[str, Any],
           score: Callable[[TraceData], dict[str, Any]] | None = None) -> TraceData | None:
    """After the episode: its trace written beside the log, the F/T measurement with the
    episode's tare (the untared sensor when it stopped before the tare), and its outcome:
    `outcome`, what the episode says of itself and what `score` measures on the trace;
    None when it left no log."""
    if not ep.written:
        return None
    data = trace.finish(ep.model, ft if ft is not None else FTWrenchSource(ep.model.tool))
    data.write(trace_path(ep.path))
    if score is not None:
        outcome.update(score(data))                  # the caller's dict, for its result's counts
    label = getattr(ep.config, "controller_label", SENSOR)
    record = {"experiment": ep.recipe, "controller": label, "episode": ep.spec.index,
              "frames": ep.frames, "stop": ep.stop, "tared": ft is not None,
              "estimate_offset": trace.offsets.get(getattr(ep.config, "controller", SENSOR)),
              **({"sensor_noise": list(getattr(ep.config, "sensor_noise"))}
                 if label != getattr(ep.config, "controller", SENSOR) else {}), **outcome}
    outcome_path(ep.path).write_text(json.dumps(record, indent=1, default=_plain) + "\n")
    return data


def trace_path(log: Path) -> Path:
    return log.with_name(log.name.removesuffix(".mcap") + ".trace.csv")


def outcome_path(log: Path) -> Path:
    return log.with_name(log.name.removesuffix(".mcap") + ".outcome.json")


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")
