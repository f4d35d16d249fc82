"""Load a training run (checkpoint.json + model.pt) back into an Estimator."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch

from ftcollect.errors import FtcollectError
from ftcollect.datasets.registry import read_manifest
from ftcollect.train.data import DataError, Normalization, check_inputs
from ftcollect.train.models import Estimator, ModelConfig, build
from ftcollect.train.trainer import CHECKPOINT_VERSION


class CheckpointError(FtcollectError):
    """A run directory is not a usable checkpoint, or does not fit the data it is given."""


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
