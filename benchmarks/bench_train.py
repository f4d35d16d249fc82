"""Training throughput and the exported estimator's batch-1 latency.

Throughput, side by side in one process, MLP `--hidden` at `--batch-size` on `--frames`
frames of 24 inputs: (a) ftcollect's loop (the split as one tensor, batches gathered by
index from a seeded permutation), (b) the same model fed pre-made in-memory batches (the
ceiling), (c) a per-index Dataset + DataLoader (what the data path avoids). Rounds are
interleaved so the machine's noise falls on all three.

Latency: raw inputs -> newtons (normalization inside) through `ftcollect.estimators.Estimator`,
batch 1, for MLP 1024, MLP 256, one LSTM 128 step with carried state and one CNN window,
exported to ONNX and TorchScript, with 1 and 2 threads. Untrained weights: latency does not
depend on their values.

    python benchmarks/bench_train.py [--frames 60000] [--rounds 3]
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ftcollect.estimators import Estimator
from ftcollect.train.checkpoint import Run
from ftcollect.train.data import INPUT_SETS, TARGET, Frames, Normalization
from ftcollect.train.export import export
from ftcollect.train.models import Estimator as Network
from ftcollect.train.models import ModelConfig, build
from ftcollect.train.trainer import Tensors

from results import Report


def epoch_ftcollect(net, opt, data: Tensors, batch: int, gen) -> int:
    order = data.ends[torch.randperm(len(data), generator=gen)]
    for s in range(0, len(order), batch):
        x, y = data.batch(order[s:s + batch])
        loss = nn.functional.mse_loss(net(x), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return len(order)


def epoch_premade(net, opt, batches) -> int:
    n = 0
    for x, y in batches:
        loss = nn.functional.mse_loss(net(x), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        n += len(y)
    return n


class PerIndex(torch.utils.data.Dataset):
    def __init__(self, x, y) -> None:
        self.x, self.y = x, y

    def __len__(self) -> int:
        return len(self.x)

    def __getitem__(self, i):
        return self.x[i], self.y[i]


def throughput(frames: int, hidden: int, batch: int, rounds: int) -> dict[str, float]:
    rng = np.random.default_rng(0)
    n_in = len(INPUT_SETS["paper"])
    f = Frames(rng.normal(size=(frames, n_in)).astype(np.float32), rng.normal(size=(frames, 6)).astype(np.float32),
               np.array([0, frames]), ("synthetic",))
    data = Tensors(f, Normalization.of(f), 1, torch.device("cpu"))
    perm = torch.randperm(frames)
    premade = [(data.x[perm[s:s + batch]].clone(), data.y[perm[s:s + batch]].clone()) for s in range(0, frames, batch)]
    loader = torch.utils.data.DataLoader(PerIndex(data.x, data.y), batch_size=batch, shuffle=True)
    nets = {k: build(ModelConfig("mlp", hidden), n_in) for k in ("ftcollect", "premade", "dataloader")}
    opts = {k: torch.optim.Adam(v.parameters(), 1e-3) for k, v in nets.items()}
    gen = torch.Generator().manual_seed(0)
    runs = {"ftcollect": lambda: epoch_ftcollect(nets["ftcollect"], opts["ftcollect"], data, batch, gen),
            "premade": lambda: epoch_premade(nets["premade"], opts["premade"], premade),
            "dataloader": lambda: epoch_premade(nets["dataloader"], opts["dataloader"], loader)}
    for fn in runs.values():      # warm-up
        fn()
    best = {k: 0.0 for k in runs}
    for _ in range(rounds):
        for k, fn in runs.items():
            t0 = time.perf_counter()
            n = fn()
            best[k] = max(best[k], n / (time.perf_counter() - t0))
    return best


def fake_run(config: ModelConfig, root: Path) -> Run:
    inputs = INPUT_SETS["paper"]
    norm = Normalization(np.zeros(len(inputs)), np.ones(len(inputs)), np.zeros(6), np.ones(6))
    torch.manual_seed(0)
    net = Network(build(config, len(inputs)), norm.x_mean, norm.x_std, norm.y_mean, norm.y_std).eval()
    meta = {"target": list(TARGET), "dataset": {}, "signals": {}}
    return Run(root, meta, config, inputs, norm, net)


def latency(estimator: Estimator, calls: int) -> float:
    x = np.random.default_rng(1).normal(size=(calls, len(estimator.inputs))).astype(np.float32)
    for row in x[:200]:
        estimator.predict(row)
    times = np.empty(calls)
    for k, row in enumerate(x):
        t0 = time.perf_counter()
        estimator.predict(row)
        times[k] = time.perf_counter() - t0
    return float(np.median(times))


def step_latency(estimator: Estimator, calls: int) -> float:
    """Estimator.step: raw q and currents in, q̇ and q̈ derived inside, N / Nm out."""
    rng = np.random.default_rng(2)
    q = np.cumsum(rng.normal(scale=1e-3, size=(calls, 6)), axis=0)
    current = rng.normal(size=(calls, 6))
    times = np.empty(calls)
    for k in range(calls):
        t0 = time.perf_counter()
        estimator.step(q[k], current[k])
        times[k] = time.perf_counter() - t0
    return float(np.median(times[200:]))


def main() -> None:
    report = Report("bench_train")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60_000)
    ap.add_argument("--hidden", type=int, default=1024)
    ap.add_argument("--batch-size", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--calls", type=int, default=3000)
    ap.add_argument("--threads", type=int, default=2, help="torch threads for the throughput part")
    args = ap.parse_args()
    report.print(f"machine: {platform.machine()} {platform.processor() or ''}, torch {torch.__version__}")
    torch.set_num_threads(args.threads)
    fps = throughput(args.frames, args.hidden, args.batch_size, args.rounds)
    report.print(f"\ntraining MLP {args.hidden}, batch {args.batch_size}, {args.threads} threads (best of {args.rounds} epochs)")
    for k, v in fps.items():
        report.print(f"  {k:<11} {v:12,.0f} frames/s  {v / fps['premade']:6.1%} of pre-made")
    report.print("\nexported estimator, batch 1, median of raw inputs -> N/Nm (Estimator.predict)")
    models = [ModelConfig("mlp", 1024), ModelConfig("mlp", 256), ModelConfig.of("lstm", 128), ModelConfig.of("cnn")]
    with tempfile.TemporaryDirectory() as tmp:
        report.print(f"  {'model':<14} {'format':<12} {'1 thread':>10} {'2 threads':>10}   "
                     "step(): raw q + currents, derivatives inside, 2 threads")
        for config in models:
            run = fake_run(config, Path(tmp))
            for fmt, suffix in (("onnx", ".onnx"), ("torchscript", ".pt")):
                path = export(run, fmt, Path(tmp) / f"{config.kind}{config.hidden}{suffix}")
                ms = [latency(Estimator(path, threads=t), args.calls) * 1e3 for t in (1, 2)]
                label = config.label if config.kind != "lstm" else f"{config.label} step"
                step = step_latency(Estimator(path, threads=2), args.calls) * 1e3
                report.print(f"  {label:<14} {fmt:<12} {ms[0]:8.3f} ms {ms[1]:8.3f} ms   step() {step:.3f} ms")
    report.save()


if __name__ == "__main__":
    main()
