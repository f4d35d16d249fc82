"""The checkpoint format: a run directory that `ftcollect train` writes and every later
command (finetune, evaluate, export) reads.

    RUN/model.pt           the Estimator's state_dict (the network and its normalization)
    RUN/checkpoint.json    checkpoint_version, model (ModelConfig), train (TrainConfig),
                           inputs, target, normalization, dataset (the release: path, name,
                           version, frame format, manifest sha256, configs), frames per split,
                           seed, best_epoch, metrics, curve, signals (frame period and
                           derivative filter), torch version, finetuned_from (fine-tuned runs)
    RUN/curve.png          the training curve (the ridge sweep for the linear model)

CHECKPOINT_VERSION is the one version of this layout: `save_run` writes it, `load_run`
refuses any other with a message that says what to do.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from ftcollect.datasets.registry import read_manifest
from ftcollect.errors import CheckpointError, DataError
from ftcollect.train.data import Normalization, check_inputs
from ftcollect.train.models import Estimator, ModelConfig, build

CHECKPOINT_VERSION = 1



@dataclass
class Run:
    path: Path
    meta: dict
    config: ModelConfig
    inputs: tuple[str, ...]
    normalization: Normalization
    estimator: Estimator

    @property
    def label(self) -> str:
        return self.meta.get("label") or f"{self.config.label} ({self.path.name})"

    def check_release(self, release: str | Path) -> None:
        """Refuse a release whose input schema differs from the one this model was trained on."""
        trained = str(self.meta["dataset"]["format_version"])
        have = str(read_manifest(release).get("format_version", "?"))
        if trained.split(".")[0] != have.split(".")[0]:
            raise CheckpointError(
                f"{self.path} was trained on frame format {trained} "
                f"({self.meta['dataset']['name']} {self.meta['dataset']['version']}); {release} has "
                f"format {have}, whose inputs differ. Train or fine-tune a model on that release")
        try:
            check_inputs(release, self.inputs)
        except DataError as exc:
            raise CheckpointError(f"{self.path} cannot read {release}: {exc}") from exc


def save_run(run_dir: str | Path, estimator: Estimator, meta: dict[str, Any]) -> Path:
    """Write a run: model.pt and checkpoint.json (`meta` with the checkpoint version added)."""
    root = Path(run_dir)
    root.mkdir(parents=True, exist_ok=True)
    torch.save(estimator.state_dict(), root / "model.pt")
    (root / "checkpoint.json").write_text(json.dumps({"checkpoint_version": CHECKPOINT_VERSION, **meta},
                                                     indent=2) + "\n")
    return root


def load_run(path: str | Path) -> Run:
    root = Path(path)
    try:
        meta = json.loads((root / "checkpoint.json").read_text())
    except OSError as exc:
        raise CheckpointError(f"{root} is not a training run: no readable checkpoint.json "
                              "(make one with `ftcollect train`)") from exc
    if meta.get("checkpoint_version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{root} has checkpoint version {meta.get('checkpoint_version')}; this "
                              f"ftcollect reads version {CHECKPOINT_VERSION}. Train it again")
    config = ModelConfig(**meta["model"])
    inputs = tuple(meta["inputs"])
    norm = Normalization.from_dict(meta["normalization"])
    net = build(config, len(inputs), len(meta["target"]), inputs)
    estimator = Estimator(net, norm.x_mean, norm.x_std, norm.y_mean, norm.y_std)
    try:
        estimator.load_state_dict(torch.load(root / "model.pt", map_location="cpu", weights_only=True))
    except (OSError, RuntimeError) as exc:
        raise CheckpointError(f"{root}/model.pt does not load into a {config.label}: {exc}") from exc
    estimator.eval()
    return Run(root, meta, config, inputs, norm, estimator)
