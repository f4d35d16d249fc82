"""Train an estimator on a release: Adam on MSE of the normalized wrench, early stopping on
the validation split, the best epoch kept. A config without a validation split (too few
episodes) is validated on the last HOLDOUT of each of its training episodes, in time, and
the run says so.

Batches are index slices of tensors that hold the whole split (windows are gathered from
their end indices), so the loop costs what the model costs. Deterministic on CPU from the
seed: same seed, same weights.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ftcollect.datasets.registry import read_manifest
from ftcollect.errors import DataError, ReleaseError, TrainError
from ftcollect.train.checkpoint import Run, check_run_dir, save_run, writing_run
from ftcollect.train.data import (HOLDOUT, INPUT_SETS, TARGET, Frames, Normalization, Notify, concat,  # noqa: F401
                                  hold_out_tails, load, notify_or_warn, parse_configs, release_ref, signal_settings,
                                  validation_frames, window_ends)
from ftcollect.train.gain import Augmentation
from ftcollect.train.models import Estimator, LinearModel, ModelConfig, build
from ftcollect.train.plots import plot_curve, plot_ridge



@dataclass(frozen=True)
class TrainConfig:
    model: ModelConfig = ModelConfig()
    inputs: str = "paper"
    epochs: int = 50
    batch_size: int = 1024
    lr: float = 1e-3
    seed: int = 0
    patience: int = 8            # epochs without a better validation loss before stopping
    device: str = "auto"
    # sequence models: each epoch draws 1/stride of the windows (neighbouring windows
    # share 99 of 100 frames, so an epoch of all of them mostly repeats itself), and is
    # validated on every stride-th validation window (the same ones each epoch)
    stride: int = 1
    # the std of a random wrench superposed on each training sample through the robot's
    # kinematics (train/gain.py: Δi = -Jᵀ w / k_t added to the currents, w to the target), as a
    # multiple of the target's std per axis; 0: off. Every axis is then in the currents at
    # every state of the data, so the network cannot learn a wrench from the motion alone
    augment_wrench: float = 0.0

    def as_dict(self) -> dict:
        d = asdict(self)
        d["model"] = self.model.as_dict()
        return d


@dataclass
class Epoch:
    epoch: int
    train_loss: float
    val_loss: float
    seconds: float


@dataclass
class RunResult:
    run_dir: Path
    best_epoch: int
    best_val_loss: float
    curve: list[Epoch] = field(default_factory=list)
    frames_per_second: float = 0.0
    sweep: dict | None = None       # the linear model's ridge sweep


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise TrainError("--device cuda asked for, but torch sees no CUDA device; use --device cpu or auto")
    if name not in ("cpu", "cuda"):
        raise TrainError(f"device {name!r}: use auto, cpu or cuda")
    return torch.device(name)


class Tensors:
    """A split on the device, normalized, with the indices that end a usable sample."""

    def __init__(self, frames: Frames, norm: Normalization, window: int, device: torch.device,
                 augment: Augmentation | None = None) -> None:
        self.x = torch.from_numpy(((frames.x - norm.x_mean) / norm.x_std).astype(np.float32)).to(device)
        self.y = torch.from_numpy(((frames.y - norm.y_mean) / norm.y_std).astype(np.float32)).to(device)
        self.ends = torch.from_numpy(window_ends(frames, window)).to(device)
        self.window = window
        self._offsets = torch.arange(-(window - 1), 1, device=device)
        self.augment = augment
        if augment is not None:
            # per frame, the normalized currents' change per normalized unit of each axis
            per_unit = augment.per_unit(frames) * (norm.y_std[None, None, :] / norm.x_std[list(augment.currents)][None, :, None])
            self._per_unit = torch.from_numpy(per_unit.astype(np.float32)).to(device)
            self._currents = torch.tensor(augment.currents, device=device)

    def __len__(self) -> int:
        return len(self.ends)

    def batch(self, ends: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.window == 1:
            return self.x[ends], self.y[ends]
        return self.x[ends[:, None] + self._offsets], self.y[ends]

    def augmented(self, ends: torch.Tensor, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """A batch with a random wrench superposed on each sample (constant over its window):
        its currents moved as the robot's kinematics carry it to the drives, its target by it."""
        x, y = self.batch(ends)
        assert self.augment is not None
        w = torch.randn(len(ends), 6, generator=gen).to(y.device) * self.augment.scale
        frames = ends if self.window == 1 else ends[:, None] + self._offsets
        delta = (self._per_unit[frames] @ w.reshape(-1, *([1] * (self.window > 1)), 6, 1)).squeeze(-1)
        x = x.clone()
        x[..., self._currents] += delta
        return x, y + w


def evaluate_loss(net: nn.Module, data: Tensors, batch_size: int = 8192, stride: int = 1) -> float:
    """Mean squared error over the samples of `data`; `stride`: over every stride-th (a fixed
    subset: a sequence model's validation windows, neighbours sharing all but one frame)."""
    net.eval()
    total, n = 0.0, 0
    ends = data.ends[::stride]
    with torch.no_grad():
        for start in range(0, len(ends), batch_size):
            x, y = data.batch(ends[start:start + batch_size])
            total += float(((net(x) - y) ** 2).sum())
            n += y.numel()
    return total / max(n, 1)


def fit(net: nn.Module, train: Tensors, val: Tensors, config: TrainConfig,
        progress: Callable[[Epoch, bool], None] | None = None) -> tuple[dict, list[Epoch], float]:
    """Adam + MSE with early stopping; returns (best state_dict, curve, training frames/s)."""
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    gen = torch.Generator(device="cpu").manual_seed(config.seed)
    best, best_state, stale, curve = math.inf, None, 0, []
    seen, busy = 0, 0.0
    for epoch in range(1, config.epochs + 1):
        t0 = time.perf_counter()
        net.train()
        perm = torch.randperm(len(train), generator=gen)[:max(1, len(train) // config.stride)]
        order = train.ends[perm.to(train.ends.device)]
        total = 0.0
        for start in range(0, len(order), config.batch_size):
            ends = order[start:start + config.batch_size]
            x, y = train.augmented(ends, gen) if train.augment is not None else train.batch(ends)
            loss = nn.functional.mse_loss(net(x), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(y)
        busy += time.perf_counter() - t0
        seen += len(order)
        val_loss = evaluate_loss(net, val, stride=config.stride)
        row = Epoch(epoch, total / len(order), val_loss, time.perf_counter() - t0)
        curve.append(row)
        improved = val_loss < best
        if improved:
            best, stale = val_loss, 0
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        else:
            stale += 1
        if progress:
            progress(row, improved)
        if stale >= config.patience:
            break
    assert best_state is not None
    return best_state, curve, seen / busy if busy else 0.0


RIDGE_DECADES = tuple(range(-9, 3))      # ridge strengths tried: 10^k times the mean feature variance


def fit_ridge(net: LinearModel, train: Tensors, val: Tensors, chunk: int = 65536
              ) -> tuple[dict, list[Epoch], float, dict]:
    """The linear model's weights in closed form: ridge regression on the normalized wrench.

    Minimizes |phi W + b - y|^2 + lam |W - W0|^2 per output axis, W0 the weights the model
    holds when called (zero for a new model, the base model's when fine-tuning: the new data
    then moves the base model only as far as the validation split says it should). lam is
    chosen per axis on the validation split from a sweep over RIDGE_DECADES; b is not
    penalized. Float64 sums over chunks, one eigendecomposition for the whole sweep.
    Returns (state_dict, curve of one row, training frames/s, the sweep).
    """
    t0 = time.perf_counter()
    w0 = net.linear.weight.detach().double().cpu().T            # (m, 6)
    m = net.features.n_features

    def features(data: Tensors):
        with torch.no_grad():
            for start in range(0, len(data.x), chunk):
                yield (net.features(data.x[start:start + chunk]).double().cpu(),
                       data.y[start:start + chunk].double().cpu())

    n, f_sum, y_sum = 0, torch.zeros(m, dtype=torch.float64), torch.zeros(6, dtype=torch.float64)
    ff, fy = torch.zeros(m, m, dtype=torch.float64), torch.zeros(m, 6, dtype=torch.float64)
    for f, y in features(train):
        n += len(f)
        f_sum += f.sum(0)
        y_sum += y.sum(0)
        ff += f.T @ f
        fy += f.T @ y
    f_mean, y_mean = f_sum / n, y_sum / n
    a = ff - n * torch.outer(f_mean, f_mean)                  # centred normal equations
    b = fy - n * torch.outer(f_mean, y_mean)
    evals, evecs = torch.linalg.eigh(a)
    evals = evals.clamp(min=0.0)
    scale = float(a.diagonal().mean())
    lams = [scale * 10.0 ** k for k in RIDGE_DECADES]
    weights = []
    for lam in lams:                                           # (A + lam I) W = B + lam W0
        rhs = evecs.T @ (b + lam * w0)
        weights.append(evecs @ (rhs / (evals + lam)[:, None]))
    stacked = torch.cat(weights, dim=1)                        # (m, 6 * n_lams)
    bias = y_mean.repeat(len(lams)) - f_mean @ stacked
    val_se, val_n = torch.zeros(6 * len(lams), dtype=torch.float64), 0
    for f, y in features(val):
        val_se += ((f @ stacked + bias - y.repeat(1, len(lams))) ** 2).sum(0)
        val_n += len(f)
    val_mse = (val_se / max(val_n, 1)).reshape(len(lams), 6)
    pick = val_mse.argmin(0)                                   # per axis
    w = torch.stack([weights[int(k)][:, j] for j, k in enumerate(pick)], dim=1)
    b0 = y_mean - f_mean @ w
    train_se = torch.zeros(6, dtype=torch.float64)
    for f, y in features(train):
        train_se += ((f @ w + b0 - y) ** 2).sum(0)
    state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    state["linear.weight"] = w.T.float().to(net.linear.weight.device)
    state["linear.bias"] = b0.float().to(net.linear.bias.device)
    seconds = time.perf_counter() - t0
    chosen = val_mse[pick, torch.arange(6)]
    row = Epoch(1, float(train_se.sum() / (6 * n)), float(chosen.mean()), seconds)
    sweep = {"lambda": lams, "val_mse": val_mse.tolist(), "chosen": [lams[int(k)] for k in pick],
             "features": m}
    return state, [row], n / seconds, sweep


def train(release: str | Path, configs: str | tuple[str, ...], config: TrainConfig, out: str | Path,
          progress: Callable[[Epoch, bool], None] | None = None, *, overwrite: bool = False,
          verify: bool = True, notify: Notify | None = None) -> RunResult:
    """Train on `configs` of `release`; write the run (checkpoint, curve) to `out`.

    `out` must not hold anything yet, or, with `overwrite`, hold a run, which the new run
    replaces once complete. With `verify` every file read is checked against the manifest's
    checksums. A config without a validation split is validated on the end of its training
    episodes (HOLDOUT), said through `notify` (a warning when None)."""
    return _train(release, configs, config, out, progress, overwrite=overwrite, verify=verify, notify=notify)


def _train(release: str | Path, configs: str | tuple[str, ...], config: TrainConfig, out: str | Path,
           progress: Callable[[Epoch, bool], None] | None, *, overwrite: bool, verify: bool,
           notify: Notify | None, base: Run | None = None, base_share: float = 0.0) -> RunResult:
    if config.inputs not in INPUT_SETS:
        raise TrainError(f"input set {config.inputs!r} is not one of {', '.join(INPUT_SETS)}")
    inputs = INPUT_SETS[config.inputs]
    if config.augment_wrench and config.model.kind == "linear":
        raise TrainError("--augment-wrench is for the models trained by gradient (mlp, lstm, cnn); the linear "
                         "model is solved in closed form on the data as it is")
    names = parse_configs(configs)
    device = pick_device(config.device)
    check_run_dir(out, overwrite)
    if base is not None:
        base.check_release(release)
    torch.manual_seed(config.seed)
    train_frames = load(release, names, "train", inputs, verify=verify)
    if base is not None:
        base.check_data(release, train_frames)
    train_frames, val_frames, validation = validation_frames(release, names, inputs, train_frames, verify, notify)
    extra, mixed = (_base_frames(base, base_share, verify, notify) if base is not None and base_share > 0
                    else (None, None))
    if extra is not None:
        train_frames = concat(train_frames, extra)
    norm = base.normalization if base is not None else Normalization.of(train_frames)
    window = config.model.window
    augment = Augmentation.of(release, inputs, config.augment_wrench) if config.augment_wrench else None
    train_t = Tensors(train_frames, norm, window, device, augment)
    val_t = Tensors(val_frames, norm, window, device)
    net = build(config.model, len(inputs), len(TARGET), inputs).to(device)
    if base is not None:
        net.load_state_dict({k.removeprefix("net."): v for k, v in base.estimator.state_dict().items()
                             if k.startswith("net.")})
    sweep = None
    if isinstance(net, LinearModel):
        net.features.set_normalization(norm.x_mean, norm.x_std)
        best_state, curve, fps, sweep = fit_ridge(net, train_t, val_t)
    else:
        best_state, curve, fps = fit(net, train_t, val_t, config, progress)
    net.load_state_dict(best_state)
    best = min(curve, key=lambda e: e.val_loss)
    estimator = Estimator(net.cpu(), norm.x_mean, norm.x_std, norm.y_mean, norm.y_std)
    meta = {
        "model": config.model.as_dict(),
        "train": config.as_dict(),
        "inputs": list(inputs),
        "target": list(TARGET),
        "normalization": norm.as_dict(),
        "dataset": release_ref(release, names).as_dict(),
        "frames": {"train": len(train_frames), "validation": len(val_frames)},
        "validation": validation,
        "verified": verify,
        "seed": config.seed,
        "best_epoch": best.epoch,
        "metrics": {"val_mse_normalized": best.val_loss, "train_frames_per_second": fps,
                    **({"ridge": sweep} if sweep else {})},
        "curve": [asdict(e) for e in curve],
        "signals": signal_settings(release, train_frames),
        "torch": torch.__version__,
    }
    if base is not None:
        meta["finetuned_from"] = {"run": str(base.path), "dataset": base.meta["dataset"], "base_share": base_share,
                                  **({"mixed_in": mixed} if mixed else {})}
    with writing_run(out, overwrite) as tmp:
        save_run(tmp, estimator, meta)
        if sweep:
            plot_ridge(sweep, tmp / "curve.png", config.model.label)
        else:
            plot_curve([e.train_loss for e in curve], [e.val_loss for e in curve], tmp / "curve.png",
                       config.model.label)
    return RunResult(Path(out), best.epoch, best.val_loss, curve, fps, sweep)


def _base_frames(run: Run, share: float, verify: bool, notify: Notify | None) -> tuple[Frames, dict]:
    """The first `share` of the base run's training frames (whole episodes, the last one cut
    where the share ends), and what was mixed in, said through `notify`."""
    ref = run.meta["dataset"]
    try:
        base = load(ref["path"], tuple(ref["configs"]), "train", tuple(run.inputs), verify=verify)
    except ReleaseError as exc:
        raise TrainError(f"--base-share mixes in the base run's training data, from {ref['path']} "
                         f"(recorded in {run.path}/checkpoint.json): {exc}; or pass --base-share 0 to "
                         "fine-tune without it") from exc
    end = max(1, round(share * len(base)))
    whole = int(np.searchsorted(base.starts, end, side="right")) - 1     # episodes entirely inside
    starts = base.starts[base.starts < end].tolist() + [end]
    n_eps = len(starts) - 1
    extra = Frames(base.x[:end], base.y[:end], np.asarray(starts, dtype=np.int64), base.episodes[:n_eps], base.period,
                   base.effort)
    total_eps = len(base.starts) - 1
    cut = n_eps - whole
    notify_or_warn(notify, f"mixed in {end:,} of the base run's {len(base):,} training frames ({end / len(base):.0%}, "
                    f"--base-share {share:g}): {whole} whole episode(s)"
                    + (" and the first part of another" if cut else "")
                    + f" of its {total_eps} ({', '.join(ref['configs'])})")
    return extra, {"frames": end, "of_frames": len(base), "episodes": n_eps, "of_episodes": total_eps,
                   "last_cut": bool(cut)}


def finetune(run: Run, release: str | Path, configs: str | tuple[str, ...], config: TrainConfig, out: str | Path,
             base_share: float = 0.0, progress: Callable[[Epoch, bool], None] | None = None, *,
             overwrite: bool = False, verify: bool = True, notify: Notify | None = None) -> RunResult:
    """Start from a trained run (its weights and normalization) and train on other configs,
    optionally mixing in the first `base_share` of the base run's training frames. The
    release must be made as the base run's data was (Run.check_data)."""
    if config.model != run.config:
        raise TrainError(f"fine-tuning keeps the base model: {run.path} is a {run.config.label} "
                         f"({run.config.as_dict()}), asked for {config.model.as_dict()}")
    if INPUT_SETS.get(config.inputs) != run.inputs:
        raise TrainError(f"fine-tuning keeps the base model's input set: {run.path} takes "
                         f"{', '.join(run.inputs)}; asked for input set {config.inputs!r}")
    if not 0.0 <= base_share <= 1.0:
        raise TrainError(f"--base-share {base_share:g}: give a share between 0 and 1")
    return _train(release, configs, config, out, progress, overwrite=overwrite, verify=verify, notify=notify,
                  base=run, base_share=base_share)
