"""Which estimators an experiment runs, from what the user names on the command line.

`--estimator RUN` names a training, fine-tuning or identification run directory (or an
exported artefact in one): its export is run online (estimators/estimator.py), so every
kind is accepted, the networks (MLP, LSTM, CNN), the linear model and the momentum observer
alike. Two names are not runs: `ft`, the wrist F/T sensor itself in the loop (the reference
run every estimator is compared with), and `zero`, an estimator that always says zero (the
control: a force-controlled task that passes with it does not test force sensing).
"""

from __future__ import annotations

from pathlib import Path

from ftcollect.errors import ExperimentError
from ftcollect.estimators import Estimator, EstimatorWrenchSource
from ftcollect.estimators.wrench_source import OnlineEstimator, ZeroEstimator
from ftcollect.robot import Robot

SENSOR = "ft"
ZERO = "zero"
RESERVED = (SENSOR, ZERO, "none")          # labels that are not a run's: the sensor, zero, free motion
# what an exported run holds, in the order it is preferred (ftcollect export)
ARTEFACTS = ("estimator.onnx", "estimator.pt", "observer.json")


def artefact(spec: str) -> str:
    """The exported artefact of `spec` (a run directory or an artefact), or `zero`; as a
    string the worker processes can load."""
    if spec == ZERO:
        return spec
    path = Path(spec).expanduser()
    if path.is_file():
        return str(path.resolve())
    if not path.is_dir():
        raise ExperimentError(f"--estimator {spec}: no such run directory (give a run of ftcollect train, finetune "
                              "or identify, its exported artefact, 'zero' or 'ft')")
    for name in ARTEFACTS:
        if (path / name).is_file():
            return str((path / name).resolve())
    raise ExperimentError(f"--estimator {spec}: the run is not exported; run `ftcollect export --model {spec}` "
                          "(a network: ONNX by default; the identified observer: its JSON) and start again")


def labels_of(specs: list[str]) -> list[str]:
    """A short, unique label per estimator: its run directory's name (`ft`, `zero` as given)."""
    out: list[str] = []
    for spec in specs:
        p = Path(spec)
        base = spec if spec in (SENSOR, ZERO) else (p.parent.name if p.suffix in (".onnx", ".pt", ".json") else p.name)
        base = "".join(ch if ch.isalnum() or ch in "-.+" else "-" for ch in base) or "estimator"
        if spec not in (SENSOR, ZERO) and base in RESERVED:
            base += "-run"                    # a run directory named like the sensor's or zero's
        label, k = base, 2
        while label in out:
            label, k = f"{base}-{k}", k + 1
        out.append(label)
    return out


def load(artefact_path: str) -> OnlineEstimator:
    """The online estimator of an artefact (artefact()), one thread."""
    return ZeroEstimator() if artefact_path == ZERO else Estimator(artefact_path, threads=1)


def check_period(artefacts: tuple[str, ...], labels: tuple[str, ...], period: float) -> None:
    """ExperimentError unless every estimator was trained at the robot's control period: it
    derives q̇ and q̈ at the frame period it learned them at, and at another its inputs are
    not what it learned. Before anything runs."""
    for label, a in zip(labels, artefacts):
        trained = getattr(load(a), "period", None)
        if trained is not None and abs(trained - period) > 1e-9:
            raise ExperimentError(
                f"--estimator {label} was trained on frames {trained * 1e3:g} ms apart ({1 / trained:g} Hz), but the "
                f"robot runs a {period * 1e3:g} ms period ({1 / period:g} Hz): its derivatives, and so its estimates, "
                "would be off. Use a model trained on a release at the robot's own rate (its logs converted), or "
                f"--control-rate {1 / trained:g} where the robot allows it")


def sources(artefacts: tuple[str, ...], labels: tuple[str, ...], robot: Robot, *,
            smooth: bool = True) -> dict[str, EstimatorWrenchSource]:
    """label -> a wrench source on each estimator, checked against the robot's effort; what
    it hands the controller low-passed in the estimator's band unless `smooth` is False."""
    return {label: EstimatorWrenchSource(load(a), robot, smooth=smooth) for label, a in zip(labels, artefacts)}
