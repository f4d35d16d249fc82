"""What every run directory has, networks' (train/checkpoint.py) and the model-based
estimator's (dynamics/run.py) alike, without torch: the checkpoint version, reading
checkpoint.json, the checks of the data a run was made from (`RunChecks`), and writing a run
directory so that a failed run leaves nothing behind (`writing_run`)."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ftcollect.datasets.registry import read_manifest
from ftcollect.errors import CheckpointError, DataError
from ftcollect.train.data import EffortQuantity, Frames, check_inputs, describe_effort, effort_meaning, same_period

CHECKPOINT_VERSION = 2
READS = (1, 2)
DYNAMICS_KINDS = ("gmo",)                # model-based runs (dynamics/run.py): no model.pt


def describe_filter(d: dict) -> str:
    """'causal 3rd-order Butterworth at 10 Hz' from DerivativeFilter.as_dict()."""
    order = int(d.get("order", 3))
    nth = {1: "1st", 2: "2nd", 3: "3rd"}.get(order, f"{order}th")
    return f"{'causal' if d.get('causal', True) else 'zero-phase'} {nth}-order Butterworth at {float(d.get('cutoff', 0)):g} Hz"


def _period(p: float) -> str:
    return f"{p * 1e3:g} ms ({1 / p:g} Hz)"


class RunChecks:
    """What every run (a network's, or the model-based estimator's: dynamics/run.py) says
    about the data it was made from, and its refusal of data made otherwise."""

    path: Path
    meta: dict
    inputs: tuple[str, ...]
    config: Any

    @property
    def effort_quantity(self) -> EffortQuantity:
        """What its current inputs were: "current" (motor current, A) or "torque" (joint
        torque, Nm); a run that does not say (recorded before it was) took motor currents."""
        return (self.meta.get("signals") or {}).get("effort_quantity", "current")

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
                f"format {have}, whose inputs differ. Train a model on that release, or give this one "
                f"a release of format {trained.split('.')[0]}.x")
        try:
            check_inputs(release, self.inputs)
        except DataError as exc:
            raise CheckpointError(f"{self.path} cannot read {release}: {exc}") from exc

    def differences(self, release: str | Path, frames: Frames) -> list[tuple[str, str]]:
        """How the data of `release` (its manifest, and `frames` read from it) differs from
        what this model was trained on: ('what: trained on X, this release has Y', what
        would make data like the model's) each."""
        manifest = read_manifest(release)
        signals = self.meta.get("signals") or {}
        out = []
        trained_period = signals.get("period")
        if trained_period and frames.period and not same_period(trained_period, frames.period):
            out.append((f"frame period: trained on {_period(trained_period)}, this release has "
                        f"{_period(frames.period)}", f"record at {1 / trained_period:g} Hz (--control-rate)"))
        trained_filter = signals.get("derivative") or {}
        have_filter = (manifest.get("converter") or {}).get("derivative") or {}
        keys = ("cutoff", "order", "causal")
        if trained_filter and have_filter and any(trained_filter.get(k) != have_filter.get(k) for k in keys):
            flags = f"--cutoff {trained_filter.get('cutoff', 10.0):g}" + \
                ("" if trained_filter.get("causal", True) else " --zero-phase")
            out.append((f"derivative filter of q̇, q̈: trained on {describe_filter(trained_filter)}, this release "
                        f"has {describe_filter(have_filter)}", f"convert the logs again with {flags}"))
        trained_quantity = self.effort_quantity
        trained_effort = signals.get("effort")      # not recorded by checkpoint version 1
        have_effort = effort_meaning(manifest, frames.effort)
        if trained_quantity != frames.effort:
            out.append((f"joint effort: trained on {describe_effort(trained_quantity)}, this release has "
                        f"{describe_effort(frames.effort)}",
                        f"give it data of {describe_effort(trained_quantity)}: logs of a robot whose "
                        f"effort_quantity is \"{trained_quantity}\", or bags converted with effort_quantity = "
                        f"\"{trained_quantity}\" in the mapping"))
        elif trained_effort and trained_effort != have_effort:
            out.append((f"what the current inputs hold: trained on {trained_effort}, this release has "
                        f"{have_effort}", "give it data whose currents come from where its training data's did"))
        return out

    def check_data(self, release: str | Path, frames: Frames) -> None:
        """Refuse data made unlike this model's training data, naming every difference."""
        found = self.differences(release, frames)
        if found:
            raise CheckpointError(
                f"{self.path} was trained on data made unlike {release}: " + "; ".join(t for t, _ in found)
                + ". To use this model, " + ", ".join(a for _, a in found) + "; or train a model on this release")


def check_run_dir(out: str | Path, overwrite: bool) -> None:
    """Refuse to write a run to `out` when that would replace something, unless `overwrite`
    is given and `out` is a run (a directory with checkpoint.json): nothing else is ever
    removed."""
    root = Path(out)
    if root.exists() and not root.is_dir():
        raise CheckpointError(f"{root} is a file, not a run directory: choose another --out")
    if root.is_dir() and any(root.iterdir()):
        if not overwrite:
            raise CheckpointError(f"{root} exists and is not empty; choose another --out, or pass --overwrite "
                                  "to replace the run in it")
        if not (root / "checkpoint.json").is_file():
            raise CheckpointError(f"{root} is not a training run (no checkpoint.json) and is not empty; "
                                  "--overwrite replaces only a run directory: choose another --out")


@contextmanager
def writing_run(out: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """A hidden directory beside `out` to write a run into; when the block ends without an
    error it becomes `out` (an existing run there is replaced only with `overwrite`, see
    `check_run_dir`); on an error it is removed and `out` is left as it was."""
    root = Path(out)
    check_run_dir(root, overwrite)
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = root.parent / f".{root.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    old = root.parent / f".{root.name}.old-{os.getpid()}"
    try:
        yield tmp
        check_run_dir(root, overwrite)          # again: something may have appeared meanwhile
        if root.exists():
            os.rename(root, old)
            os.rename(tmp, root)
        else:
            os.rename(tmp, root)
    except BaseException:
        if old.exists() and not root.exists():  # stopped between the two renames: the old run back
            os.rename(old, root)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(old, ignore_errors=True)


def read_run_meta(path: str | Path) -> tuple[Path, dict]:
    """A run directory's checkpoint.json, checked to be one this ftcollect reads."""
    root = Path(path)
    source = root / "checkpoint.json"
    if not source.is_file():
        raise CheckpointError(f"{root} is not a training run: it has no checkpoint.json "
                              "(make one with `ftcollect train`)")
    try:
        meta = json.loads(source.read_text())
    except OSError as exc:
        raise CheckpointError(f"{source} cannot be read ({exc.strerror})") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{source} is damaged (not valid JSON: {exc}); train the model again") from exc
    if not isinstance(meta, dict):
        raise CheckpointError(f"{source} is damaged (not a JSON object); train the model again")
    version = meta.get("checkpoint_version")
    if version not in READS:
        newer = isinstance(version, int) and version > CHECKPOINT_VERSION
        raise CheckpointError(f"{root} has checkpoint version {version}; this ftcollect reads versions "
                              f"{', '.join(map(str, READS))}. "
                              + ("Upgrade ftcollect to read it" if newer else "Train it again"))
    return root, meta
