"""Export a training run as a standalone artefact: raw inputs in, newtons out.

The artefact holds the network and its normalization; a JSON sidecar beside it, named after
it with .json appended (estimator.onnx.json, estimator.pt.json: one per artefact), records
the model kind, input order, window, frame period and derivative filter, which is what
`ftcollect.estimators.Estimator` needs to run it online from raw robot states. An existing
artefact or sidecar is replaced only with `overwrite`.

- MLP: (B, n_inputs) -> (B, 6)
- CNN: (B, window, n_inputs) -> (B, 6)
- LSTM: one step, (B, n_inputs), h (2, B, H), c (2, B, H) -> (wrench, h, c); state carried by the caller
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import torch
from torch import nn

from ftcollect.errors import ExportError
from ftcollect.train.checkpoint import Run
from ftcollect.train.models import Estimator, LSTMNet

FORMATS = ("torchscript", "onnx")
SUFFIX = {"torchscript": ".pt", "onnx": ".onnx"}



class LSTMStep(nn.Module):
    """One normalized LSTM step wrapped with its normalization."""

    def __init__(self, estimator: Estimator) -> None:
        super().__init__()
        assert isinstance(estimator.net, LSTMNet)
        self.net = estimator.net
        self.x_mean, self.x_std = estimator.x_mean, estimator.x_std
        self.y_mean, self.y_std = estimator.y_mean, estimator.y_std

    def forward(self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor):
        y, h, c = self.net.step((x - self.x_mean) / self.x_std, h, c)
        return y * self.y_std + self.y_mean, h, c


def exportable(run: Run) -> tuple[nn.Module, tuple[torch.Tensor, ...]]:
    """The module that gets exported, and example inputs of batch 1."""
    n = len(run.inputs)
    if run.config.kind == "lstm":
        h = torch.zeros(2, 1, run.config.hidden)
        return LSTMStep(run.estimator).eval(), (torch.zeros(1, n), h, h.clone())
    if run.config.kind == "cnn":
        return run.estimator.eval(), (torch.zeros(1, run.config.window, n),)
    return run.estimator.eval(), (torch.zeros(1, n),)


def sidecar(run: Run, fmt: str) -> dict:
    return {"format": fmt, "kind": run.config.kind, "hidden": run.config.hidden, "window": run.config.window,
            "inputs": list(run.inputs), "target": run.meta["target"], "signals": run.meta.get("signals", {}),
            "dataset": run.meta["dataset"], "run": str(run.path)}


def sidecar_path(artefact: str | Path) -> Path:
    """The sidecar of an artefact: its name with .json appended (estimator.onnx.json)."""
    path = Path(artefact)
    return path.with_name(path.name + ".json")


def export(run: Run, fmt: str, out: str | Path | None = None, *, overwrite: bool = False) -> Path:
    """Write `run` as a `fmt` artefact (default RUN/estimator.pt or .onnx) and its sidecar;
    returns the artefact's path."""
    if fmt not in FORMATS:
        raise ExportError(f"format {fmt!r}: use one of {', '.join(FORMATS)}")
    path = Path(out) if out else run.path / f"estimator{SUFFIX[fmt]}"
    side = sidecar_path(path)
    if path.suffix != SUFFIX[fmt]:
        raise ExportError(f"{path}: {'an ONNX' if fmt == 'onnx' else 'a TorchScript'} artefact's name ends in "
                          f"{SUFFIX[fmt]} (the estimator tells the formats apart by it); name it so")
    there = [p for p in (path, side) if p.exists()]
    if there and not overwrite:
        raise ExportError(f"{' and '.join(map(str, there))} exist{'s' if len(there) == 1 else ''}; "
                          "pass --overwrite to replace, or --out another path")
    if any(p.is_dir() for p in there):
        raise ExportError(f"{there[0]} is a directory; give --out a file path")
    path.parent.mkdir(parents=True, exist_ok=True)
    module, args = exportable(run)
    # written beside, renamed into place: an export that fails leaves the old artefact whole
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}{path.suffix}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if fmt == "torchscript":
                traced = torch.jit.trace(module, args)
                torch.jit.save(traced, str(tmp))
            else:
                try:
                    import onnx  # noqa: F401
                except ImportError as exc:
                    raise ExportError("ONNX export needs the onnx extra: pip install 'ftcollect[onnx]'") from exc
                names = ["x", "h", "c"][:len(args)]
                outs = ["wrench", "h_out", "c_out"][:1 if len(args) == 1 else 3]
                dims = {"x": {0: "batch"}} if run.config.kind != "lstm" else None
                torch.onnx.export(module, args, str(tmp), input_names=names, output_names=outs,
                                  dynamic_axes=dims, dynamo=False)
        side_tmp = sidecar_path(tmp)
        side_tmp.write_text(json.dumps(sidecar(run, fmt), indent=2) + "\n")
        os.replace(tmp, path)
        os.replace(side_tmp, side)
    finally:
        tmp.unlink(missing_ok=True)
        sidecar_path(tmp).unlink(missing_ok=True)
    return path
