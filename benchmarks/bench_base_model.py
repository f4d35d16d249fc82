"""The base model from 10 minutes of simulated fsds: training time and RMSE against the mean
predictor, for several collection seeds.

Per seed: `--minutes` of fsds in IK class 1 (60 s episodes, two workers), one release
(80/10/10 by episode); on it the MLP `--hidden` trained at batch 1024 with early stopping,
and the linear identified-model baseline (degree 2, closed form), each scored on the test
split beside the mean of the training split.

    python benchmarks/bench_base_model.py [--seeds 11,12,13] [--minutes 10] [--models mlp,linear]
        [--out base-model]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.datasets.release import convert
from ftcollect.sim.backend import sim_backend
from ftcollect.train.checkpoint import load_run
from ftcollect.train.evaluate import evaluate
from ftcollect.train.models import ModelConfig
from ftcollect.train.trainer import TrainConfig, train

from results import Report


def main() -> None:
    report = Report("bench_base_model")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="11,12,13")
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--hidden", type=int, default=1024)
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--patience", type=int, default=4)
    ap.add_argument("--models", default="mlp,linear")
    ap.add_argument("--out", default="base-model")
    args = ap.parse_args()
    torch.set_num_threads(2)
    out = Path(args.out)
    rows = []
    for seed in (int(s) for s in args.seeds.split(",")):
        release = out / "registry" / f"s{seed}" / "1.0.0"
        if not release.exists():
            collect_fsds(FsdsConfig(ik_class=1, frames=int(args.minutes * 6000), seed=seed),
                         out / f"logs_s{seed}", sim_backend, workers=2)
            convert([out / f"logs_s{seed}"], f"s{seed}", "1.0.0", out / "registry")
        for kind in args.models.split(","):
            model_config = ModelConfig.of("linear") if kind == "linear" else ModelConfig("mlp", args.hidden)
            config = TrainConfig(model_config, epochs=args.epochs, batch_size=1024,
                                 patience=args.patience, seed=0, device="cpu")
            t0 = time.perf_counter()
            result = train(release, "fsds_ik1", config, out / "runs" / f"s{seed}_{kind}", overwrite=True)
            seconds = time.perf_counter() - t0
            scores, _, _ = evaluate([load_run(result.run_dir)], release, "fsds_ik1", "test")
            mean, model = np.asarray(scores[0].rmse), np.asarray(scores[1].rmse)
            rows.append((seed, model_config.label, seconds, mean, model))
            how = "closed form" if result.sweep else f"best epoch {result.best_epoch} of {len(result.curve)}"
            report.print(f"seed {seed}, {model_config.label}: trained in {seconds:.1f} s ({how}); forces "
                         f"{np.round(model[:3], 2)} N vs mean {np.round(mean[:3], 2)} N: "
                         f"{np.round(mean[:3] / model[:3], 2)}x", flush=True)
    report.print("\n| seed | model | training | Fx (N) | Fy (N) | Fz (N) | Tx (Nm) | Ty (Nm) | Tz (Nm) "
                 "| mean / model, forces |")
    report.print("|---|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for seed, label, seconds, mean, model in rows:
        cells = " | ".join(f"{m:.2f} ({b:.2f})" for m, b in zip(model, mean))
        ratio = " / ".join(f"{r:.1f}×" for r in mean[:3] / model[:3])
        report.print(f"| {seed} | {label} | {seconds:.1f} s | {cells} | {ratio} |")
    report.save()


if __name__ == "__main__":
    main()
