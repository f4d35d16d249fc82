"""The checkpoint format: a run directory that `ftcollect train` writes and every later
command (finetune, evaluate, export) reads.

    RUN/model.pt           the Estimator's state_dict (the network and its normalization)
    RUN/checkpoint.json    checkpoint_version, model (ModelConfig), train (TrainConfig),
                           inputs, target, normalization, dataset (the release: path, name,
                           version, frame format, manifest sha256, configs), frames per split,
                           validation (a split of the release, or the tail of each training
                           episode held out), seed, best_epoch, metrics, curve, signals (what
                           the data was made with: frame period, derivative filter, what the
                           current columns hold: effort, in words, and effort_quantity,
                           "current" or "torque"), torch version, finetuned_from (fine-tuned runs)
    RUN/curve.png          the training curve (the ridge sweep for the linear model)

CHECKPOINT_VERSION is the version `save_run` writes. Version 2 added signals.effort and
validation; `load_run` reads versions 1 and 2 (a version 1 run's data is checked on what it
recorded) and refuses any other with a message that says what to do. signals.effort_quantity
was added within version 2: a run without it was trained on motor currents (every release
then held them).

A run is written into a hidden directory beside RUN and renamed into place when complete
(`writing_run`), so a failed run leaves nothing behind, and an existing run is replaced only
when asked (`overwrite`), and only once the new one is complete.
"""

from __future__ import annotations

import json
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from ftcollect.errors import CheckpointError, ModelConfigError
from ftcollect.train.data import EFFORT_UNITS, Normalization
from ftcollect.train.models import Estimator, ModelConfig, build
from ftcollect.train.rundir import (CHECKPOINT_VERSION, DYNAMICS_KINDS, READS, RunChecks,  # noqa: F401
                                    check_run_dir, describe_filter, read_run_meta, writing_run)

RUN_FILES = ("checkpoint.json", "model.pt")


@dataclass
class Run(RunChecks):
    path: Path
    meta: dict
    config: ModelConfig
    inputs: tuple[str, ...]
    normalization: Normalization
    estimator: Estimator


def save_run(run_dir: str | Path, estimator: Estimator, meta: dict[str, Any]) -> Path:
    """Write a run: model.pt and checkpoint.json (`meta` with the checkpoint version added)."""
    root = Path(run_dir)
    root.mkdir(parents=True, exist_ok=True)
    torch.save(estimator.state_dict(), root / "model.pt")
    (root / "checkpoint.json").write_text(json.dumps({"checkpoint_version": CHECKPOINT_VERSION, **meta},
                                                     indent=2) + "\n")
    return root


def load_run(path: str | Path) -> Run:
    """A network's run (train/finetune); a model-based run is refused (load_any_run)."""
    root, meta = read_run_meta(path)
    source = root / "checkpoint.json"
    if (meta.get("model") or {}).get("kind") in DYNAMICS_KINDS:
        raise CheckpointError(f"{root} is a model-based run (ftcollect identify), not a network: evaluate and export "
                              "take it; to fine-tune, identify again on the new data")
    try:
        config = ModelConfig(**meta["model"])
        inputs = tuple(meta["inputs"])
        norm = Normalization.from_dict(meta["normalization"])
        target = meta["target"]
        meta["dataset"]["format_version"]
    except (KeyError, TypeError, ValueError, ModelConfigError) as exc:
        raise CheckpointError(f"{source} is damaged or incomplete ({type(exc).__name__}: {exc}); "
                              "train the model again") from exc
    quantity = (meta.get("signals") or {}).get("effort_quantity", "current")
    if quantity not in EFFORT_UNITS:
        raise CheckpointError(f"{source} is damaged: signals.effort_quantity is {quantity!r}, neither 'current' nor "
                              "'torque'; train the model again")
    net = build(config, len(inputs), len(target), inputs)
    estimator = Estimator(net, norm.x_mean, norm.x_std, norm.y_mean, norm.y_std)
    weights = root / "model.pt"
    if not weights.is_file():
        raise CheckpointError(f"{root} has no model.pt (the weights); copy the whole run directory, "
                              "or train the model again")
    try:
        estimator.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
    except (OSError, RuntimeError, EOFError, ValueError, KeyError, pickle.UnpicklingError) as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:120]
        raise CheckpointError(f"{weights} does not load into a {config.label} ({first}): it is damaged or "
                              "from another model; copy the run again or train the model again") from exc
    estimator.eval()
    return Run(root, meta, config, inputs, norm, estimator)
