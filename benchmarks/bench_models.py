"""The paper's model study on simulated data: RMSE per axis and batch-1 latency.

Collects `--minutes` of fsds per IK class (1, 2, 3; two workers), converts them into one
release, then trains MLP 256/512/1024, LSTM 128/256, the CNN and the linear identified-model
baseline (degree 2) on fsds_ik1 and on
fsds_ik1+2+3 and evaluates each on the test split of the same configs, beside the mean
predictor. Latency: the exported ONNX estimator, batch 1, 2 threads, raw inputs -> N.

    python benchmarks/bench_models.py [--minutes 10] [--epochs 20] [--models mlp1024,lstm128]
        [--configs 'fsds_ik1;fsds_ik1,fsds_ik2,fsds_ik3'] [--out model-study]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.datasets.release import convert
from ftcollect.estimators import Estimator
from ftcollect.sim.backend import sim_backend
from ftcollect.train.checkpoint import load_run
from ftcollect.train.evaluate import evaluate, markdown
from ftcollect.train.export import export
from ftcollect.train.models import ModelConfig
from ftcollect.train.trainer import TrainConfig, train

from results import Report

# kind and size: hidden width, or for the linear baseline the degree of its features
MODELS = [("mlp", 256), ("mlp", 512), ("mlp", 1024), ("lstm", 128), ("lstm", 256), ("cnn", 512), ("linear", 2)]


def latency_ms(path: Path, calls: int = 2000, threads: int = 2) -> float:
    """Median batch-1 Estimator.predict time (ms) of an exported artefact on random inputs."""
    est = Estimator(path, threads=threads)
    x = np.random.default_rng(0).normal(size=(calls, len(est.inputs))).astype(np.float32)
    times = []
    for row in x:
        t0 = time.perf_counter()
        est.predict(row)
        times.append(time.perf_counter() - t0)
    return float(np.median(times[200:])) * 1e3


def main() -> None:
    report = Report("bench_models")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="fsds per IK class")
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--patience", type=int, default=5)
    ap.add_argument("--models", default=",".join(f"{k}{h}" for k, h in MODELS),
                    help="comma-separated kind+hidden, e.g. mlp1024,lstm128,cnn512")
    ap.add_argument("--configs", default="fsds_ik1;fsds_ik1,fsds_ik2,fsds_ik3",
                    help="training config sets, separated by ';'")
    ap.add_argument("--out", default="model-study")
    args = ap.parse_args()
    models = [(k, h) for k, h in MODELS if f"{k}{h}" in args.models.split(",")]
    out = Path(args.out)
    torch.set_num_threads(2)
    release = out / "registry" / "study" / "1.0.0"
    if not release.exists():
        for c in (1, 2, 3):
            frames = int(args.minutes * 60 * 100)
            collect_fsds(FsdsConfig(ik_class=c, frames=frames, episode_frames=6000, seed=100 + c),
                         out / "logs", sim_backend, workers=2)
        convert([out / "logs"], "study", "1.0.0", out / "registry")
    tables = []
    for configs in args.configs.split(";"):
        runs, rows = [], []
        for kind, hidden in models:
            frame = kind in ("mlp", "linear")
            model = ModelConfig.of(kind, degree=hidden) if kind == "linear" else ModelConfig.of(kind, hidden)
            cfg = TrainConfig(model, epochs=args.epochs, batch_size=1024 if frame else 256,
                              patience=args.patience, seed=0, stride=1 if frame else 10)
            run_dir = out / "runs" / configs.replace(",", "+") / f"{kind}{hidden}"
            t0 = time.perf_counter()
            result = train(release, configs, cfg, run_dir, overwrite=True)     # a re-run retrains
            wall = time.perf_counter() - t0
            run = load_run(run_dir)
            runs.append(run)
            ms = latency_ms(export(run, "onnx", overwrite=True))
            how = "closed form" if result.sweep else f"{len(result.curve)} epochs"
            rows.append(f"| {model.label} | {wall:.0f} s ({how}) | {ms:.3f} ms |")
            report.print(f"{configs}: {model.label} trained in {wall:.0f} s, {ms:.3f} ms per estimate", flush=True)
        scores, _, _ = evaluate(runs, release, configs, "test")
        table = (f"### {configs}\n\n" + markdown(scores) + "\n| model | training | latency (ONNX, 2 threads) |\n"
                 "|---|---|---|\n" + "\n".join(rows) + "\n")
        report.print(table, flush=True)
        tables.append(table)
    (out / "model-study.md").write_text("\n".join(tables))
    report.print(f"wrote {out / 'model-study.md'}")
    report.save()


if __name__ == "__main__":
    main()
