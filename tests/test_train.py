"""Release -> trained estimator: it learns the wrench, from training statistics only,
reproducibly, and refuses data it was not trained for."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from click.testing import CliRunner

from ftcollect.cli import main
from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.schemas.frames import WRENCH
from ftcollect.sim.backend import sim_backend
from ftcollect.train.checkpoint import CheckpointError, load_run
from ftcollect.train.data import INPUT_SETS, DataError, load, window_ends
from ftcollect.train.evaluate import evaluate
from ftcollect.train.models import ModelConfig
from ftcollect.train.trainer import TrainConfig, finetune, train


@pytest.fixture(scope="module")
def release(tmp_path_factory) -> Path:
    logs = tmp_path_factory.mktemp("logs")
    collect_fsds(FsdsConfig(ik_class=1, frames=20000, episode_frames=1000, seed=5), logs, sim_backend, workers=2)
    collect_fsds(FsdsConfig(ik_class=2, frames=6000, episode_frames=1000, seed=6), logs, sim_backend, workers=2)
    registry = tmp_path_factory.mktemp("registry")
    result = CliRunner().invoke(main, ["convert", str(logs), "--name", "sim", "--version", "1.0.0",
                                       "--out", str(registry)])
    assert result.exit_code == 0, result.output
    return registry / "sim" / "1.0.0"


@pytest.fixture(scope="module")
def mlp_run(release, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "mlp256"
    result = CliRunner().invoke(main, ["train", "--data", str(release), "--configs", "fsds_ik1",
                                       "--model", "mlp", "--hidden", "256", "--epochs", "30",
                                       "--batch-size", "256", "--seed", "0", "--device", "cpu",
                                       "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "best epoch" in result.output
    return out


def _split(release: Path, config: str, split: str) -> pd.DataFrame:
    return pd.concat([pd.read_parquet(p) for p in sorted((release / "data" / config).glob(f"{split}-*.parquet"))])


def test_mlp_beats_the_mean_predictor_on_every_axis(mlp_run, release):
    run = load_run(mlp_run)
    scores, _, _ = evaluate([run], release, "fsds_ik1", "validation")
    mean, mlp = scores[0].rmse, scores[1].rmse
    ratio = mlp / mean
    assert (ratio[:3] < 0.5).all(), ratio      # forces: at least 2x better than the mean
    assert (ratio[3:5] < 0.8).all(), ratio     # Tx, Ty too
    # Tz of a sphere pushed within 30 deg of its centre is a few hundredths of a Nm, the size
    # of joint 6's current noise (0.057 Nm): learned a little, no more
    assert ratio[5] < 1.0, ratio
    # the baseline really is the training mean, scored in newtons against the F/T column
    val = _split(release, "fsds_ik1", "validation")
    train_mean = _split(release, "fsds_ik1", "train")[list(WRENCH)].mean().to_numpy()
    expected = np.sqrt(((val[list(WRENCH)].to_numpy() - train_mean) ** 2).mean(axis=0))
    np.testing.assert_allclose(mean, expected, rtol=1e-5)
    meta = json.loads((mlp_run / "checkpoint.json").read_text())
    assert meta["dataset"]["name"] == "sim" and meta["dataset"]["version"] == "1.0.0"
    assert meta["inputs"] == list(INPUT_SETS["paper"]) and len(meta["curve"]) >= 1
    assert (mlp_run / "curve.png").stat().st_size > 0


def test_normalization_comes_from_the_training_split_only(mlp_run, release):
    norm = load_run(mlp_run).normalization
    cols = list(INPUT_SETS["paper"])
    train_df = _split(release, "fsds_ik1", "train")
    everything = pd.concat([train_df, _split(release, "fsds_ik1", "validation"), _split(release, "fsds_ik1", "test")])
    np.testing.assert_allclose(norm.x_mean, train_df[cols].mean().to_numpy(), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(norm.x_std, train_df[cols].std(ddof=0).to_numpy(), rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(norm.y_mean, train_df[list(WRENCH)].mean().to_numpy(), rtol=1e-4, atol=1e-6)
    assert not np.allclose(norm.y_mean, everything[list(WRENCH)].mean().to_numpy(), rtol=1e-3)


def test_windows_never_cross_an_episode(release):
    frames = load(release, ("fsds_ik1", "fsds_ik2"), "train")
    episode = pd.concat([_split(release, c, "train") for c in ("fsds_ik1", "fsds_ik2")])["episode"].to_numpy()
    assert len(episode) == len(frames)
    ends = window_ends(frames, 100)
    assert (episode[ends] == episode[ends - 99]).all()
    lengths = pd.Series(episode).groupby(episode, sort=False).size().to_numpy()
    assert len(ends) == int(np.maximum(lengths - 99, 0).sum())
    # x rows are the Parquet rows, in order
    np.testing.assert_array_equal(frames.x[:, 0], pd.concat(
        [_split(release, c, "train") for c in ("fsds_ik1", "fsds_ik2")])["i1"].to_numpy(np.float32))


def test_same_seed_same_weights(release, tmp_path):
    config = TrainConfig(ModelConfig("mlp", 64), epochs=2, batch_size=512, seed=3, device="cpu")
    for name in ("a", "b"):
        train(release, "fsds_ik1", config, tmp_path / name)
    train(release, "fsds_ik1", TrainConfig(ModelConfig("mlp", 64), epochs=2, batch_size=512, seed=4,
                                           device="cpu"), tmp_path / "c")
    a, b, c = (torch.load(tmp_path / n / "model.pt", weights_only=True) for n in "abc")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_a_release_with_another_input_schema_is_refused(mlp_run, release, tmp_path):
    other = tmp_path / "sim" / "2.0.0"
    shutil.copytree(release, other)
    manifest = json.loads((other / "manifest.json").read_text())
    manifest["format_version"] = "2.0.0"
    (other / "manifest.json").write_text(json.dumps(manifest))
    result = CliRunner().invoke(main, ["evaluate", "--model", str(mlp_run), "--data", str(other),
                                       "--configs", "fsds_ik1", "--out", str(tmp_path / "eval")])
    assert result.exit_code == 1
    assert "trained on frame format 1.1.0" in result.output and "Train a model on that release" in result.output
    with pytest.raises(CheckpointError):
        load_run(mlp_run).check_release(other)
    # a compatible release (same format, another version) evaluates
    compatible = tmp_path / "sim" / "1.1.0"
    shutil.copytree(release, compatible)
    result = CliRunner().invoke(main, ["evaluate", "--model", str(mlp_run), "--data", str(compatible),
                                       "--configs", "fsds_ik1", "--out", str(tmp_path / "eval")])
    assert result.exit_code == 0, result.output
    assert "| Model | Fx (N) | Fy (N) | Fz (N) |" in result.output
    assert (tmp_path / "eval" / "rmse.csv").read_text().startswith("model,rmse_fx")
    assert (tmp_path / "eval" / "estimate_vs_measured.png").stat().st_size > 0
    with pytest.raises(DataError, match="no config 'csds_ik1'"):
        load(release, ("csds_ik1",), "train")


def test_finetuning_on_another_class_beats_the_base_model_there(mlp_run, release, tmp_path):
    base = load_run(mlp_run)
    config = TrainConfig(base.config, epochs=30, batch_size=256, lr=1e-3, seed=0, device="cpu")
    said: list[str] = []
    result = finetune(base, release, "fsds_ik2", config, tmp_path / "ft", base_share=0.2, notify=said.append)
    tuned = load_run(result.run_dir)
    # 20 % of the base run's training frames, said and recorded
    mixed = tuned.meta["finetuned_from"]["mixed_in"]
    assert mixed["frames"] == round(0.2 * mixed["of_frames"]) and mixed["of_frames"] == base.meta["frames"]["train"]
    assert said == [f"mixed in {mixed['frames']:,} of the base run's {mixed['of_frames']:,} training frames (20%, "
                    f"--base-share 0.2): {mixed['episodes'] - mixed['last_cut']} whole episode(s)"
                    + (" and the first part of another" if mixed["last_cut"] else "")
                    + f" of its {mixed['of_episodes']} (fsds_ik1)"]
    assert tuned.meta["finetuned_from"]["run"] == str(mlp_run)
    assert tuned.meta["frames"]["train"] > len(load(release, ("fsds_ik2",), "train"))  # base data mixed in
    np.testing.assert_allclose(tuned.normalization.x_mean, base.normalization.x_mean)
    scores, _, _ = evaluate([base, tuned], release, "fsds_ik2", "validation")
    assert (scores[2].rmse[:3] < scores[1].rmse[:3]).all(), [s.rmse for s in scores]


@pytest.mark.parametrize("window", [1, 5])
def test_wrench_augmentation_moves_the_currents_as_the_kinematics_carry_the_wrench(release, window):
    """Each sample's target moves by a random wrench w and its currents by -Jᵀ w / k_t at its
    own posture (over a window: the same w at each frame's posture), nothing else moves."""
    import pinocchio as pin
    from ftcollect.robots import RobotModel, SceneConfig
    from ftcollect.train.data import Normalization
    from ftcollect.train.gain import Augmentation
    from ftcollect.train.trainer import Tensors

    inputs = INPUT_SETS["paper"]
    frames = load(release, ("fsds_ik1",), "validation", inputs)
    norm = Normalization.of(frames)
    data = Tensors(frames, norm, window, torch.device("cpu"), Augmentation.of(release, inputs, 1.0))
    ends = data.ends[:400]
    x0, y0 = data.batch(ends)
    x1, y1 = data.augmented(ends, torch.Generator().manual_seed(0))
    w = (y1 - y0).double().numpy() * norm.y_std                  # the raw wrench superposed
    assert np.allclose(np.std(w / norm.y_std, axis=0), 1.0, atol=0.15)   # as large as the data's own
    ci = [inputs.index(f"i{j}") for j in range(1, 7)]
    qi = [inputs.index(f"q{j}") for j in range(1, 7)]
    other = [k for k in range(len(inputs)) if k not in ci]
    dx = (x1 - x0).double().numpy() * norm.x_std
    assert np.abs(dx[..., other]).max() == 0.0
    model = RobotModel.load(SceneConfig(tool="sphere50"))
    fid = model.pin.getFrameId("ft_frame")
    kt = model.params.drive.torque_constant
    idx = ends.numpy() if window == 1 else ends.numpy()[:, None] + np.arange(-(window - 1), 1)
    for k in range(0, len(ends), 37):
        for f in np.atleast_1d(idx[k]):
            jac = pin.computeFrameJacobian(model.pin, model.pin.createData(), frames.x[f, qi].astype(float), fid,
                                           pin.LOCAL)
            di = dx[k, ci] if window == 1 else dx[k, list(np.atleast_1d(idx[k])).index(f), ci]
            np.testing.assert_allclose(di, -jac.T @ w[k] / kt, rtol=1e-3, atol=2e-5)


def test_training_with_wrench_augmentation_is_recorded_and_refused_for_the_linear_model(mlp_run, release, tmp_path):
    r = CliRunner().invoke(main, ["finetune", "--from", str(mlp_run), "--data", str(release), "--configs", "fsds_ik2",
                                  "--epochs", "2", "--batch-size", "256", "--device", "cpu", "--augment-wrench", "0.5",
                                  "--out", str(tmp_path / "aug")])
    assert r.exit_code == 0, r.output
    assert load_run(tmp_path / "aug").meta["train"]["augment_wrench"] == 0.5
    r = CliRunner().invoke(main, ["train", "--data", str(release), "--configs", "fsds_ik1", "--model", "linear",
                                  "--augment-wrench", "1", "--out", str(tmp_path / "lin")])
    assert r.exit_code == 1 and "closed form" in r.output and "Traceback" not in r.output


def test_the_linear_baseline_fits_in_closed_form_and_beats_the_mean(mlp_run, release, tmp_path):
    out = tmp_path / "linear"
    result = CliRunner().invoke(main, ["train", "--data", str(release), "--configs", "fsds_ik1",
                                       "--model", "linear", "--device", "cpu", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "closed-form fit" in result.output
    linear, mlp = load_run(out), load_run(mlp_run)
    scores, _, _ = evaluate([linear, mlp], release, "fsds_ik1", "validation")
    ratio = scores[1].rmse / scores[0].rmse
    assert (ratio[:3] < 1 / 3).all(), ratio     # forces: 3x better than the mean
    assert (ratio[3:5] < 0.5).all(), ratio
    sweep = linear.meta["metrics"]["ridge"]
    assert len(sweep["chosen"]) == 6 and set(sweep["chosen"]) <= set(sweep["lambda"])
    # the fit is the ridge solution: refitting with the chosen strength of each axis by
    # numpy's least squares on the same features gives the same predictions
    frames = load(release, ("fsds_ik1",), "train")
    norm = linear.normalization
    with torch.no_grad():
        phi = linear.estimator.net.features(torch.from_numpy(((frames.x - norm.x_mean) / norm.x_std)
                                                              .astype(np.float32))).double().numpy()
    y = (frames.y - norm.y_mean) / norm.y_std
    phi_c, y_c = phi - phi.mean(0), y - y.mean(0)
    weight = linear.estimator.net.linear.weight.detach().double().numpy()
    for axis in (0, 2, 4):
        lam = sweep["chosen"][axis]
        aug = np.vstack([phi_c, np.sqrt(lam) * np.eye(phi.shape[1])])
        target = np.concatenate([y_c[:, axis], np.zeros(phi.shape[1])])
        w, *_ = np.linalg.lstsq(aug, target, rcond=None)
        np.testing.assert_allclose(phi_c @ weight[axis], phi_c @ w, rtol=0, atol=1e-3)  # normalized units


def test_finetuning_the_linear_baseline_moves_it_from_the_base_weights(release, tmp_path):
    base_result = train(release, "fsds_ik1", TrainConfig(ModelConfig.of("linear"), device="cpu"), tmp_path / "base")
    base = load_run(base_result.run_dir)
    tuned = load_run(finetune(base, release, "fsds_ik2", TrainConfig(base.config, device="cpu"),
                              tmp_path / "ft", base_share=0.2, notify=lambda text: None).run_dir)
    scores, _, _ = evaluate([base, tuned], release, "fsds_ik2", "validation")
    assert (scores[2].rmse[:3] < scores[1].rmse[:3]).all(), [s.rmse for s in scores]
    assert tuned.meta["finetuned_from"]["run"] == str(base.path)


@pytest.mark.parametrize("kind", ["mlp", "lstm", "cnn", "linear"])
def test_exports_reproduce_the_in_process_model(kind, release, tmp_path):
    from ftcollect.estimators import Estimator
    from ftcollect.train.export import export

    model = ModelConfig.of(kind, 32 if kind != "cnn" else 64, 20 if kind in ("lstm", "cnn") else None)
    train(release, "fsds_ik1", TrainConfig(model, epochs=1, batch_size=512, device="cpu"), tmp_path / kind)
    run = load_run(tmp_path / kind)
    frames = load(release, ("fsds_ik1",), "test")
    x = frames.x[:60]
    with torch.no_grad():
        if kind in ("mlp", "linear"):
            ref = run.estimator(torch.from_numpy(x)).numpy()
        elif kind == "lstm":   # the whole sequence at once vs the export's carried state, frame by frame
            net, est = run.estimator.net, run.estimator
            seq, _ = net.lstm(net.fc_in((torch.from_numpy(x) - est.x_mean) / est.x_std)[None])
            ref = (net.fc_out(seq[0]) * est.y_std + est.y_mean).numpy()
        else:                  # the last full window
            ref = run.estimator(torch.from_numpy(x[None, -model.window:])).numpy()
    for fmt in ("torchscript", "onnx"):
        estimator = Estimator(export(run, fmt, tmp_path / f"{kind}_{fmt}" / "estimator"
                                     f"{'.pt' if fmt == 'torchscript' else '.onnx'}"))
        out = np.array([estimator.predict(row) for row in x])
        if kind == "cnn":
            out = out[-1:]
        np.testing.assert_allclose(out, ref, atol=1e-5 * max(1.0, float(np.abs(ref).max())), rtol=0)


def test_online_estimator_derives_the_training_inputs_from_raw_states(mlp_run, release, tmp_path):
    """Raw q and currents, one tick at a time, give the model the q̇, q̈ the release holds."""
    from ftcollect.estimators import Estimator
    from ftcollect.train.export import export

    path = export(load_run(mlp_run), "onnx", tmp_path / "estimator.onnx")
    estimator = Estimator(path, threads=1)
    episode = _split(release, "fsds_ik1", "test")
    episode = episode[episode["episode"] == episode["episode"].iloc[0]].iloc[:400]
    q = episode[[f"q{j}" for j in range(1, 7)]].to_numpy()
    current = episode[[f"i{j}" for j in range(1, 7)]].to_numpy()
    online = np.array([estimator.features(qk, ik) for qk, ik in zip(q, current)])
    np.testing.assert_allclose(online, episode[list(INPUT_SETS["paper"])].to_numpy(np.float32),
                               rtol=1e-4, atol=1e-3)
    estimator.reset()
    wrench = np.array([estimator.step(qk, ik) for qk, ik in zip(q, current)])
    with torch.no_grad():
        ref = load_run(mlp_run).estimator(torch.from_numpy(
            episode[list(INPUT_SETS["paper"])].to_numpy(np.float32).copy())).numpy()
    assert np.abs(wrench - ref).max() < 0.05   # N / Nm: float32 rounding of derived inputs only


def test_sequence_models_train_from_the_cli_on_a_share_of_the_windows(release, tmp_path):
    result = CliRunner().invoke(main, ["train", "--data", str(release), "--configs", "fsds_ik2", "--model", "lstm",
                                       "--hidden", "16", "--window", "30", "--epochs", "2", "--batch-size", "128",
                                       "--device", "cpu", "--out", str(tmp_path / "lstm")])
    assert result.exit_code == 0, result.output
    meta = json.loads((tmp_path / "lstm" / "checkpoint.json").read_text())
    assert meta["train"]["stride"] == 10 and meta["model"] == {"kind": "lstm", "hidden": 16, "window": 30, "degree": 2}
    result = CliRunner().invoke(main, ["train", "--data", str(release), "--configs", "fsds_ik1", "--model", "mlp",
                                       "--window", "5", "--out", str(tmp_path / "bad")])
    assert result.exit_code == 2 and "window must be 1" in result.output


def test_an_lstm_is_also_scored_as_it_runs_online_with_its_state_carried(release, tmp_path):
    model = ModelConfig.of("lstm", 16, 20)
    train(release, "fsds_ik2", TrainConfig(model, epochs=1, batch_size=256, device="cpu", stride=5), tmp_path / "l")
    run = load_run(tmp_path / "l")
    scores, estimates, frames = evaluate([run], release, "fsds_ik2", "validation")
    label = run.label
    assert [s.label for s in scores] == ["mean of training split", label, f"{label}, state carried"]
    assert scores[1].frames == scores[2].frames
    # the carried estimate is the exported step, frame by frame from each episode's start
    idx, carried = estimates[f"{label}, state carried"]
    net, est = run.estimator.net, run.estimator
    a, b = int(frames.starts[0]), int(frames.starts[1])
    h = c = torch.zeros(2, 1, 16)
    stepped = []
    with torch.no_grad():
        for row in torch.from_numpy(frames.x[a:b]):
            y, h, c = net.step(((row - est.x_mean) / est.x_std)[None], h, c)
            stepped.append((y[0] * est.y_std + est.y_mean).numpy())
    first = idx < b
    np.testing.assert_allclose(carried[first], np.array(stepped)[idx[first] - a], atol=1e-4)
    assert not np.allclose(carried[first], estimates[label][1][first], atol=1e-4)   # windows reset state


def test_a_trained_estimator_drives_the_force_controller_without_the_sensor(mlp_run, tmp_path):
    """Sensorless admittance: the same controller, its wrench from the exported estimator."""
    from ftcollect.control.admittance import AdmittanceGains, ForceController
    from ftcollect.estimators import Estimator, EstimatorWrenchSource
    from ftcollect.planners import get_class, load_ik_classes
    from ftcollect.robots.model import RobotModel
    from ftcollect.sim import GuidingHand, SimRobot
    from ftcollect.train.export import export

    estimator = Estimator(export(load_run(mlp_run), "onnx", tmp_path / "estimator.onnx"), threads=1)
    c = get_class(load_ik_classes(None), 1)
    model = RobotModel.load(c.scene("sphere50"))
    hand = GuidingHand()
    gains = AdmittanceGains(damping=(500.0,) * 3 + (5.0,) * 3)
    with SimRobot(model, start=np.asarray(c.nominal), hand=hand, seed=3) as robot:
        fc = ForceController(model, EstimatorWrenchSource(estimator), gains, robot.control_period,
                             selection=(True, True, True, False, False, False), task_rotation=np.eye(3))
        for _ in range(100):                         # hands off: let the derivative filters settle
            robot.step()
            estimator.step(robot.read_state().position, robot.read_state().current)
        s = robot.read_state()
        fc.reset(s.position)
        nominal = fc.ik.pose(s.position)
        push = np.array([0.0, 12.0, 0.0])
        hand.set(push)
        applied = []
        for _ in range(150):
            q, qd = fc.command(robot.read_state(), nominal, np.zeros(6))
            robot.send_setpoint(q, qd)
            robot.step()
            applied.append(fc.wrench[:3].copy())
        moved = fc.ik.pose(robot.read_state().position)[1] - nominal[1]
    # no F/T in the loop: the estimate of the push (what the tool applies is minus it) points
    # its way and has its size, within what a small MLP on 3 minutes of fsds gets right
    # (within 41 degrees: measured cos 0.84-0.92 over training seeds 0-2, 0.67-0.80 of the
    # size; on currents sampled at the period's last physics step, which carry little of
    # M(q) q̈, the same network reached 0.93-0.98: the whole inertial torque in the current,
    # as a drive reports it, is more for a small network to learn) ...
    estimate = -np.mean(applied[50:], axis=0)
    cos = estimate @ push / (np.linalg.norm(estimate) * np.linalg.norm(push))
    assert cos > 0.75 and 0.5 < np.linalg.norm(estimate) / np.linalg.norm(push) < 1.5, estimate
    # ... and the tool gave way along it
    assert moved[1] > 0.01 and np.hypot(moved[0], moved[2]) < 0.5 * moved[1], moved
