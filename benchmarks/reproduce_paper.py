"""The paper's whole study on the simulated VS060, by one command (`make paper`): collect,
convert, train Table I's models, fine-tune, identify the GMO, run the four experiments with
the estimators in the loop, and write `benchmarks/results/paper.md`, each of the paper's
Tables I-V beside ours.

At `--scale 1` the datasets are the paper's sizes: FSDS 991,500 frames over IK classes 1, 2
and 3, HGDS 321,000, CSDS 200,000 (the paper gives no size for it), PIDS 95,500, and a test
set of 150,000 frames of FSDS in IK class 1 on seeds none of the training data used. Every
size, the experiments' lengths and the training budgets scale with `--scale` (0.1: the
same study in about a tenth of the time, on a tenth of the data).

What it runs, each stage skipped when its output is already in `--out` (a study cut short
resumes where it stopped):

1. collect (two workers, the `typical` realism profile): fsds in classes 1-3, hgds, csds and
   pids in class 1, and the test fsds;
2. convert: the training release (80/10/10 by episode) and the test release (all test);
3. Table I: MLP 256/512/1024, LSTM 128/256 and the CNN trained on fsds_ik1 and on
   fsds_ik1+2+3, and the linear model, each scored on the test release; batch-1 inference
   time of each exported network;
4. the GMO identified on fsds_ik1; the base MLP 1024 (fsds_ik1) fine-tuned on csds, on
   csds+pids and on hgds (a fifth of its own training frames mixed in), and, ours, on
   csds+pids with the wrench augmentation (--augment-wrench 1); the wrench gain of each
   estimator (train/gain.py) on PIDS's validation and the test frames;
5. the experiments: free-motion (Table II: base MLP, GMO, linear), spiral (Table III: CSDS
   fine-tuned, base, GMO, the augmented one), guide (Table IV: HGDS fine-tuned, base, GMO),
   insert (Table V: CSDS+PIDS fine-tuned, CSDS fine-tuned, base, GMO, the augmented one),
   each with the reference run closed on the F/T sensor; spiral and insert again with the
   estimate tared; the insertion closed on the sensor plus white noise of five sizes (its
   tolerance to estimation error);
6. paper.md (beside `--out`'s own copy, into benchmarks/results/ unless --no-record).

Training budget: the networks train for at most `--epochs` (MLP) and `--seq-epochs` (LSTM,
CNN) epochs with early stopping; a sequence model's epoch draws 1/stride of its windows,
the stride chosen so that an epoch holds about `--windows` windows (scaled).

    python benchmarks/reproduce_paper.py [--scale 1] [--out paper-study] [--no-record]
"""

from __future__ import annotations

import argparse
import functools
from dataclasses import replace
import json
import math
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ftcollect.collect.csds import CsdsConfig, collect_csds
from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.collect.hgds import HgdsConfig, collect_hgds
from ftcollect.collect.pids import PidsConfig, collect_pids
from ftcollect.datasets.release import ConvertOptions, convert
from ftcollect.dynamics.identify import IdentifyConfig, identify
from ftcollect.dynamics.run import export_dynamics, load_any_run
from ftcollect.experiments.estimators import SENSOR
from ftcollect.experiments.free_motion import FreeMotionConfig, collect_free_motion
from ftcollect.experiments.guide import GuideConfig, collect_guide
from ftcollect.experiments.insert import InsertConfig, collect_insert
from ftcollect.experiments.report import report
from ftcollect.experiments.spiral import SpiralConfig, collect_spiral
from ftcollect.sim.backend import sim_backend
from ftcollect.train.checkpoint import load_run
from ftcollect.train.data import load
from ftcollect.train.evaluate import predict, predict_carried, rmse
from ftcollect.train.gain import GAIN_FRAMES, episodes_upto, release_robot, wrench_gain
from ftcollect.train.export import export
from ftcollect.train.models import ModelConfig
from ftcollect.train.trainer import TrainConfig, finetune, train

from bench_models import latency_ms
from results import Report

RESULTS = Path(__file__).with_name("results")
ROOT = Path(__file__).resolve().parent.parent

# the paper's dataset sizes (frames at 100 Hz); CSDS's is not given in its text
SIZES = {"fsds": 991_500, "hgds": 321_000, "csds": 200_000, "pids": 95_500, "test": 150_000}
NETWORKS = [("mlp", 256), ("mlp", 512), ("mlp", 1024), ("lstm", 128), ("lstm", 256), ("cnn", 512)]
CLASS_SETS = {"1": "fsds_ik1", "1,2,3": "fsds_ik1,fsds_ik2,fsds_ik3"}

# the paper's tables, quoted (Shan & Pham, RA-L 2024): Fx Fy Fz N, Tx Ty Tz Nm
PAPER_I = {
    ("CNN", "1"): "4.09 4.52 6.80 0.30 0.31 0.19", ("CNN", "1,2,3"): "4.46 4.98 7.52 0.38 0.38 0.23",
    ("LSTM HS256", "1"): "2.86 2.68 3.69 0.17 0.19 0.08", ("LSTM HS128", "1"): "3.15 2.95 4.04 0.19 0.21 0.08",
    ("LSTM HS256", "1,2,3"): "3.04 2.97 4.70 0.20 0.21 0.08", ("LSTM HS128", "1,2,3"): "3.40 3.36 5.21 0.21 0.23 0.09",
    ("MLP LS1024", "1"): "2.48 2.22 3.39 0.15 0.17 0.06", ("MLP LS512", "1"): "2.90 2.61 3.64 0.17 0.19 0.07",
    ("MLP LS256", "1"): "3.68 3.37 4.45 0.23 0.25 0.08", ("MLP LS1024", "1,2,3"): "2.60 2.44 3.47 0.17 0.18 0.07",
    ("MLP LS512", "1,2,3"): "3.28 3.00 4.56 0.20 0.21 0.08", ("MLP LS256", "1,2,3"): "4.30 3.89 5.33 0.26 0.31 0.09",
}
PAPER_TIMES = {"CNN": "1.95", "LSTM HS256": "2.21", "MLP LS256": "0.20", "MLP LS512": "0.88", "MLP LS1024": "2.43"}
PAPER_II = [("Proposed (MLP 1024, FSDS)", "2.17 2.22 2.28 0.09 0.12 0.08"), ("GMO", "5.22 4.12 5.62 0.20 0.27 0.10")]
PAPER_III = [("CSDS Fine-tuned", "1.60 1.67 2.37 0.12 0.12 0.02"), ("FSDS Trained", "2.43 3.49 4.82 0.26 0.16 0.11"),
             ("GMO", "4.33 5.73 3.74 0.28 0.32 0.41")]
PAPER_IV = [("CSDS Fine-tuned [sic: HGDS in the text]", "3.29 3.07 4.25 0.22 0.15 0.07"),
            ("FSDS Trained (base)", "6.85 6.87 9.88 0.32 0.36 0.23"), ("GMO", "6.11 7.28 8.63 0.42 0.29 0.28")]
PAPER_V = [("CSDS+PIDS Fine-tuned", "1.07 1.67 2.03 0.10 0.08 0.04"),
           ("FSDS Trained (base)", "1.94 2.15 4.56 0.08 0.11 0.15"), ("GMO", "5.53 6.75 3.19 0.34 0.25 0.39")]
AXES = "| Fx | Fy | Fz | Tx | Ty | Tz |"
DIFFERENCES = """\
- **The arm.** Ours is the simulated VS060 at the `{realism}` realism profile (its drives'
  temperatures, load-dependent ripple, gear torsion, cables and the tool as weighed), not the
  paper's real one. What it still lacks of a real drive (README, "The simulated drives"):
  friction that depends on the joint's angle, current-loop and filter dynamics, current
  noise that is not white. Those are what the paper's GMO, a model with friction per joint,
  cannot represent. Here (Table II) the GMO's force RMSE is {gmo_ratio} the base MLP's, where
  on the paper's arm it was 2.4x, 1.9x and 2.5x.
- **The data.** The paper's sizes x {scale:g}; CSDS's size is not in the paper's text (200,000
  frames at scale 1 here). Our test set is 150,000 frames x {scale:g} of fsds in IK class 1
  on a seed no training data used; the paper does not say which classes its test set holds.
- **Training on two CPU cores.** Each MLP trains for at most {epochs} epochs (Adam, batch
  1024, early stopping); each LSTM and the CNN for at most {seq_epochs} epochs of about
  {windows} windows of 100 frames (1/stride of them, drawn anew each epoch), a small part
  of what the paper's training saw: our sequence models are undertrained, and Table I's
  ranking among them says more about the budget than about the architectures. The LSTM is
  scored as it runs online, its state carried from each episode's start.
- **Inference times** are the exported ONNX networks on one core of this machine; the
  paper's hardware and runtime for its times are not stated.
- **The experiments.** Each estimator closes the loop in its own run (same seed: the same
  plate point, the same insertion trials), and its RMSE is over that run's frames after
  the tare; the paper's figures show its estimators on one run. The simulated hand guides
  with random strokes of 3-15 N at the tip; a person guides differently. The insertion is
  several trials at misalignments up to 2 mm and 5 degrees; the paper reports one.
- **The estimate in the loop.** The paper does not say whether its controller filtered the
  estimate. Ours closes the loop on a network's estimate low-passed by the network's own
  derivative filter (3rd-order Butterworth, 10 Hz, causal; the GMO's as it comes: it uses
  no q̈): above that cutoff the currents' share of the arm's own acceleration is not
  cancelled by the filtered q̈ and reads as a wrench. The rows "estimate unfiltered" are the
  insertion closed on the estimate as it comes. The tables score the estimate as it comes.
- **Estimate tare.** The rows "estimate tared" close the loop on the estimate less its
  mean over the tare hold (where the external wrench is zero), as the F/T sensor's bias is
  removed."""


def label_of(kind: str, hidden: int) -> str:
    return {"mlp": f"MLP LS{hidden}", "lstm": f"LSTM HS{hidden}", "cnn": "CNN", "linear": "linear"}[kind]


class Study:
    """The stages, their timings, and the figures paper.md is written from."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args, self.scale, self.out = args, args.scale, Path(args.out)
        self.out.mkdir(parents=True, exist_ok=True)
        # each stage's time, kept in --out so that a resumed study reports the stages it skipped
        self.times_file = self.out / "times.json"
        self.times: dict[str, float] = json.loads(self.times_file.read_text()) if self.times_file.exists() else {}
        self.ran: set[str] = set()          # the stages this command ran (the others resumed)
        self.facts: dict[str, Any] = {}
        self.backend = functools.partial(sim_backend, realism=args.realism)

    def stage(self, name: str, run) -> Any:
        t0 = time.perf_counter()
        print(f"[{time.strftime('%H:%M:%S')}] {name} ...", flush=True)
        result = run()
        self.times[name] = time.perf_counter() - t0
        self.ran.add(name)
        self.times_file.write_text(json.dumps(self.times, indent=1))
        print(f"[{time.strftime('%H:%M:%S')}] {name}: {time.perf_counter() - t0:.0f} s", flush=True)
        return result

    def frames(self, what: str, parts: int = 1) -> int:
        return max(6000, int(round(SIZES[what] * self.scale / parts)))

    def episode(self, frames: int) -> int:
        """Frames per episode: 60 s, fewer where that would leave a dataset under five
        episodes (its splits take whole episodes)."""
        return min(6000, max(1500, frames // 5))

    # -- 1. collect ---------------------------------------------------------------------------
    def collect(self) -> None:
        logs, test = self.out / "logs", self.out / "test-logs"
        n, e = self.frames, self.episode
        jobs = [(f"fsds_ik{k}", logs, collect_fsds, FsdsConfig(ik_class=k, frames=n("fsds", 3), seed=k,
                                                               episode_frames=e(n("fsds", 3)))) for k in (1, 2, 3)]
        jobs += [("hgds_ik1", logs, collect_hgds, HgdsConfig(ik_class=1, frames=n("hgds"), seed=11,
                                                             episode_frames=e(n("hgds")))),
                 ("csds_ik1", logs, collect_csds, CsdsConfig(ik_class=1, frames=n("csds"), seed=12,
                                                             episode_frames=e(n("csds")))),
                 ("pids_ik1", logs, collect_pids, PidsConfig(ik_class=1, frames=n("pids"), seed=13,
                                                             episode_frames=e(n("pids")))),
                 ("test fsds_ik1", test, collect_fsds, FsdsConfig(ik_class=1, frames=n("test"), seed=100,
                                                                  episode_frames=e(n("test"))))]
        for name, where, run, config in jobs:
            done = where / f".{name.replace(' ', '_')}.done"
            if done.exists():
                continue
            if where.exists():            # a collection cut short: its logs start again
                for p in where.glob(f"{name.split()[-1].split('_')[0]}_ik{config.ik_class}_s{config.seed}_*"):
                    p.unlink()
            summary = self.stage(f"collect {name}", lambda: run(config, where, self.backend, workers=2))
            if summary.interrupted:
                raise SystemExit(f"interrupted by {summary.interrupted}: run the same command again to resume")
            self.facts[f"collect {name}"] = {"frames": summary.frames, "wall_s": summary.wall_s,
                                             "real_time": summary.real_time_factor}
            done.write_text(json.dumps(self.facts[f"collect {name}"]))
        for name, _, _, _ in jobs:
            self.facts[f"collect {name}"] = json.loads((self.out / ("test-logs" if name.startswith("test")
                                                                    else "logs") /
                                                        f".{name.replace(' ', '_')}.done").read_text())

    # -- 2. convert ---------------------------------------------------------------------------
    def convert(self) -> tuple[Path, Path]:
        reg = self.out / "registry"
        train_rel, test_rel = reg / "paper" / "1.0.0", reg / "paper-test" / "1.0.0"
        if not train_rel.exists():
            self.stage("convert training", lambda: convert([self.out / "logs"], "paper", "1.0.0", reg))
        if not test_rel.exists():
            self.stage("convert test", lambda: convert([self.out / "test-logs"], "paper-test", "1.0.0", reg,
                                                       ConvertOptions(split=(0.0, 0.0, 1.0))))
        return train_rel, test_rel

    # -- 3. Table I ---------------------------------------------------------------------------
    def stride(self, release: Path, configs: str) -> int:
        manifest = json.loads((release / "manifest.json").read_text())
        frames = sum(int(manifest["frames"][name]["train"]) for name in configs.split(","))
        return max(1, math.ceil(frames / max(1.0, self.args.windows * self.scale)))

    def table_one(self, release: Path, test: Path) -> None:
        runs = self.out / "runs"
        rows = []
        for classes, configs in CLASS_SETS.items():
            for kind, hidden in NETWORKS + [("linear", 2)]:
                name = f"{kind}{hidden}_ik{classes.replace(',', '')}"
                path = runs / name
                if not (path / "checkpoint.json").exists():
                    model = ModelConfig.of("linear") if kind == "linear" else ModelConfig.of(kind, hidden)
                    seq = kind in ("lstm", "cnn")
                    config = TrainConfig(model, epochs=self.args.seq_epochs if seq else self.args.epochs,
                                         batch_size=256 if seq else 1024, patience=self.args.patience, seed=0,
                                         device="cpu", stride=self.stride(release, configs) if seq else 1)
                    self.stage(f"train {name}", lambda: train(release, configs, config, path, overwrite=True))
                rows.append((classes, kind, hidden, path))
        runs_ = [load_any_run(r[3]) for r in rows]
        frames = load(test, ("fsds_ik1",), "test", runs_[0].inputs)
        for run in runs_:
            run.check_release(test)
            run.check_data(test, frames)
        baseline = runs_[0].normalization.y_mean
        self.facts["mean_predictor"] = rmse(np.broadcast_to(baseline, frames.y.shape), frames.y).tolist()
        table = []
        for (classes, kind, hidden, path), run in zip(rows, runs_):
            # an LSTM as it runs online (state carried from each episode's start), scored on
            # the frames a window ends on, as the others
            idx, est = self.stage(f"evaluate {path.name}", lambda: (predict_carried(run, frames) if kind == "lstm"
                                                                     else predict(run, frames)))
            table.append({"classes": classes, "model": label_of(kind, hidden), "rmse": rmse(est, frames.y[idx]).tolist(),
                          "frames": len(idx), "epochs": _epochs(path)})
        self.facts["table_one"] = table
        self.facts["latency_ms"] = {}
        for kind, hidden in NETWORKS:
            path = runs / f"{kind}{hidden}_ik1"
            artefact = path / "estimator.onnx"
            if not artefact.exists():
                export(load_run(path), "onnx")
            self.facts["latency_ms"][label_of(kind, hidden)] = latency_ms(artefact, threads=1)

    # -- 4. the GMO and the fine-tuned models ---------------------------------------------------
    def models(self, release: Path) -> dict[str, Path]:
        runs = self.out / "runs"
        base = runs / "mlp1024_ik1"
        gmo = runs / "gmo"
        if not (gmo / "checkpoint.json").exists():
            self.stage("identify GMO", lambda: identify(release, "fsds_ik1", IdentifyConfig(), gmo, overwrite=True))
        if not (gmo / "observer.json").exists():
            export_dynamics(load_any_run(gmo))
        # (configs, augment_wrench): the paper's three, and ours: CSDS+PIDS with a random wrench
        # superposed on the currents through the kinematics (train/gain.py), as large as the data's
        tuned = {"csds": ("csds_ik1", 0.0), "csds+pids": ("csds_ik1,pids_ik1", 0.0), "hgds": ("hgds_ik1", 0.0),
                 "csds+pids+aug": ("csds_ik1,pids_ik1", 1.0)}
        out = {"base": base, "gmo": gmo, "linear": runs / "linear2_ik1"}
        for name, (configs, augment) in tuned.items():
            path = runs / f"mlp1024-{name.replace('+', '-')}"
            if not (path / "checkpoint.json").exists():
                config = TrainConfig(ModelConfig.of("mlp", 1024), epochs=self.args.epochs, batch_size=1024,
                                     patience=self.args.patience, seed=0, device="cpu", augment_wrench=augment)
                self.stage(f"finetune {path.name}", lambda: finetune(load_run(base), release, configs, config, path,
                                                                     base_share=0.2, overwrite=True))
            out[name] = path
        for key in ("base", "linear", "csds", "csds+pids", "hgds", "csds+pids+aug"):
            if not (out[key] / "estimator.onnx").exists():
                export(load_run(out[key]), "onnx")
        return out

    # -- 4b. the wrench gain: does each estimator sense the wrench in the currents? -------------
    def gains(self, models: dict[str, Path], release: Path, test: Path) -> None:
        keys = ["base", "csds", "csds+pids", "csds+pids+aug", "hgds", "linear", "gmo"]
        where = self.out / "gain.json"
        if where.exists() and set(json.loads(where.read_text()).get("pids_ik1 validation", {})) == set(keys):
            self.facts["gain"] = json.loads(where.read_text())
            return

        def measure() -> dict[str, dict[str, list]]:
            robot = release_robot(release)
            out: dict[str, dict[str, list]] = {}
            for rel, config, split in ((release, "pids_ik1", "validation"), (test, "fsds_ik1", "test")):
                table = out.setdefault(f"{config} {split}", {})
                for key in keys:
                    run = load_any_run(models[key])
                    frames = episodes_upto(load(rel, (config,), split, tuple(run.inputs)), GAIN_FRAMES)
                    table[key] = wrench_gain(run, frames, robot).tolist()
            return out
        self.facts["gain"] = self.stage("wrench gain", measure)
        where.write_text(json.dumps(self.facts["gain"]))

    # -- 5. the experiments -------------------------------------------------------------------------
    def experiments(self, models: dict[str, Path]) -> None:
        s = self.scale
        plan = {
            "free-motion": (FreeMotionConfig(ik_class=1, frames=max(3000, int(30000 * s)), episode_frames=6000,
                                             seed=1000), collect_free_motion, ["base", "gmo", "linear"]),
            "spiral": (SpiralConfig(ik_class=1, frames=max(1, round(3 * s)) * 6000, episode_frames=6000, seed=1000),
                       collect_spiral, ["csds", "base", "gmo", "csds+pids+aug"]),
            "guide": (GuideConfig(ik_class=1, frames=max(1500, int(6000 * s)), episode_frames=6000, seed=1000),
                      collect_guide, ["hgds", "base", "gmo"]),
            "insert": (InsertConfig(ik_class=1, frames=max(3, round(10 * s)) * 6000, episode_frames=6000, seed=1000),
                       collect_insert, ["csds+pids", "csds", "base", "gmo", "csds+pids+aug"]),
        }
        # the force-controlled ones again with the loop's estimate tared on the hold
        for experiment in ("spiral", "insert"):
            config, run, keys = plan[experiment]
            plan[f"{experiment}-tared"] = (replace(config, tare_estimate=True), run, keys)
        # the insertion with the networks' estimates as they come (not low-passed in their band)
        config, run, _ = plan["insert"]
        plan["insert-unfiltered"] = (replace(config, smooth_estimate=False), run, ["csds+pids", "csds+pids+aug"])
        # the insertion's tolerance: the loop closed on the sensor plus white noise (N, Nm), what
        # an unbiased estimator of that error would do
        noise = [(0.0, 0.05), (0.0, 0.1), (0.0, 0.2), (1.5, 0.0), (1.5, 0.1)]
        config, run, _ = plan["insert"]
        plan["insert-tolerance"] = (config, run, [])
        for experiment, (config, run, keys) in plan.items():
            where = self.out / "experiments" / experiment
            arts = tuple(str(_artefact(models[k])) for k in keys)
            labels = tuple(names_of(k) for k in keys)
            runs = [(c, (0.0, 0.0)) for c in (["none"] if experiment == "free-motion" else [SENSOR, *labels])]
            if experiment.endswith(("-tared", "-unfiltered")):
                runs = [(c, (0.0, 0.0)) for c in labels]     # the sensor's run is the one above
            if experiment == "insert-tolerance":
                runs = [(SENSOR, n) for n in noise]
            expected = {replace(config, controller=c, sensor_noise=n).controller_label for c, n in runs}
            if (where / "outcome.json").exists() and \
                    set(json.loads((where / "outcome.json").read_text())["runs"]) == expected:
                continue                            # done with these controllers: resumed
            shutil.rmtree(where, ignore_errors=True)
            for controller, sensor_noise in runs:
                c = replace(config, estimators=arts, labels=labels, controller=controller, sensor_noise=sensor_noise)
                label = c.controller_label
                dest = where / ("logs" if controller == "none" else Path("runs") / label)
                summary = self.stage(f"{experiment} ({label})", lambda: run(c, dest, self.backend, workers=2))
                if summary.interrupted:
                    raise SystemExit(f"interrupted by {summary.interrupted}: run the same command again to resume")
            report(where, experiment.removesuffix("-tared").removesuffix("-tolerance").removesuffix("-unfiltered"))
        for experiment in plan:
            self.facts[experiment] = json.loads((self.out / "experiments" / experiment / "outcome.json").read_text())
            self.facts[f"{experiment} table"] = _read_table(self.out / "experiments" / experiment / "rmse_all.csv")


def _epochs(path: Path) -> str:
    meta = json.loads((path / "checkpoint.json").read_text())
    best, curve = meta.get("best_epoch"), meta.get("curve")
    return f"{best}/{len(curve)}" if best is not None and isinstance(curve, list) else "-"


def _artefact(run: Path) -> Path:
    for name in ("estimator.onnx", "observer.json"):
        if (run / name).exists():
            return run / name
    raise SystemExit(f"{run} is not exported")


def _read_table(path: Path) -> dict[tuple[str, str], list[float]]:
    lines = path.read_text().splitlines()[1:]
    out = {}
    for line in lines:
        cells = line.split(",")
        out[(cells[0], cells[1])] = [float(v) for v in cells[2:8]]
    return out


def _cells(values) -> str:
    return " | ".join("-" if v is None else f"{v:.2f}" for v in values)


def _paper(numbers: str) -> str:
    return " | ".join(numbers.split())


def write_paper(study: Study) -> str:
    f, a, s = study.facts, study.args, study.scale
    total = sum(study.times.values())
    lines = ["# The paper's study, reproduced on the simulated VS060", "",
             f"`python benchmarks/reproduce_paper.py --scale {s:g}` (`make paper`): the realism profile "
             f"`{a.realism}`, the paper's dataset sizes x {s:g}. The paper's numbers are quoted from Shan & Pham, "
             "RA-L 2024, with their table's number; ours are RMSE against the mounted F/T sensor (N, Nm).", ""]
    lines += ["## Data", "", "| dataset | frames | robot time | collected at |", "|---|---:|---:|---:|"]
    for key, fact in f.items():
        if key.startswith("collect "):
            lines.append(f"| {key[8:]} | {fact['frames']:,} | {fact['frames'] / 100 / 60:.0f} min | "
                         f"{fact['real_time']:.0f}x real time |")
    lines += ["", "## Table I: test-set RMSE of the networks", "",
              f"On {f['table_one'][0]['frames']:,} test frames (fsds, IK class 1, seeds no training data used). "
              "Paper: its real VS060's 150,000-frame test set.", "",
              "| model | classes | Fx | Fy | Fz | Tx | Ty | Tz | paper: Fx | Fy | Fz | Tx | Ty | Tz | best epoch / run |",
              "|---|---|" + "---:|" * 13 + "---|"]
    for row in f["table_one"]:
        paper = PAPER_I.get((row["model"], row["classes"]))
        lines.append(f"| {row['model']} | {row['classes']} | {_cells(row['rmse'])} | "
                     f"{_paper(paper) if paper else ' | '.join(['-'] * 6)} | {row['epochs']} |")
    lines.append(f"| mean predictor | 1 | {_cells(f['mean_predictor'])} | {' | '.join(['-'] * 6)} | - |")
    lines += ["", "Inference time, batch 1, the exported ONNX network, one thread (Estimator.predict):", "",
              "| model | ours (ms) | paper (ms, Table I) |", "|---|---:|---:|"]
    for model, ms in f["latency_ms"].items():
        lines.append(f"| {model} | {ms:.3f} | {PAPER_TIMES.get(model, '-')} |")
    for experiment, title, paper_rows, order in (
            ("free-motion", "Table II: free motion, online", PAPER_II, ["mlp1024-fsds", "gmo", "linear"]),
            ("spiral", "Table III: in-contact spiral sliding", PAPER_III, ["mlp1024-csds", "mlp1024-fsds", "gmo",
                                                                             "mlp1024-csds+pids+aug"]),
            ("guide", "Table IV: hand guiding", PAPER_IV, ["mlp1024-hgds", "mlp1024-fsds", "gmo"]),
            ("insert", "Table V: pin insertion", PAPER_V, ["mlp1024-csds+pids", "mlp1024-csds", "mlp1024-fsds",
                                                          "gmo", "mlp1024-csds+pids+aug"])):
        table = f[f"{experiment} table"]
        lines += ["", f"## {title}", ""]
        if experiment == "free-motion":
            lines.append("Every estimator online on the same free motion (fsds's motions and pushes, unseen seeds).")
        else:
            lines.append("Each estimator on its own run, the force loop closed on it (the reference run: the loop "
                         "closed on the F/T sensor).")
        lines += ["", "| estimator | " + AXES[2:], "|---|" + "---:|" * 6]
        for label in order:
            key = ("none", label) if experiment == "free-motion" else (label, label)
            if key in table:
                lines.append(f"| {label} | {_cells(table[key])} |")
        lines += ["", f"The paper ({title.split(':')[0]}), on its real arm:", "", "| model | " + AXES[2:],
                  "|---|" + "---:|" * 6]
        lines += [f"| {name} | {_paper(v)} |" for name, v in paper_rows]
        outcome = f[experiment]["runs"]
        if experiment == "spiral":
            lines += ["", "The task, measured by the F/T sensor over the hold and the spiral (reference 20 N):", "",
                      "| in the loop | spirals passed | normal force mean (N) | RMS error (N) | in the spiral alone (N) |",
                      "|---|---:|---:|---:|---:|"]
            for name, run in [*outcome.items(), *((f"{k}, estimate tared", v)
                                                  for k, v in f["spiral-tared"]["runs"].items())]:
                eps = run["episodes"]
                lines.append(f"| {name} | {sum(bool(e.get('passed')) for e in eps)} of {len(eps)} | "
                             f"{_mean(eps, 'normal_mean_n')} | {_mean(eps, 'normal_rms_error_n')} | "
                             f"{_mean(eps, 'spiral_rms_error_n')} |")
        elif experiment == "guide":
            lines += ["", "The guiding error: the tool's velocity against the admittance law's on the hand's measured "
                      "force (0: follows perfectly; 1: stands still):", "",
                      "| in the loop | relative guiding error | guiding error (mm/s) |", "|---|---:|---:|"]
            for name, run in outcome.items():
                eps = run["episodes"]
                lines.append(f"| {name} | {_mean(eps, 'relative_guiding_error')} | {_mean(eps, 'guiding_error_mm_s')} |")
        elif experiment == "insert":
            lines += ["", "Insertion depth per trial (mm below the rim; success: 18 mm). Paper: the CSDS+PIDS "
                      "fine-tuned model reached 18 mm, the CSDS fine-tuned one got stuck at 12 mm (Sec. V-D).", "",
                      "| in the loop | reached 18 mm | depth per trial (mm) | ended |", "|---|---:|---|---|"]
            for name, run in [*outcome.items(), *((f"{k}, estimate tared", v)
                                                  for k, v in f["insert-tared"]["runs"].items()),
                              *((f"{k}, estimate unfiltered", v) for k, v in f["insert-unfiltered"]["runs"].items())]:
                eps = run["episodes"]
                depths = ", ".join("-" if e.get("depth_mm") is None else f"{e['depth_mm']:.1f}" for e in eps)
                ends = ", ".join(e.get("outcome") or ("safety stop" if e.get("stop") else "-") for e in eps)
                lines.append(f"| {name} | {sum(bool(e.get('passed')) for e in eps)} of {len(eps)} | {depths} | "
                             f"{ends} |")
    lines += ["", "## The insertion's tolerance to estimation error", "",
              "The loop closed on the F/T sensor plus white Gaussian noise of the given std on every force and "
              "torque axis, fresh each frame: what an unbiased estimator with that error would do in the "
              "insertion as the recipe controls it (the same 10 trials as above). Beside it, the estimators' "
              "RMSE on the sensor's insertion run (Table V's second part).", "",
              "| noise: force (N) | torque (Nm) | reached 18 mm | depth per trial (mm) |", "|---:|---:|---:|---|"]
    for run in f["insert-tolerance"]["runs"].values():
        eps = run["episodes"]
        fn, tn = eps[0]["sensor_noise"]
        depths = ", ".join("-" if e.get("depth_mm") is None else f"{e['depth_mm']:.1f}" for e in eps)
        lines.append(f"| {fn:g} | {tn:g} | {sum(bool(e.get('passed')) for e in eps)} of {len(eps)} | {depths} |")
    on_sensor = {k[1]: v for k, v in f["insert table"].items() if k[0] == SENSOR}
    lines += ["", "| estimator, on the sensor's run | Fx | Fy | Fz | Tx | Ty | Tz |", "|---|" + "---:|" * 6]
    lines += [f"| {label} | {_cells(v)} |" for label, v in on_sensor.items()]
    lines += ["", "## Do the estimators sense the wrench in the currents?", "",
              "The wrench gain (`ftcollect evaluate --gain`, train/gain.py): a wrench superposed on one axis at a "
              "time through the currents of every frame, as the kinematics carry it to the drives "
              "(Δi = -Jᵀ w / k_t), and the estimate's change per unit of it (the median over the frames). 1: "
              "the estimator senses that axis in the currents, as physics says; near 0: it does not see it "
              "there and reads it off the motion, a shortcut its data allowed, which a force loop closed on it "
              "breaks by moving the arm otherwise. `+aug` is ours, not the paper's: fine-tuned with a random "
              "wrench of the data's own size superposed on each sample the same way (`--augment-wrench 1`).", ""]
    for where, table in f["gain"].items():
        lines += [f"On {where} frames:", "", "| estimator | Fx | Fy | Fz | Tx | Ty | Tz | worst cross |",
                  "|---|" + "---:|" * 7]
        for key, g in table.items():
            g = np.asarray(g)
            cross = np.abs(g - np.diag(np.diag(g))).max()
            lines.append(f"| {names_of(key)} | {_cells(np.diag(g))} | {cross:.2f} |")
        lines.append("")
    two = f["free-motion table"]
    ratio = np.asarray(two[("none", "gmo")][:3]) / np.asarray(two[("none", "mlp1024-fsds")][:3])
    lines += ["", "## What differs from the paper, and why", "", *DIFFERENCES.format(
        scale=s, epochs=a.epochs, seq_epochs=a.seq_epochs, windows=int(a.windows * s), realism=a.realism,
        gmo_ratio=", ".join(f"{r:.2f}x" for r in ratio) + " (Fx, Fy, Fz)").split("\n")]
    lines += ["", "## Time", "", f"{total / 60:.1f} min in all on this machine ({_machine()}), each stage timed by "
              "the command that ran it:", "", "| stage | s |", "|---|---:|"]
    lines += [f"| {k} | {v:.0f} |" for k, v in study.times.items()]
    return "\n".join(lines) + "\n"


def names_of(key: str) -> str:
    return {"base": "mlp1024-fsds", "linear": "linear", "gmo": "gmo"}.get(key, f"mlp1024-{key}")


def _mean(episodes: list[dict], key: str) -> str:
    values = [e[key] for e in episodes if e.get(key) is not None]
    return f"{np.mean(values):.2f}" if values else "-"


def _machine() -> str:
    from results import machine
    return machine()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=1.0, help="of the paper's dataset sizes (0.1: a tenth)")
    ap.add_argument("--out", default="paper-study")
    ap.add_argument("--realism", default="typical")
    ap.add_argument("--epochs", type=int, default=15, help="most epochs of an MLP")
    ap.add_argument("--seq-epochs", type=int, default=6, help="most epochs of an LSTM or the CNN")
    ap.add_argument("--patience", type=int, default=3)
    ap.add_argument("--windows", type=float, default=10000, help="windows per sequence-model epoch at scale 1")
    ap.add_argument("--no-record", action="store_true", help="do not write benchmarks/results/paper.md")
    args = ap.parse_args()
    record = Report("reproduce_paper" if args.scale == 1 else f"reproduce_paper --scale {args.scale:g}")
    torch.set_num_threads(2)
    study = Study(args)
    t0 = time.perf_counter()
    study.collect()
    release, test = study.convert()
    study.table_one(release, test)
    models = study.models(release)
    study.gains(models, release, test)
    study.experiments(models)
    text = write_paper(study)
    (study.out / "paper.md").write_text(text)
    print(text)
    wall = time.perf_counter() - t0
    if not args.no_record:
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / ("paper.md" if args.scale == 1 else f"paper-scale-{args.scale:g}.md")).write_text(text)
        ran = [k for k in study.times if k in study.ran]
        record.print(f"scale {args.scale:g}: the study's stages {sum(study.times.values()) / 60:.1f} min; this command "
                     f"{wall / 60:.1f} min" + ("" if len(ran) == len(study.times) else
                                             f", having run {len(ran)} of the {len(study.times)} stages (the others "
                                             "were in --out from an earlier run at this scale, with their times)")
                     + "; tables in benchmarks/results/"
                     + ("paper.md" if args.scale == 1 else f"paper-scale-{args.scale:g}.md"))
        record.save()


if __name__ == "__main__":
    main()
