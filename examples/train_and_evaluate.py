"""Release -> train an MLP (and the linear baseline) -> evaluate against the mean predictor
-> export -> run online.

    python examples/train_and_evaluate.py RELEASE [--configs fsds_ik1] [--out runs/mlp1024]

RELEASE is a release directory, e.g. demo-output/registry/demo/0.1.0 after `make demo`.
"""

from __future__ import annotations

import argparse

from ftcollect.estimators import Estimator
from ftcollect.train.checkpoint import load_run
from ftcollect.train.data import load
from ftcollect.train.evaluate import evaluate, markdown
from ftcollect.train.export import export
from ftcollect.train.models import ModelConfig
from ftcollect.train.trainer import TrainConfig, train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("release")
    ap.add_argument("--configs", default="fsds_ik1")
    ap.add_argument("--out", default="runs/mlp1024")
    args = ap.parse_args()

    config = TrainConfig(ModelConfig("mlp", 1024), epochs=20, batch_size=1024, seed=0)
    result = train(args.release, args.configs, config, args.out,
                   progress=lambda e, best: print(f"epoch {e.epoch}: val {e.val_loss:.4f}{' *' if best else ''}"))
    run = load_run(result.run_dir)
    # the identified-model baseline beside it: ridge regression, fitted in closed form
    baseline = train(args.release, args.configs, TrainConfig(ModelConfig.of("linear")), f"{args.out}-linear")
    scores, _, _ = evaluate([run, load_run(baseline.run_dir)], args.release, args.configs, "test")
    print(markdown(scores))

    estimator = Estimator(export(run, "onnx"), threads=2)
    test = load(args.release, tuple(args.configs.split(",")), "test", run.inputs)
    for x, y in zip(test.x[:3], test.y[:3]):            # raw inputs of logged frames in, N / Nm out
        print("estimate", estimator.predict(x).round(2), "sensor", y.round(2))
    # on a robot: estimator.step(q, current) each control tick (q̇, q̈ derived inside)


if __name__ == "__main__":
    main()
