"""The online wrench estimator: raw joint positions and currents in, newtons out.

It loads an artefact written by `ftcollect export` (TorchScript needs torch; ONNX needs
onnxruntime, not torch) and its JSON sidecar, the artefact's name with .json appended
(estimator.onnx.json; exports before that wrote one estimator.json for the last format,
still read when it names this artefact's format). Each control tick, `step(q, current)` derives
q̇ and q̈ with the same `Differentiator` the converter used for the training data (same
period, same filter), assembles the inputs in the order the model was trained on and runs
the network: the MLP on the frame, the LSTM one step with its state carried, the CNN on
the last `window` frames (until the window fills, the first frame stands in for the
missing past).

Its "currents" are the joint effort it was trained on, the sidecar's signals.effort_quantity:
motor currents (A), or joint torques (Nm) for a model trained on a release of them (an older
sidecar without it: motor currents). `check_robot` refuses a robot whose effort is the other.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ftcollect.datasets.signals import DerivativeFilter, Differentiator
from ftcollect.errors import EstimatorError
from ftcollect.robot import EFFORT_NAMES, EFFORT_UNITS, Robot, effort_quantity_of



FORMAT_OF_SUFFIX = {".onnx": "onnx", ".pt": "torchscript", ".json": "json"}


def read_sidecar(path: Path) -> dict[str, Any]:
    """The sidecar of the artefact `path`: NAME.json (e.g. estimator.onnx.json), or the
    older shared STEM.json when it names this artefact's format."""
    if not path.is_file():
        raise EstimatorError(f"{path} does not exist: give the path of an exported estimator "
                             "(ftcollect export writes RUN/estimator.onnx or .pt)")
    fmt = FORMAT_OF_SUFFIX.get(path.suffix)
    if fmt is None:
        raise EstimatorError(f"{path}: an estimator ends in .onnx or .pt (a network) or .json (the model-based "
                             "observer)")
    if fmt == "json":                           # the model-based artefact describes itself
        try:
            meta = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise EstimatorError(f"{path} is not a readable estimator ({exc}); export the run again with "
                                 "`ftcollect export --overwrite`") from exc
        if not isinstance(meta, dict) or meta.get("format") != "json" or "dynamics" not in meta:
            raise EstimatorError(f"{path} is not a model-based estimator (ftcollect export of an identify run)")
        return meta
    own, shared = path.with_name(path.name + ".json"), path.with_suffix(".json")
    for candidate in (own, shared):
        try:
            meta = json.loads(candidate.read_text())
        except OSError:
            continue
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise EstimatorError(f"{candidate} is damaged (not valid JSON: {exc}); export the run again "
                                 "with `ftcollect export --overwrite`") from exc
        if candidate == own or meta.get("format") == fmt:
            return meta
        raise EstimatorError(f"{path}: {shared.name} describes the {meta.get('format')} export, not this "
                             f"one; export the run again with `ftcollect export --format {fmt} --overwrite`")
    raise EstimatorError(f"{path}: no sidecar {own.name}; export the run again with `ftcollect export`")


class Estimator:
    def __init__(self, path: str | Path, threads: int = 1) -> None:
        self.path = Path(path)
        self.meta: dict[str, Any] = read_sidecar(self.path)
        self.kind: str = self.meta["kind"]
        self.inputs: tuple[str, ...] = tuple(self.meta["inputs"])
        self.window: int = int(self.meta["window"])
        self.hidden: int = int(self.meta["hidden"])
        signals = self.meta.get("signals") or {}
        self.period: float = float(signals.get("period", 0.01))
        self.filter = DerivativeFilter(**signals["derivative"]) if signals.get("derivative") else DerivativeFilter()
        self.effort_quantity: str = signals.get("effort_quantity", "current")    # older sidecars: current
        if self.effort_quantity not in EFFORT_UNITS:
            raise EstimatorError(f"{self.path}: its sidecar's signals.effort_quantity is {self.effort_quantity!r}, "
                                 "neither 'current' nor 'torque'; export the run again with `ftcollect export "
                                 "--overwrite`")
        groups = {"q": 0, "qd": 6, "qdd": 12, "i": 18}     # offsets in [q, q̇, q̈, current]
        try:
            self._order = np.array([groups[n.rstrip("0123456789")] + int(n[-1]) - 1 for n in self.inputs])
        except (KeyError, ValueError) as exc:
            raise EstimatorError(f"{self.path}: inputs {self.inputs} are not joint q/qd/qdd/i columns") from exc
        self._observer: Any = None
        self._run: Any = None
        if self.path.suffix == ".json":
            from ftcollect.dynamics.run import observer_for

            self._observer = observer_for(self.meta, self.path)
        else:
            self._run = self._load_onnx(threads) if self.path.suffix == ".onnx" else self._load_torchscript(threads)
        self.reset()

    # ---- backends: one function (inputs as float32 arrays) -> outputs as arrays
    def _load_torchscript(self, threads: int):
        try:
            import torch
        except ImportError as exc:
            raise EstimatorError("a TorchScript estimator needs torch; export ONNX to run without it") from exc
        torch.set_num_threads(threads)
        with warnings.catch_warnings():   # torch 2.13 deprecates TorchScript in favour of torch.export
            warnings.simplefilter("ignore", DeprecationWarning)
            module = torch.jit.load(str(self.path), map_location="cpu").eval()

        def run(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
            with torch.inference_mode():
                out = module(*(torch.from_numpy(a) for a in arrays))
            return tuple(o.numpy() for o in out) if isinstance(out, tuple) else (out.numpy(),)
        return run

    def _load_onnx(self, threads: int):
        try:
            import onnxruntime as ort
        except ImportError as exc:
            raise EstimatorError("an ONNX estimator needs onnxruntime: pip install 'ftcollect[onnx]'") from exc
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        session = ort.InferenceSession(str(self.path), options, providers=["CPUExecutionProvider"])
        names = [i.name for i in session.get_inputs()]

        def run(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
            return tuple(session.run(None, dict(zip(names, arrays))))
        return run

    def check_robot(self, robot: Robot) -> None:
        """Refuse a robot whose effort (robot.effort_quantity) is not what this model was
        trained on: its estimates would be off by the torque constant times the gear ratio."""
        have = effort_quantity_of(robot)
        if have != self.effort_quantity:
            def said(q: str) -> str:
                return f"{EFFORT_NAMES[q]} ({EFFORT_UNITS[q]})"
            raise EstimatorError(
                f"{self.path} was trained on {said(self.effort_quantity)}, but this {type(robot).__name__} reports "
                f"{said(have)} as its joint effort: its estimates would be wrong by the torque constant times the gear "
                f"ratio. Use a model trained on {said(have)} (a release of this robot's logs), or a robot whose effort "
                f"is the {EFFORT_NAMES[self.effort_quantity]}")

    @property
    def band(self) -> DerivativeFilter | None:
        """The filter that bounds the band its estimate is a wrench estimate in: its q̇ and
        q̈ come through the derivative filter (a low-pass at `cutoff`) while the currents
        come unfiltered, so above the cutoff the currents' share of the arm's own
        acceleration is not cancelled and reads as an external wrench. None for the
        momentum observer, which uses no q̈ (its own gain is its bandwidth)."""
        return None if self._observer is not None else self.filter

    def reset(self) -> None:
        """Forget the past: derivatives at rest, LSTM state zero, CNN window empty."""
        self._diff = Differentiator(self.period, 6, self.filter)
        self._h = np.zeros((2, 1, self.hidden), np.float32)
        self._c = np.zeros((2, 1, self.hidden), np.float32)
        # the CNN window as a doubled buffer: each frame is written twice, so the last
        # `window` frames are always one contiguous slice (no copy of the window per tick)
        self._buf = np.zeros((1, 2 * self.window, len(self.inputs)), np.float32)
        self._pos = -1
        if self._observer is not None:
            self._observer.reset()

    def features(self, q: np.ndarray, current: np.ndarray) -> np.ndarray:
        """One frame of model inputs, in training order, from raw q (rad) and currents (A; the
        joint torques, Nm, for a model trained on them: effort_quantity)."""
        q = np.asarray(q, dtype=float)
        current = np.asarray(current, dtype=float)
        if q.shape != (6,) or current.shape != (6,):
            raise EstimatorError(f"step() takes 6 joint positions and 6 currents, got {q.shape} and {current.shape}")
        qd, qdd = self._diff.step(q)
        x = np.concatenate((q, qd, qdd, current))[self._order]
        return x if self._observer is not None else x.astype(np.float32)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """One frame of raw model inputs (n_inputs,) -> wrench (6,): fx fy fz N, tx ty tz Nm.
        The model-based observer carries its state from the last reset()."""
        if self._observer is not None:
            v = np.asarray(x, dtype=float).reshape(-1)
            if v.shape[0] != len(self.inputs):
                raise EstimatorError(f"the model takes {len(self.inputs)} inputs ({', '.join(self.inputs)}), "
                                     f"got {v.shape[0]}")
            full = np.empty(24)
            full[self._order] = v
            return self._observer.step(full[0:6], full[18:24])       # its own q̇ from q (observer.py)
        x = np.asarray(x, dtype=np.float32).reshape(1, -1)
        if x.shape[1] != len(self.inputs):
            raise EstimatorError(f"the model takes {len(self.inputs)} inputs ({', '.join(self.inputs)}), "
                                 f"got {x.shape[1]}")
        if self.kind == "lstm":
            y, self._h, self._c = self._run(x, self._h, self._c)
            return y[0]
        if self.kind == "cnn":
            w = self.window
            if self._pos < 0:
                self._buf[0] = x[0]
                self._pos = 0
            self._pos = (self._pos + 1) % w
            self._buf[0, self._pos] = self._buf[0, self._pos + w] = x[0]
            return self._run(self._buf[:, self._pos + 1:self._pos + 1 + w])[0][0]
        return self._run(x)[0][0]

    def step(self, q: np.ndarray, current: np.ndarray) -> np.ndarray:
        """One control tick: raw joint positions (rad) and motor currents (A; or joint torques,
        Nm: effort_quantity) -> wrench."""
        if self._observer is not None:             # no derivative filter: the observer's own q̇
            q, current = np.asarray(q, dtype=float), np.asarray(current, dtype=float)
            if q.shape != (6,) or current.shape != (6,):
                raise EstimatorError(f"step() takes 6 joint positions and 6 currents, got {q.shape} and "
                                     f"{current.shape}")
            return self._observer.step(q, current)
        return self.predict(self.features(q, current))
