"""Per-axis RMSE of estimators on a release split, in the paper's Table I form.

Each model is scored on the frames where it can estimate (sequence models need a full
window inside the episode); the mean predictor (the training split's mean wrench) is the
floor every model must beat.
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from ftcollect.datasets.registry import read_manifest
from ftcollect.errors import TrainError
from ftcollect.schemas.frames import AXES
from ftcollect.train.checkpoint import Run
from ftcollect.train.rundir import DYNAMICS_KINDS
from ftcollect.train.data import Frames, has_split, load, parse_configs, window_ends
from ftcollect.train.models import LSTMNet

HEADER = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")


@dataclass
class Score:
    label: str
    rmse: np.ndarray            # (6,) N, N, N, Nm, Nm, Nm
    frames: int


Counter = Callable[[int], None]


def predict(run: Any, frames: Frames, batch_size: int = 8192, progress: Counter | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """(indices, wrench estimates) over the frames `run` can estimate; `progress(n)` after
    each batch, n frames of `frames` done (len(frames) in all). A model-based run
    (dynamics/run.py) runs its observer through each episode."""
    if run.config.kind in DYNAMICS_KINDS:
        out = run.predict(frames)
        if progress:
            progress(len(frames))
        return out
    ends = window_ends(frames, run.config.window)
    x = torch.from_numpy(frames.x)
    offsets = torch.arange(-(run.config.window - 1), 1)
    out = []
    if progress:
        progress(len(frames) - len(ends))          # the frames no window ends on
    with torch.no_grad():
        for start in range(0, len(ends), batch_size):
            idx = torch.from_numpy(ends[start:start + batch_size])
            batch = x[idx] if run.config.window == 1 else x[idx[:, None] + offsets]
            out.append(run.estimator(batch).numpy())
            if progress:
                progress(len(idx))
    return ends, np.concatenate(out).astype(np.float64)


def predict_carried(run: Run, frames: Frames, progress: Counter | None = None) -> tuple[np.ndarray, np.ndarray]:
    """An LSTM as it runs online: each episode from its first frame with the state carried
    (not reset every window), scored on the same frames as `predict`."""
    est = run.estimator
    net = cast(LSTMNet, est.net)
    out = []
    with torch.no_grad():
        for a, b in zip(frames.starts[:-1], frames.starts[1:]):
            x = (torch.from_numpy(frames.x[a:b]) - est.x_mean) / est.x_std
            seq, _ = net.lstm(net.fc_in(x[None]))
            out.append((net.fc_out(seq[0]) * est.y_std + est.y_mean).numpy())
            if progress:
                progress(int(b - a))
    ends = window_ends(frames, run.config.window)
    return ends, np.concatenate(out).astype(np.float64)[ends]


def rmse(estimate: np.ndarray, measured: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean((estimate - measured.astype(np.float64)) ** 2, axis=0))


def passes(runs: list[Any]) -> int:
    """How many times evaluate runs over the split's frames: once per model, twice for an
    LSTM (windows, and online) and a model-based run (the GMO, and inverse dynamics)."""
    return sum(2 if r.config.kind == "lstm" or r.config.kind in DYNAMICS_KINDS else 1 for r in runs)


def work(runs: list[Any], release: str | Path, configs: str | tuple[str, ...], split: str = "test") -> int:
    """The frames `evaluate` will count through `progress`: the split's frames (from the
    manifest) times `passes`; 0 when the manifest does not say."""
    frames = read_manifest(release).get("frames", {})
    n = sum(int(frames.get(c, {}).get(split, 0)) for c in parse_configs(configs))
    return n * passes(runs)


def evaluate(runs: list[Any], release: str | Path, configs: str | tuple[str, ...], split: str = "test", *,
             verify: bool = True, progress: Counter | None = None
             ) -> tuple[list[Score], dict[str, tuple[np.ndarray, np.ndarray]], Frames]:
    """Score `runs` (networks' Run, model-based DynamicsRun) on `split` of `configs`,
    beside the mean predictor. Every run must have
    been trained on data made like this release's (Run.check_release, Run.check_data); with
    `verify` every file read is checked against the manifest's checksums. `progress(n)`:
    n more frames scored, `work(...)` in all."""
    names = parse_configs(configs)
    if not runs:
        raise TrainError("no models to evaluate: give one or more run directories (--model RUN)")
    for run in runs:
        run.check_release(release)
    inputs = runs[0].inputs
    if any(r.inputs != inputs for r in runs):
        listed = "; ".join(f"{r.path} takes {len(r.inputs)} ({', '.join(r.inputs)})" for r in runs)
        raise TrainError(f"models with different input sets cannot share one table ({listed}); "
                         "evaluate them apart")
    frames = load(release, names, split, inputs, verify=verify)
    for run in runs:
        run.check_data(release, frames)
    # the mean predictor: the mean wrench of the training split of the configs evaluated
    # (for a fine-tuned model that is not the base model's training mean)
    networks = [r for r in runs if r.config.kind not in DYNAMICS_KINDS]
    if all(has_split(release, c, "train") for c in names) or not networks:
        baseline = load(release, names, "train", inputs, verify=verify).y.astype(np.float64).mean(axis=0)
    else:
        baseline = networks[0].normalization.y_mean
    scores = [Score("mean of training split", rmse(np.broadcast_to(baseline, frames.y.shape), frames.y),
                    len(frames))]
    estimates = {}
    for run in runs:
        idx, est = predict(run, frames, progress=progress)
        scores.append(Score(run.label, rmse(est, frames.y[idx]), len(idx)))
        estimates[run.label] = (idx, est)
        if run.config.kind in DYNAMICS_KINDS:
            idx, est = run.predict_inverse_dynamics(frames)
            if progress:
                progress(len(frames))
            label = f"inverse dynamics, {run.config.label.split(', ', 1)[-1]} ({run.path.name})"
            scores.append(Score(label, rmse(est, frames.y[idx]), len(idx)))
            estimates[label] = (idx, est)
        if run.config.kind == "lstm":
            idx, est = predict_carried(run, frames, progress)
            label = f"{run.label}, state carried"
            scores.append(Score(label, rmse(est, frames.y[idx]), len(idx)))
            estimates[label] = (idx, est)
    return scores, estimates, frames


def markdown(scores: list[Score]) -> str:
    lines = ["| Model | " + " | ".join(f"{h} ({'N' if h[0] == 'F' else 'Nm'})" for h in HEADER) + " | frames |",
             "|---|" + "---:|" * (len(HEADER) + 1)]
    for s in scores:
        lines.append(f"| {s.label} | " + " | ".join(f"{v:.3f}" for v in s.rmse) + f" | {s.frames} |")
    return "\n".join(lines) + "\n"


def write_csv(scores: list[Score], path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["model", *(f"rmse_{a}" for a in AXES), "frames"])
        for s in scores:
            w.writerow([s.label, *(f"{v:.6g}" for v in s.rmse), s.frames])


def plot_episode(frames: Frames, estimates: dict[str, tuple[np.ndarray, np.ndarray]], path: Path,
                 episode: int = 0, dt: float = 0.01) -> None:
    """Estimated vs measured wrench over one test episode, one panel per axis."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a, b = int(frames.starts[episode]), int(frames.starts[episode + 1])
    fig, axes = plt.subplots(6, 1, figsize=(9, 11), sharex=True)
    t = (np.arange(a, b) - a) * dt
    for k, ax in enumerate(axes):
        ax.plot(t, frames.y[a:b, k], color="black", lw=1.0, label="F/T sensor")
        for label, (idx, est) in estimates.items():
            sel = (idx >= a) & (idx < b)
            ax.plot((idx[sel] - a) * dt, est[sel, k], lw=0.8, label=label)
        ax.set_ylabel(f"{HEADER[k]} ({'N' if k < 3 else 'Nm'})")
    axes[0].set_title(f"estimate vs measurement: {frames.episodes[episode]}")
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
