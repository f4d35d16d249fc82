"""The model-based estimator's run directory, beside the networks' (train/checkpoint.py):

    RUN/checkpoint.json    checkpoint_version, model ({"kind": "gmo", friction, observer_gain}),
                           identify (IdentifyConfig), inputs, target, dataset, frames,
                           validation, signals, robot (description, tool, model hash), metrics,
                           and dynamics: θ (parameter_names' order; the dependent parameters
                           at their CAD values), the CAD θ, the base parameters (kept columns,
                           labels, identified and CAD values), the effort gains k_t, friction
    RUN/report.md          what `ftcollect identify` printed

No model.pt: `load_any_run` gives a DynamicsRun, which `evaluate` scores beside the networks
(the GMO, and the inverse-dynamics estimate as a second row) and `export` writes as a JSON
artefact that `estimators.Estimator` runs online without torch.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ftcollect.dynamics.friction import Friction
from ftcollect.dynamics.model import ArmDynamics, BaseParameters
from ftcollect.dynamics.observer import MomentumObserver, inverse_dynamics_wrench
from ftcollect.errors import CheckpointError
from ftcollect.robots.model import RobotModel
from ftcollect.robots.scene import SceneConfig
from ftcollect.schemas.frames import CURRENT, Q, QD, QDD
from ftcollect.train.rundir import CHECKPOINT_VERSION, DYNAMICS_KINDS, RunChecks, read_run_meta, writing_run

FRICTION_WORDS = {"sigmoid": "sigmoid friction (the paper's)", "load": "load-dependent friction"}


@dataclass(frozen=True)
class DynamicsConfig:
    """What evaluate reads of a run's model: its kind, its window (one frame) and label."""

    kind: str = "gmo"
    friction: str = "load"
    observer_gain: float = 30.0
    window: int = 1

    @property
    def label(self) -> str:
        return f"GMO, {FRICTION_WORDS.get(self.friction, self.friction)}"


@dataclass
class DynamicsRun(RunChecks):
    path: Path
    meta: dict
    config: DynamicsConfig
    inputs: tuple[str, ...]
    dynamics: ArmDynamics
    gains: np.ndarray
    friction: Friction

    @property
    def period(self) -> float:
        return float((self.meta.get("signals") or {}).get("period", 0.01))

    @property
    def current_lag(self) -> float:
        """Frames the currents lag the positions, as identify chose (0 in runs before it chose)."""
        return float((self.meta.get("dynamics") or {}).get("current_lag_frames", 0.0))

    def observer(self) -> MomentumObserver:
        return MomentumObserver(self.dynamics, self.gains, self.friction, self.config.observer_gain, self.period)

    def _columns(self, frames: Any) -> dict[str, np.ndarray]:
        col = {n: k for k, n in enumerate(self.inputs)}
        x = frames.x.astype(np.float64)
        return {g: np.ascontiguousarray(x[:, [col[n] for n in names]])
                for g, names in (("q", Q), ("qd", QD), ("qdd", QDD), ("i", CURRENT))}

    def predict(self, frames: Any) -> tuple[np.ndarray, np.ndarray]:
        """(indices, wrench) of every frame: the GMO run through each episode from its first
        frame on q and the currents, one step per frame as online (its own q̇: observer.py)."""
        c = self._columns(frames)
        return np.arange(len(frames)), self.observer().run(c["q"], c["i"], frames.starts)

    def predict_inverse_dynamics(self, frames: Any) -> tuple[np.ndarray, np.ndarray]:
        c = self._columns(frames)
        return np.arange(len(frames)), inverse_dynamics_wrench(self.dynamics, self.gains, self.friction, c["q"],
                                                               c["qd"], c["qdd"], c["i"], frames.starts,
                                                               self.current_lag)


def robot_of(meta: dict) -> RobotModel:
    robot = meta.get("robot") or {}
    return RobotModel.load(SceneConfig(robot=robot.get("description", "vs060"), tool=robot.get("tool")))


def dynamics_of(meta: dict, source: str | Path) -> tuple[ArmDynamics, np.ndarray, Friction]:
    """(the identified dynamics, the effort gains, the friction) from a run's or an
    artefact's JSON; CheckpointError naming `source` when it does not hold them."""
    try:
        d = meta["dynamics"]
        theta = np.asarray(d["theta"], dtype=float)
        gains = np.asarray(d["effort_gains"], dtype=float)
        friction = Friction.from_dict(d["friction"])
        dynamics = ArmDynamics(robot_of(meta), theta)
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{source} is damaged or incomplete ({type(exc).__name__}: {exc}); identify "
                              "again") from exc
    if gains.shape != (dynamics.joints,):
        raise CheckpointError(f"{source} is damaged: {len(gains)} effort gains for {dynamics.joints} joints")
    return dynamics, gains, friction


def load_dynamics_run(root: Path, meta: dict) -> DynamicsRun:
    try:
        m = meta["model"]
        config = DynamicsConfig(str(m["kind"]), str(m["friction"]), float(m["observer_gain"]))
        inputs = tuple(meta["inputs"])
        meta["dataset"]["format_version"]
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{root / 'checkpoint.json'} is damaged or incomplete ({type(exc).__name__}: "
                              f"{exc}); identify again") from exc
    dynamics, gains, friction = dynamics_of(meta, root / "checkpoint.json")
    return DynamicsRun(root, meta, config, inputs, dynamics, gains, friction)


def dynamics_record(fit: Any, theta: np.ndarray, base: BaseParameters, cad_beta: np.ndarray,
                    cad: np.ndarray) -> dict:
    return {"parameter_names": list(base.names), "theta": theta.tolist(), "cad": cad.tolist(),
            "base": {"independent": base.independent.tolist(), "labels": list(base.labels()),
                     "identified": fit.beta.tolist(), "cad": cad_beta.tolist()},
            "effort_gains": fit.gains.tolist(), "friction": fit.friction.as_dict(), "prior": fit.prior,
            "current_lag_frames": fit.lag,
            # identification's nuisance parameter (identify.py), not used by the estimators
            "acceleration_lag_s": fit.acceleration_lag.tolist()}


def save_dynamics_run(out: str | Path, meta: dict, fit: Any, theta: np.ndarray, base: BaseParameters,
                      cad_beta: np.ndarray, cad: np.ndarray, report: str, *, overwrite: bool = False) -> Path:
    record = {"checkpoint_version": CHECKPOINT_VERSION, **meta,
              "dynamics": dynamics_record(fit, theta, base, cad_beta, cad)}
    with writing_run(out, overwrite) as tmp:
        (tmp / "checkpoint.json").write_text(json.dumps(record, indent=2) + "\n")
        (tmp / "report.md").write_text(report)
    return Path(out)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(r) + " |"
                                                                             for r in rows]


def describe_fit(fit: Any, theta: np.ndarray, cad: np.ndarray, base: BaseParameters, cad_beta: np.ndarray,
                 robot: RobotModel, condition: float, gain: float, gain_scores: dict[str, float],
                 inconsistent: list[str], train_frames: int, val_frames: int) -> str:
    """The identification's report (Markdown): residuals, conditioning, identified against
    the description's values."""
    f, d = fit.friction, robot.params.drive
    joints = range(len(fit.gains))
    lines = [f"# Identification: {FRICTION_WORDS[f.kind]}", "",
             f"{train_frames:,} training frames, {val_frames:,} validation frames; {base.count} base parameters "
             f"of {len(theta)}; condition number of the column-scaled regressor {condition:.3g}.", "",
             f"Chosen on validation: sigmoid steepness φ2 {f.steepness:g} s/rad, Stribeck velocity "
             f"{f.stribeck_velocity:g} rad/s, CAD prior weight {fit.prior:g}, the currents' lag behind the "
             f"positions {fit.lag:g} frame (each joint's acceleration by "
             + ", ".join(f"{1e3 * v:.2g}" for v in fit.acceleration_lag) + " ms more, joints 1-6), observer gain "
             f"{gain:g} 1/s "
             f"(validation wrench RMSE of the inverse-dynamics estimate "
             + " / ".join(f"{v:.3f}" for v in fit.validation_rms) + " N, N, N, Nm, Nm, Nm).", "",
             "## Per joint", ""]
    rows = []
    for j in joints:
        rows.append([f"{j + 1}", f"{fit.residual_rms[j]:.4f}", f"{fit.gains[j]:.4g}", f"{d.torque_constant[j]:.4g}",
                     f"{f.coulomb[j]:.4g}", f"{d.coulomb[j]:.4g}", f"{f.stiction[j]:.4g}", f"{d.stribeck[j]:.4g}",
                     f"{f.viscous[j]:.4g}", f"{d.viscous[j]:.4g}", f"{f.load[j]:.4g}", f"{d.load_coefficient[j]:.4g}",
                     f"{f.offset[j]:.4g}"])
    lines += _table(["joint", "residual RMS Nm", "k_t", "description's k_t", "Coulomb Nm", "description's",
                     "stiction Nm", "description's", "viscous Nm s/rad", "description's", "load", "description's",
                     "offset Nm"], rows)
    lines += ["", "The description's values are those of its params.toml (the simulator's drive model; on a real "
              "arm, estimates). k_t is the effort gain: Nm per A of motor current, joint side.", "",
              "## Base parameters: identified and CAD (the MJCF's)", ""]
    rows = [[label, f"{c:.5g}", f"{b:.5g}"] for label, c, b in zip(base.labels(), cad_beta, fit.beta)]
    lines += _table(["base parameter", "CAD", "identified"], rows)
    lines += ["", "Held at >= 0 (a base parameter that is one mass, principal moment or armature alone): "
              + ("; ".join(fit.held) if fit.held else "none needed"),
              "", "Physically consistent (every link a body, every armature >= 0, with the parameters the "
              "torques do not show at their CAD values): "
              + ("yes" if not inconsistent else "no — " + "; ".join(inconsistent)), "",
              "## Observer gain on validation (mean over axes of wrench RMSE / label std)", ""]
    lines += _table(["L 1/s", "score"], [[k, f"{v:.4f}"] for k, v in gain_scores.items()])
    return "\n".join(lines) + "\n"


def export_dynamics(run: DynamicsRun, out: str | Path | None = None, *, overwrite: bool = False) -> Path:
    """Write the run as one JSON artefact (default RUN/observer.json): what
    estimators.Estimator needs to run the observer online (the robot description and tool,
    θ, the effort gains, the friction, the gain, the frame period and derivative filter),
    without torch. An existing artefact is replaced only with `overwrite`."""
    import os

    from ftcollect.errors import ExportError

    path = Path(out) if out else run.path / "observer.json"
    if path.suffix != ".json":
        raise ExportError(f"{path}: a model-based estimator's artefact is JSON: name it ….json")
    if path.exists() and not overwrite:
        raise ExportError(f"{path} exists; pass --overwrite to replace, or --out another path")
    if path.is_dir():
        raise ExportError(f"{path} is a directory; give --out a file path")
    m = run.meta
    artefact = {"format": "json", "kind": run.config.kind, "observer": "gmo", "model": m["model"],
                "inputs": list(run.inputs), "target": m["target"], "window": 1, "hidden": 0,
                "signals": m.get("signals", {}), "dataset": m["dataset"], "robot": m["robot"],
                "dynamics": m["dynamics"], "run": str(run.path)}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(json.dumps(artefact, indent=2) + "\n")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def observer_for(meta: dict, source: str | Path) -> MomentumObserver:
    """The momentum observer an exported artefact (or a run's checkpoint.json) describes."""
    dynamics, gains, friction = dynamics_of(meta, source)
    try:
        gain = float(meta["model"]["observer_gain"])
        period = float((meta.get("signals") or {}).get("period", 0.01))
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{source} is damaged or incomplete ({type(exc).__name__}: {exc}); export the run "
                              "again") from exc
    return MomentumObserver(dynamics, gains, friction, gain, period)


def load_any_run(path: str | Path) -> Any:
    """A run of either kind: a network's (train/checkpoint.py's Run, which needs torch) or
    the model-based estimator's (DynamicsRun), for the commands that take both (evaluate)."""
    root, meta = read_run_meta(path)
    if (meta.get("model") or {}).get("kind") in DYNAMICS_KINDS:
        return load_dynamics_run(root, meta)
    from ftcollect.train.checkpoint import load_run     # torch

    return load_run(root)
