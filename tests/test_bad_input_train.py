"""Bad inputs to train, finetune, evaluate and export, as a lab meets them: a damaged release,
a run directory that exists, data made unlike the model's, too few episodes, broken runs.
Each must exit 1 with a message that says what is wrong and what to do, no traceback, and
leave every file as it was (tests/cli_cases.py). The releases are real (simulated fsds
logs converted by `convert`), the runs real (the linear model, trained in a second)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from cli_cases import Case, run_case
from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.datasets.release import ConvertOptions, convert
from ftcollect.datasets.signals import DerivativeFilter
from ftcollect.errors import EstimatorError
from ftcollect.sim.backend import sim_backend
from ftcollect.train.models import ModelConfig
from ftcollect.train.trainer import TrainConfig, train

LAB: dict[str, Path] = {}      # what the module fixture built: releases and runs, read-only


def _bag(path: Path, seconds: float = 6.0) -> None:
    """A rosbag2 of another robot at 100 Hz: joint states (effort in mA) and a wrench."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cj = w.add_connection("/robot/joints", "sensor_msgs/msg/JointState", typestore=ts)
        cf = w.add_connection("/ati/wrench", "geometry_msgs/msg/WrenchStamped", typestore=ts)
        v3 = T["geometry_msgs/msg/Vector3"]
        for k in range(1, int(seconds * 100)):
            t = k / 100
            stamp = T["builtin_interfaces/msg/Time"](sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
            q = 0.3 * np.sin(0.5 * t + np.arange(6))
            hdr = T["std_msgs/msg/Header"](stamp=stamp, frame_id="")
            js = T["sensor_msgs/msg/JointState"](header=hdr, name=[f"j{j}" for j in range(1, 7)], position=q,
                                                  velocity=np.zeros(0), effort=1000.0 * (q + 1))
            ft = T["geometry_msgs/msg/WrenchStamped"](header=hdr, wrench=T["geometry_msgs/msg/Wrench"](
                force=v3(x=t, y=2 * t, z=-t), torque=v3(x=0.1, y=0.2, z=0.3)))
            w.write(cj, int(t * 1e9), ts.serialize_cdr(js, "sensor_msgs/msg/JointState"))
            w.write(cf, int(t * 1e9), ts.serialize_cdr(ft, "geometry_msgs/msg/WrenchStamped"))


MAPPING = """
joint_states = "/robot/joints"
joint_names = ["j1", "j2", "j3", "j4", "j5", "j6"]
current_scale = 0.001
wrench = "/ati/wrench"
rate = 100.0
recipe = "fsds"
ik_class = 1
"""


@pytest.fixture(scope="module", autouse=True)
def lab(tmp_path_factory) -> dict[str, Path]:
    """Releases: sim (100 Hz: fsds_ik1 of 3 episodes, fsds_ik2 of one), zp (the same logs,
    q̇ and q̈ zero-phase at 3 Hz), fast (fsds_ik1 at 125 Hz; fsds_ik2 at 100 Hz), bag (another
    robot's bag); runs: linear models trained on sim and on zp."""
    from ftcollect.datasets.bags import TopicMapping

    root = tmp_path_factory.mktemp("lab")
    logs, fast_logs = root / "logs", root / "logs125"
    collect_fsds(FsdsConfig(ik_class=1, frames=6000, episode_frames=2000, seed=1), logs, sim_backend, workers=2)
    collect_fsds(FsdsConfig(ik_class=2, frames=2000, episode_frames=2000, seed=2), logs, sim_backend, workers=1)
    collect_fsds(FsdsConfig(ik_class=1, frames=3000, episode_frames=1000, seed=3, control_period=0.008),
                 fast_logs, sim_backend, workers=2)
    reg = root / "reg"
    said: list[str] = []          # convert's warnings: fsds_ik2's one episode, on purpose
    LAB["sim"] = convert([logs], "sim", "1.0.0", reg, warn=said.append).path
    zero_phase = ConvertOptions(derivative=DerivativeFilter(cutoff=3.0, causal=False))
    LAB["zp"] = convert([logs], "zp", "1.0.0", reg, zero_phase, warn=said.append).path
    LAB["fast"] = convert([fast_logs, *sorted(logs.glob("fsds_ik2_*.mcap"))], "fast", "1.0.0", reg,
                          warn=said.append).path
    assert said and all("fsds_ik2 has 1 episode" in w for w in said), said
    _bag(root / "other_robot")
    (root / "mapping.toml").write_text(MAPPING)
    LAB["bag"] = convert([root / "other_robot"], "bag", "1.0.0", reg,
                         mapping=TopicMapping.load(root / "mapping.toml"), warn=said.append).path
    linear = TrainConfig(ModelConfig.of("linear"), device="cpu")
    LAB["run"] = train(LAB["sim"], "fsds_ik1", linear, root / "runs" / "linear").run_dir
    LAB["zp_run"] = train(LAB["zp"], "fsds_ik1", linear, root / "runs" / "linear_zp").run_dir
    return LAB


# ---- setups: copies of what the lab built, then the damage ----------------------------------
def _copy(*names: str):
    def setup(d: Path) -> None:
        for name in names:
            shutil.copytree(LAB[name], d / name)
    return setup


def _then(*steps):
    def setup(d: Path) -> None:
        for step in steps:
            step(d)
    return setup


def _flip(rel: str):
    """One byte in the middle of a file flipped."""
    def setup(d: Path) -> None:
        path = d / rel
        data = bytearray(path.read_bytes())
        data[len(data) // 2] ^= 0xFF
        path.write_bytes(bytes(data))
    return setup


def _write(rel: str, text: str):
    def setup(d: Path) -> None:
        (d / rel).parent.mkdir(parents=True, exist_ok=True)
        (d / rel).write_text(text)
    return setup


def _remove(rel: str):
    return lambda d: (d / rel).unlink()


def _edit_json(rel: str, edit):
    def setup(d: Path) -> None:
        data = json.loads((d / rel).read_text())
        edit(data)
        (d / rel).write_text(json.dumps(data))
    return setup


def _train_in(d: Path) -> None:
    """A run trained on a release inside d (so that the case can damage the release)."""
    train(d / "sim", "fsds_ik1", TrainConfig(ModelConfig.of("linear"), device="cpu"), d / "own_run")


def _export(fmt: str):
    def setup(d: Path) -> None:
        from ftcollect.train.checkpoint import load_run
        from ftcollect.train.export import export
        export(load_run(d / "run"), fmt)
    return setup


TRAIN_FILE = "data/fsds_ik1/train-00000-of-00001.parquet"
VAL_FILE = "data/fsds_ik1/validation-00000-of-00001.parquet"
TEST_FILE = "data/fsds_ik1/test-00000-of-00001.parquet"
LINEAR = ("--model", "linear", "--device", "cpu")
DAMAGED = r"is damaged: its sha256 differs from the manifest's; download or publish the release again.*--no-verify"


def _trained_on(what: str, advice: str) -> str:
    return rf"was trained on data made unlike .*{what}.*\. To use this model, {advice}.*; or train a model on this release"


CASES = [
    # ---- 4. integrity on read: the files a command reads are checked, the damaged one named
    Case("train_on_a_damaged_training_file",
         ("train", "--data", "{d}/sim", "--configs", "fsds_ik1", *LINEAR, "--out", "{d}/new"),
         rf"{TRAIN_FILE}.*{DAMAGED}", setup=_then(_copy("sim"), _flip(f"sim/{TRAIN_FILE}"))),
    Case("train_on_a_damaged_validation_file",
         ("train", "--data", "{d}/sim", "--configs", "fsds_ik1", *LINEAR, "--out", "{d}/new"),
         rf"{VAL_FILE}.*{DAMAGED}", setup=_then(_copy("sim"), _flip(f"sim/{VAL_FILE}"))),
    Case("train_when_the_manifest_has_another_checksum",
         ("train", "--data", "{d}/sim", "--configs", "fsds_ik1", *LINEAR, "--out", "{d}/new"),
         rf"{TRAIN_FILE} is damaged.*--no-verify",
         setup=_then(_copy("sim"), _edit_json("sim/manifest.json", lambda m: m["files"].update({TRAIN_FILE: "0" * 64})))),
    Case("evaluate_on_a_damaged_test_file",
         ("evaluate", "--model", "{d}/run", "--data", "{d}/sim", "--configs", "fsds_ik1", "--out", "{d}/eval"),
         rf"{TEST_FILE}.*{DAMAGED}", setup=_then(_copy("sim", "run"), _flip(f"sim/{TEST_FILE}"))),
    Case("finetune_on_a_damaged_release",
         ("finetune", "--from", "{d}/run", "--data", "{d}/sim", "--configs", "fsds_ik2", "--out", "{d}/ft"),
         r"fsds_ik2/train-00000-of-00001\.parquet.*" + DAMAGED,
         setup=_then(_copy("sim", "run"), _flip("sim/data/fsds_ik2/train-00000-of-00001.parquet"))),
    Case("finetune_whose_base_data_is_damaged",
         ("finetune", "--from", "{d}/own_run", "--data", "{d}/sim", "--configs", "fsds_ik2", "--base-share", "0.5",
          "--out", "{d}/ft"),
         rf"--base-share mixes in the base run's training data.*{TRAIN_FILE}.*is damaged.*--base-share 0",
         setup=_then(_copy("sim"), _train_in, _flip(f"sim/{TRAIN_FILE}"))),
    Case("finetune_whose_base_data_is_gone",
         ("finetune", "--from", "{d}/own_run", "--data", "{d}/sim2", "--configs", "fsds_ik2", "--base-share", "0.2",
          "--out", "{d}/ft"),
         r"base run's training data.*is not a release.*--base-share 0",
         setup=_then(_copy("sim"), _train_in, lambda d: shutil.move(d / "sim", d / "sim2"))),
    # ---- 5. nothing overwritten silently
    Case("train_into_an_existing_run",
         ("train", "--data", "{d}/sim", "--configs", "fsds_ik1", *LINEAR, "--out", "{d}/run"),
         r"run exists and is not empty; choose another --out, or pass --overwrite", setup=_copy("sim", "run")),
    Case("finetune_into_an_existing_run",
         ("finetune", "--from", "{d}/run", "--data", "{d}/sim", "--configs", "fsds_ik2", "--out", "{d}/run"),
         r"run exists and is not empty.*--overwrite", setup=_copy("sim", "run")),
    Case("overwrite_what_is_not_a_run",
         ("train", "--data", "{d}/sim", "--configs", "fsds_ik1", *LINEAR, "--out", "{d}/notes", "--overwrite"),
         r"notes is not a training run \(no checkpoint\.json\).*choose another --out",
         setup=_then(_copy("sim"), _write("notes/ideas.txt", "keep me"))),
    Case("train_out_is_a_file",
         ("train", "--data", "{d}/sim", "--configs", "fsds_ik1", *LINEAR, "--out", "{d}/notes.txt"),
         r"notes\.txt is a file, not a run directory", setup=_then(_copy("sim"), _write("notes.txt", "x"))),
    Case("export_over_an_existing_artefact",
         ("export", "--model", "{d}/run", "--format", "onnx"),
         r"estimator\.onnx and .*estimator\.onnx\.json exist; pass --overwrite",
         setup=_then(_copy("run"), _export("onnx"))),
    Case("export_with_the_wrong_suffix",
         ("export", "--model", "{d}/run", "--format", "onnx", "--out", "{d}/estimator.pt"),
         r"an ONNX artefact's name ends in \.onnx", setup=_copy("run")),
    Case("evaluate_over_an_earlier_evaluation",
         ("evaluate", "--model", "{d}/run", "--data", "{d}/sim", "--configs", "fsds_ik1", "--out", "{d}/eval"),
         r"eval holds an earlier evaluation \(rmse\.md\).*--overwrite",
         setup=_then(_copy("sim", "run"), _write("eval/rmse.md", "| earlier |"))),
    # ---- 6. where a model meets data
    Case("evaluate_on_another_derivative_filter",
         ("evaluate", "--model", "{d}/run", "--data", "{d}/zp", "--configs", "fsds_ik1", "--out", "{d}/eval"),
         _trained_on("derivative filter of q̇, q̈: trained on causal 3rd-order Butterworth at 10 Hz, this release "
                     "has zero-phase 3rd-order Butterworth at 3 Hz", "convert the logs again with --cutoff 10"),
         setup=_copy("zp", "run")),
    Case("evaluate_on_another_frame_period",
         ("evaluate", "--model", "{d}/run", "--data", "{d}/fast", "--configs", "fsds_ik1", "--out", "{d}/eval"),
         _trained_on(r"frame period: trained on 10 ms \(100 Hz\), this release has 8 ms \(125 Hz\)",
                     r"record at 100 Hz \(--control-rate\)"), setup=_copy("fast", "run")),
    Case("evaluate_on_another_period_and_filter",
         ("evaluate", "--model", "{d}/zp_run", "--data", "{d}/fast", "--configs", "fsds_ik1", "--out", "{d}/eval"),
         _trained_on(r"frame period: trained on 10 ms.*; derivative filter of q̇, q̈: trained on zero-phase",
                     r"record at 100 Hz \(--control-rate\), convert the logs again with --cutoff 3 --zero-phase"),
         setup=_copy("fast", "zp_run")),
    Case("evaluate_on_another_robots_currents",
         ("evaluate", "--model", "{d}/run", "--data", "{d}/bag", "--configs", "fsds_ik1", "--split", "train",
          "--out", "{d}/eval"),
         _trained_on(r"what the current inputs hold: trained on motor current \(A\): the effort of ftcollect "
                     r"logs' /joint_states, this release has effort of /robot/joints x 0\.001", "give it data"),
         setup=_copy("bag", "run")),
    Case("evaluate_on_another_frame_format",
         ("evaluate", "--model", "{d}/run", "--data", "{d}/sim", "--configs", "fsds_ik1", "--out", "{d}/eval"),
         r"trained on frame format 1\.1\.0.*has format 2\.0\.0.*Train a model on that release",
         setup=_then(_copy("sim", "run"), _edit_json("sim/manifest.json", lambda m: m.update(format_version="2.0.0")))),
    Case("finetune_on_another_frame_period",
         ("finetune", "--from", "{d}/run", "--data", "{d}/fast", "--configs", "fsds_ik1", "--out", "{d}/ft"),
         _trained_on(r"frame period: trained on 10 ms \(100 Hz\), this release has 8 ms \(125 Hz\)", "record at"),
         setup=_copy("fast", "run")),
    Case("finetune_on_another_derivative_filter",
         ("finetune", "--from", "{d}/run", "--data", "{d}/zp", "--configs", "fsds_ik2", "--out", "{d}/ft"),
         _trained_on("derivative filter", "convert the logs again"), setup=_copy("zp", "run")),
    Case("train_on_configs_of_two_rates",
         ("train", "--data", "{d}/fast", "--configs", "fsds_ik1,fsds_ik2", *LINEAR, "--out", "{d}/new"),
         r"different periods \(fsds_ik1 8 ms, fsds_ik2 10 ms\).*configs of one rate", setup=_copy("fast")),
    # ---- 7, 9. small runs, splits and configs that are not there
    Case("evaluate_a_split_the_config_lacks",
         ("evaluate", "--model", "{d}/run", "--data", "{d}/sim", "--configs", "fsds_ik2", "--out", "{d}/eval"),
         r"config fsds_ik2 has no 'test' split; it has: train \(a config needs 3 or more episodes",
         setup=_copy("sim", "run")),
    Case("evaluate_a_config_the_release_lacks",
         ("evaluate", "--model", "{d}/run", "--data", "{d}/sim", "--configs", "csds_ik1", "--out", "{d}/eval"),
         r"has no config 'csds_ik1'; it has: fsds_ik1, fsds_ik2", setup=_copy("sim", "run")),
    Case("train_with_no_configs",
         ("train", "--data", "{d}/sim", "--configs", " , ", *LINEAR, "--out", "{d}/new"),
         r"no configs given: name one or more", setup=_copy("sim")),
    Case("train_with_an_unknown_input_set",
         ("train", "--data", "{d}/sim", "--configs", "fsds_ik1", *LINEAR, "--inputs", "torques", "--out", "{d}/new"),
         r"input set 'torques' is not one of paper, no-acceleration, current-only", setup=_copy("sim")),
    Case("train_on_what_is_not_a_release",
         ("train", "--data", "{d}/logs", "--configs", "fsds_ik1", *LINEAR, "--out", "{d}/new"),
         r"logs is not a release: cannot read manifest\.json", setup=_write("logs/readme.txt", "")),
    # ---- broken runs
    Case("evaluate_a_directory_that_is_not_a_run",
         ("evaluate", "--model", "{d}/sim", "--data", "{d}/sim", "--configs", "fsds_ik1", "--out", "{d}/eval"),
         r"sim is not a training run: it has no checkpoint\.json \(make one with `ftcollect train`\)",
         setup=_copy("sim")),
    Case("evaluate_a_run_without_its_weights",
         ("evaluate", "--model", "{d}/run", "--data", "{d}/sim", "--configs", "fsds_ik1", "--out", "{d}/eval"),
         r"run has no model\.pt \(the weights\); copy the whole run directory",
         setup=_then(_copy("sim", "run"), _remove("run/model.pt"))),
    Case("export_a_run_with_damaged_weights",
         ("export", "--model", "{d}/run"),
         r"model\.pt does not load into a linear \(degree 2\) \(.*\): it is damaged.*train the model again",
         setup=_then(_copy("run"), _write("run/model.pt", "not a torch file"))),
    Case("evaluate_a_truncated_checkpoint",
         ("evaluate", "--model", "{d}/run", "--data", "{d}/sim", "--configs", "fsds_ik1", "--out", "{d}/eval"),
         r"checkpoint\.json is damaged \(not valid JSON.*train the model again",
         setup=_then(_copy("sim", "run"), lambda d: (d / "run/checkpoint.json").write_text(
             (d / "run/checkpoint.json").read_text()[:300]))),
    Case("finetune_a_checkpoint_missing_its_model",
         ("finetune", "--from", "{d}/run", "--data", "{d}/sim", "--configs", "fsds_ik2", "--out", "{d}/ft"),
         r"checkpoint\.json is damaged or incomplete \(KeyError: 'model'\); train the model again",
         setup=_then(_copy("sim", "run"), _edit_json("run/checkpoint.json", lambda m: m.pop("model")))),
    Case("export_a_run_from_a_newer_ftcollect",
         ("export", "--model", "{d}/run"), r"checkpoint version 99; this ftcollect reads versions 1, 2\. Upgrade",
         setup=_then(_copy("run"), _edit_json("run/checkpoint.json", lambda m: m.update(checkpoint_version=99)))),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, tmp_path: Path) -> None:
    run_case(case, tmp_path)


# ---- what the same commands do when the input is fine ------------------------------------------
def test_only_the_files_read_are_checked_and_no_verify_reads_a_release_as_it_is(tmp_path):
    _copy("sim")(tmp_path)
    # a damaged test split does not stop training, which does not read it
    _flip(f"sim/{TEST_FILE}")(tmp_path)
    args = ("train", "--data", "{d}/sim", "--configs", "fsds_ik1", *LINEAR)
    run_case(Case("damage_elsewhere", (*args, "--out", "{d}/a"), "closed-form fit", code=0, creates=("a/*",)),
             tmp_path)
    # a checksum the manifest gets wrong: refused, and read with --no-verify
    _edit_json("sim/manifest.json", lambda m: m["files"].update({TRAIN_FILE: "0" * 64}))(tmp_path)
    run_case(Case("verified", (*args, "--out", "{d}/b"), DAMAGED), tmp_path)
    out = run_case(Case("not_verified", (*args, "--no-verify", "--out", "{d}/b"), "closed-form fit", code=0,
                        creates=("b/*",)), tmp_path)
    assert "note:" not in out
    assert json.loads((tmp_path / "b" / "checkpoint.json").read_text())["verified"] is False
    a, b = (json.loads((tmp_path / n / "checkpoint.json").read_text()) for n in "ab")
    assert a["metrics"]["val_mse_normalized"] == b["metrics"]["val_mse_normalized"]   # same bytes read


def test_overwrite_replaces_a_run_whole_once_the_new_one_is_complete(tmp_path):
    _copy("sim", "run")(tmp_path)
    _export("onnx")(tmp_path)
    old = (tmp_path / "run" / "model.pt").read_bytes()
    args = ("train", "--data", "{d}/sim", "--configs", "fsds_ik1", "--model", "linear", "--degree", "1",
            "--device", "cpu", "--out", "{d}/run", "--overwrite")
    run_case(Case("overwrite", args, "closed-form fit", code=0, changes=("run/*",),
                  removes=("run/estimator.onnx", "run/estimator.onnx.json")), tmp_path)
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["checkpoint.json", "curve.png", "model.pt"]
    assert (tmp_path / "run" / "model.pt").read_bytes() != old
    assert json.loads((tmp_path / "run" / "checkpoint.json").read_text())["model"]["degree"] == 1
    # a run that fails leaves the old one as it was, and nothing beside it
    run_case(Case("failed_overwrite", (*args[:4], "fsds_ik9", *args[5:]), "no config 'fsds_ik9'"), tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "sim"]


def test_each_export_has_its_own_sidecar_and_the_estimator_reads_both(tmp_path):
    from ftcollect.estimators import Estimator

    _copy("run")(tmp_path)
    for fmt in ("onnx", "torchscript"):
        run_case(Case(fmt, ("export", "--model", "{d}/run", "--format", fmt), "wrote .*estimator", code=0,
                      creates=("run/estimator.*",)), tmp_path)
    run = tmp_path / "run"
    assert {p.name for p in run.glob("estimator*")} == {"estimator.onnx", "estimator.onnx.json", "estimator.pt",
                                                        "estimator.pt.json"}
    assert json.loads((run / "estimator.pt.json").read_text())["format"] == "torchscript"
    x = np.linspace(-1, 1, 24).astype(np.float32)
    onnx, ts = Estimator(run / "estimator.onnx"), Estimator(run / "estimator.pt")
    np.testing.assert_allclose(onnx.predict(x), ts.predict(x), atol=1e-4)
    # the shared sidecar of earlier versions: read for the format it names, refused for the other
    (run / "estimator.json").write_text((run / "estimator.onnx.json").read_text())
    (run / "estimator.onnx.json").unlink()
    (run / "estimator.pt.json").unlink()
    np.testing.assert_allclose(Estimator(run / "estimator.onnx").predict(x), onnx.predict(x))
    with pytest.raises(EstimatorError, match="estimator.json describes the onnx export, not this one"):
        Estimator(run / "estimator.pt")
    with pytest.raises(EstimatorError, match="does not exist"):
        Estimator(run / "nothing.onnx")


def test_one_episode_trains_on_its_start_and_validates_on_its_end(tmp_path):
    """fsds_ik2 has one episode, all of it in train: the last 10 % is held out, and said."""
    _copy("sim", "run")(tmp_path)
    out = run_case(Case("holdout", ("train", "--data", "{d}/sim", "--configs", "fsds_ik2", *LINEAR, "--out",
                                    "{d}/one"), "closed-form fit", code=0, creates=("one/*",)), tmp_path)
    assert ("note: fsds_ik2 has no validation split: held out the last 10% of each of 1 training episode(s) "
            "in time (200 frames) as validation") in out
    meta = json.loads((tmp_path / "one" / "checkpoint.json").read_text())
    assert meta["frames"] == {"train": 1800, "validation": 200}
    assert meta["validation"]["held_out"] == {"configs": ["fsds_ik2"], "share": 0.1, "episodes": 1, "frames": 200}
    # finetune too, and --base-share says what it mixed in: the base run has one training episode
    out = run_case(Case("finetune", ("finetune", "--from", "{d}/run", "--data", "{d}/sim", "--configs", "fsds_ik2",
                                     "--base-share", "0.2", "--out", "{d}/ft"), "closed-form fit", code=0,
                        creates=("ft/*",)), tmp_path)
    assert "held out the last 10% of each of 1 training episode(s)" in out
    assert ("note: mixed in 400 of the base run's 2,000 training frames (20%, --base-share 0.2): 0 whole "
            "episode(s) and the first part of another of its 1 (fsds_ik1)") in out
    meta = json.loads((tmp_path / "ft" / "checkpoint.json").read_text())
    assert meta["frames"] == {"train": 1800 + 400, "validation": 200}
    assert meta["checkpoint_version"] == 2 and meta["signals"]["effort"].startswith("motor current (A)")


def test_evaluate_shows_its_progress_and_ends_with_a_summary(tmp_path):
    _copy("sim", "run")(tmp_path)
    out = run_case(Case("evaluate", ("evaluate", "--model", "{d}/run", "--data", "{d}/sim", "--configs", "fsds_ik1",
                                     "--out", "{d}/eval"), "Fx", code=0, creates=("eval/*",)), tmp_path)
    assert "evaluate test: 2,000/2,000 frames scored (100 %)" in out
    assert out.rstrip().splitlines()[-1].startswith("1 model(s) on 2,000 frames of ")
    assert {p.name for p in (tmp_path / "eval").iterdir()} == {"rmse.md", "rmse.csv", "estimate_vs_measured.png"}
