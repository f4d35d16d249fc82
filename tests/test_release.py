"""Logs -> release -> read back: every frame accounted for, values as logged, stable splits."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from ftcollect.cli import main
from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.logfile import read_log
from ftcollect.datasets.release import ReleaseError, assign_splits, convert
from ftcollect.datasets.signals import DerivativeFilter, Differentiator, LowPass
from ftcollect.robots import RobotModel, SceneConfig
from ftcollect.schemas.frames import CURRENT, QD, QDD, Q, Q_CMD, TRUE_WRENCH, WRENCH
from ftcollect.sim.backend import sim_backend


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("logs")
    collect_fsds(FsdsConfig(ik_class=1, frames=2500, episode_frames=500, seed=2), out, sim_backend, workers=1)
    collect_fsds(FsdsConfig(ik_class=2, frames=1200, episode_frames=400, seed=3), out, sim_backend, workers=1)
    return out


@pytest.fixture(scope="module")
def release(logs, tmp_path_factory) -> Path:
    registry = tmp_path_factory.mktemp("registry")
    result = CliRunner().invoke(main, ["convert", str(logs), "--name", "sim", "--version", "1.0.0",
                                       "--out", str(registry)])
    assert result.exit_code == 0, result.output
    assert "fsds_ik1: train" in result.output
    return registry / "sim" / "1.0.0"


def _frames(release: Path, config: str) -> pd.DataFrame:
    return pd.concat([pd.read_parquet(p) for p in sorted((release / "data" / config).glob("*.parquet"))])


def test_every_frame_is_accounted_for_with_its_logged_values(logs, release):
    manifest = json.loads((release / "manifest.json").read_text())
    model = RobotModel.load(SceneConfig(tool="sphere50"))
    for log_path in sorted(logs.glob("*.mcap")):
        log = read_log(log_path)
        config = f"fsds_ik{log.metadata['ik_class']}"
        df = _frames(release, config)
        ep = df[df.episode == log_path.name.removesuffix(".mcap")].sort_values("frame")
        js = log.topics["/joint_states"].values
        assert len(ep) == len(js)                                    # no frame lost or added
        np.testing.assert_array_equal(ep[list(Q)].to_numpy(), js[:, :6])
        np.testing.assert_array_equal(ep[list(CURRENT)].to_numpy(), js[:, 6:])
        np.testing.assert_array_equal(ep[list(TRUE_WRENCH)].to_numpy(), log.topics["/sim/external_wrench"].values)
        # the setpoint of each frame's period, as sent
        np.testing.assert_array_equal(ep[list(Q_CMD)].to_numpy(), log.topics["/joint_command"].values[:, :6])
        qd, qdd = Differentiator(0.01, 6, DerivativeFilter()).batch(js[:, :6])
        np.testing.assert_allclose(ep[list(QD)].to_numpy(), qd, atol=1e-12)
        np.testing.assert_allclose(ep[list(QDD)].to_numpy(), qdd, atol=1e-9)
        # F/T: the raw reading minus the tool's weight in the sensor frame (Pinocchio FK) and
        # minus the bias measured on the episode's still segment
        raw = log.topics["/ft_sensor/wrench"].values
        bias = np.array(next(s["ft_bias"] for s in manifest["sources"] if s["file"] == log_path.name))
        for k in (0, len(ep) // 2, len(ep) - 1):
            rot = model.sensor_rotation(js[k, :6])
            np.testing.assert_allclose(ep[list(WRENCH)].to_numpy()[k],
                                       raw[k] - model.tool.gravity_wrench(rot) - bias, atol=1e-9)
        # tared, the reading agrees with the simulator's truth to the noise (the bias is up to 2 N)
        err = ep[list(WRENCH)].to_numpy() - ep[list(TRUE_WRENCH)].to_numpy()
        assert np.abs(err[:, :3].mean(axis=0)).max() < 0.1 and np.abs(bias[:3]).max() > 0.1
        np.testing.assert_allclose(np.diff(ep.time.to_numpy()), 0.01, atol=1e-9)
    total = sum(n for splits in manifest["frames"].values() for n in splits.values())
    assert total == 2500 + 1200
    assert {s["file"] for s in manifest["sources"]} == {p.name for p in logs.glob("*.mcap")}
    assert all(len(s["sha256"]) == 64 for s in manifest["sources"])


def test_fast_and_per_message_decoding_give_identical_arrays(logs):
    path = sorted(logs.glob("*.mcap"))[0]
    fast, slow = read_log(path, fast=True), read_log(path, fast=False)
    assert fast.topics.keys() == slow.topics.keys()
    for topic in fast.topics:
        assert fast.topics[topic].fast and not slow.topics[topic].fast
        np.testing.assert_array_equal(fast.topics[topic].values, slow.topics[topic].values)
        np.testing.assert_array_equal(fast.topics[topic].time, slow.topics[topic].time)
    assert fast.joint_names == slow.joint_names == tuple(f"joint{i}" for i in range(1, 7))


def test_splits_hold_whole_episodes_and_convert_is_byte_reproducible(logs, release, tmp_path):
    manifest = json.loads((release / "manifest.json").read_text())
    for config, splits in manifest["splits"].items():
        members = [e for s in splits.values() for e in s]
        assert len(members) == len(set(members))                     # no episode in two splits
        assert all(splits[s] for s in ("train", "validation", "test"))
        for split, eps in splits.items():
            df = pd.read_parquet(release / "data" / config / f"{split}-00000-of-00001.parquet")
            assert set(df.episode.unique()) == set(eps)
    again = convert([logs], "sim", "1.0.1", tmp_path)
    for p in sorted(release.glob("data/*/*.parquet")):
        assert p.read_bytes() == (again.path / p.relative_to(release)).read_bytes()
    with pytest.raises(ReleaseError, match="exists; a published version never changes"):
        convert([logs], "sim", "1.0.1", tmp_path)
    assert not list(tmp_path.glob("sim/.*tmp*"))                     # no half release left


def test_hugging_face_datasets_loads_the_three_splits(release, tmp_path, monkeypatch):
    monkeypatch.setenv("HF_DATASETS_CACHE", str(tmp_path / "hf"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    datasets = pytest.importorskip("datasets")
    ds = datasets.load_dataset(str(release), "fsds_ik2")
    assert set(ds) == {"train", "validation", "test"}
    assert sum(len(ds[s]) for s in ds) == 1200
    assert ds["train"].features["q1"].dtype == "float64"


def test_coverage_plots_lie_beside_the_release(release):
    plots = sorted(p.name for p in (release / "plots").glob("*.png"))
    assert plots == ["fsds_ik1_velocity.png", "fsds_ik2_velocity.png", "tool_positions.png"]
    manifest = json.loads((release / "manifest.json").read_text())
    assert "plots/tool_positions.png" in manifest["files"]
    assert all((release / "plots" / p).stat().st_size > 10_000 for p in plots)


def test_split_assignment_is_deterministic_and_complete():
    ids = [f"ep{k}" for k in range(10)]
    a = assign_splits(ids, (0.8, 0.1, 0.1))
    assert a == assign_splits(list(reversed(ids)), (0.8, 0.1, 0.1))
    assert sorted(a.values()).count("train") == 8
    assert set(assign_splits(ids[:3], (0.8, 0.1, 0.1)).values()) == {"train", "validation", "test"}
    with pytest.raises(ReleaseError, match="three fractions"):
        assign_splits(ids, (0.5, 0.5, 0.5))


def test_differentiator_online_equals_offline():
    t = np.arange(800) * 0.01
    q = np.column_stack([np.sin(0.7 * t * k) for k in range(1, 7)])
    d = Differentiator(0.01, 6)
    v, a = d.batch(q)
    online = Differentiator(0.01, 6)
    steps = [online.step(row) for row in q]
    np.testing.assert_array_equal(np.array([s[0] for s in steps]), v)
    np.testing.assert_array_equal(np.array([s[1] for s in steps]), a)
    # a causal 10 Hz filter tracks a 0.7 rad/s sine's derivative with a small lag
    np.testing.assert_allclose(v[300:, 0], 0.7 * np.cos(0.7 * t[300:]), atol=0.05)


def test_the_low_pass_is_the_derivative_filters_butterworth_one_sample_at_a_time():
    from scipy.signal import butter, sosfilt

    x = np.random.default_rng(0).normal(size=(500, 6))
    lp = LowPass(0.01, 6, DerivativeFilter(cutoff=10.0, order=3))
    online = np.array([lp.step(row) for row in x])
    np.testing.assert_allclose(online, sosfilt(butter(3, 10.0, fs=100.0, output="sos"), x, axis=0), atol=1e-12)
    t = np.arange(1000) * 0.01
    for hz, gain in ((0.5, 1.0), (45.0, 0.0)):         # passes the slow, stops a 45 Hz swing
        lp = LowPass(0.01, 1)
        y = np.array([lp.step(np.array([np.sin(2 * np.pi * hz * tk)])) for tk in t])[500:, 0]
        assert abs(np.abs(y).max() - gain) < 0.02, (hz, np.abs(y).max())


def test_a_log_cut_short_is_salvaged_with_a_warning_and_counted_in_frames(tmp_path):
    collect_fsds(FsdsConfig(ik_class=1, frames=3000, episode_frames=3000, seed=9), tmp_path / "long", sim_backend)
    source = next((tmp_path / "long").glob("*.mcap"))
    data = source.read_bytes()
    cut = tmp_path / "in" / (source.name + ".active")
    cut.parent.mkdir()
    cut.write_bytes(data[: len(data) // 2])
    said: list[str] = []
    r = convert([cut.parent], "x", "1.0.0", tmp_path / "reg", warn=said.append)
    assert re.match(rf"{re.escape(str(cut))} was cut short: converted the [\d,]+ frames .* lost about [\d,]+ frames",
                    said[0])
    assert len(said) == 2 and "fsds_ik1 has 1 episode" in said[1]            # one log: one episode
    assert sorted(p.name for p in cut.parent.iterdir()) == [cut.name]      # nothing written beside it
    manifest = json.loads((r.path / "manifest.json").read_text())
    salvaged = manifest["sources"][0]["salvaged"]
    frames = sum(n for s in manifest["frames"].values() for n in s.values())
    logged = len(read_log(source).topics["/joint_states"].time)
    assert salvaged["frames_kept"] == frames and 0 < frames < logged
    assert salvaged["frames_planned"] == logged == 3000 and salvaged["frames_lost_at_most"] == logged - frames
    # the cut chunk's header survived: its frames are estimated from its time span, and
    # they are among the frames that were really lost
    assert 0 < salvaged["frames_lost"] <= logged - frames
    assert r.salvaged[cut.name]["frames_kept"] == frames


def test_unsorted_duplicated_and_nan_samples_are_repaired_or_dropped_and_counted(tmp_path, logs):
    from ftcollect.logfile import LogWriter

    names = tuple(f"joint{i}" for i in range(1, 7))
    path = tmp_path / "messy.mcap"
    stamps = [k * 10_000_000 for k in range(300)]
    stamps[50], stamps[51] = stamps[51], stamps[50]       # out of order
    stamps[100] = stamps[99]                               # duplicated
    meta = json.loads(json.dumps({"recipe": "fsds", "ik_class": 1, "control_period": 0.01, "robot": "vs060",
                                  "tool": {"name": "sphere50", "mass": 0.08, "com": [0, 0, 0.05], "tip": [0, 0, 0.065]}}))
    with LogWriter(path, meta, names, with_truth=False) as w:
        for k, t in enumerate(stamps):
            q = np.full(6, 0.001 * k) + np.array([0, 0, 1.5, 0, 1.5, 0])
            wrench = np.full(6, np.nan) if k == 200 else np.zeros(6)
            w.write_values(t, q, np.zeros(6), wrench, q, np.zeros(6), None)
    said: list[str] = []
    r = convert([path], "messy", "1.0.0", tmp_path / "reg", warn=said.append)
    manifest = json.loads((r.path / "manifest.json").read_text())
    d = manifest["dropped"]
    assert d["joint_states: duplicated stamp"] == 1
    assert d["ft_sensor/wrench: non-finite sample"] == 1
    assert manifest["repaired"]["joint_states: out-of-order stamps sorted"] == 1
    assert sum(n for s in manifest["frames"].values() for n in s.values()) == 299
    # one episode: validation and test get none, and convert says how to get more
    assert len(said) == 1 and "fsds_ik1 has 1 episode" in said[0] and "--episode 1s" in said[0]
    assert manifest["warnings"] == said


def test_bad_inputs_say_what_to_do(tmp_path, logs):
    tiny = tmp_path / "tiny.mcap.active"
    tiny.write_bytes(sorted(logs.glob("*.mcap"))[0].read_bytes()[:5000])    # before any chunk ended
    said: list[str] = []
    with pytest.raises(ReleaseError, match="no episode to convert.*cut before its first chunk"):
        convert([tiny], "x", "1.0.0", tmp_path / "reg0", warn=said.append)
    assert len(said) == 1 and "it holds no frame, so it is left out" in said[0]
    with pytest.raises(ReleaseError, match="semantic"):
        convert([logs], "x", "1.0", tmp_path / "reg")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReleaseError, match="no logs in"):
        convert([tmp_path / "empty"], "x", "1.0.0", tmp_path / "reg2")


def test_stats_match_the_parquet_columns(release):
    stats = json.loads((release / "stats.json").read_text())
    df = pd.read_parquet(release / "data" / "fsds_ik1" / "train-00000-of-00001.parquet")
    for column in ("q2", "qd3", "i4", "fz", "true_tx"):
        s = stats["fsds_ik1"]["train"][column]
        assert s["count"] == len(df)
        np.testing.assert_allclose([s["mean"], s["std"], s["min"], s["max"]],
                                   [df[column].mean(), df[column].std(ddof=0), df[column].min(), df[column].max()],
                                   rtol=1e-9, atol=1e-12)


def test_verify_list_and_publish(release, tmp_path):
    import shutil

    assert "intact" in CliRunner().invoke(main, ["datasets", "verify", str(release)]).output
    out = CliRunner().invoke(main, ["publish", str(release), "--to", str(tmp_path / "public")])
    assert out.exit_code == 0, out.output
    listing = CliRunner().invoke(main, ["datasets", "list", str(tmp_path / "public")]).output
    assert "sim 1.0.0" in listing and "fsds_ik1 (2500 frames)" in listing
    again = CliRunner().invoke(main, ["publish", str(release), "--to", str(tmp_path / "public")])
    assert again.exit_code != 0 and "never changes" in again.output
    broken = tmp_path / "broken"
    shutil.copytree(release, broken)
    victim = next(broken.glob("data/fsds_ik2/*.parquet"))
    victim.write_bytes(victim.read_bytes()[:-10] + b"0123456789")
    (broken / "extra.txt").write_text("x")
    result = CliRunner().invoke(main, ["datasets", "verify", str(broken)])
    assert result.exit_code != 0
    assert "checksum differs" in result.output and "extra.txt: not in the manifest" in result.output
    refused = CliRunner().invoke(main, ["publish", str(broken), "--to", str(tmp_path / "public2")])
    assert refused.exit_code != 0 and "does not verify" in refused.output
    assert not (tmp_path / "public2").exists()



def test_a_release_of_frame_format_1_0_still_verifies_and_a_wrong_schema_does_not(release, tmp_path):
    import hashlib
    import shutil

    import pyarrow.parquet as pq

    old = tmp_path / "old"
    shutil.copytree(release, old)
    manifest = json.loads((old / "manifest.json").read_text())
    for f in sorted(old.glob("data/*/*.parquet")):               # as 1.0.0 wrote them: no q_cmd columns
        pq.write_table(pq.read_table(f).drop_columns(list(Q_CMD)), f)
        manifest["files"][str(f.relative_to(old))] = hashlib.sha256(f.read_bytes()).hexdigest()
    manifest["format_version"] = "1.0.0"
    (old / "manifest.json").write_text(json.dumps(manifest))
    assert "intact" in CliRunner().invoke(main, ["datasets", "verify", str(old)]).output
    manifest["format_version"] = "1.1.0"                         # files of 1.0.0 under 1.1.0's name
    (old / "manifest.json").write_text(json.dumps(manifest))
    result = CliRunner().invoke(main, ["datasets", "verify", str(old)])
    assert result.exit_code != 0 and "schema differs from frame format 1.1.0" in result.output

def test_publishing_to_the_hub_fails_clearly_without_it(release, monkeypatch):
    from ftcollect.datasets.registry import publish

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")           # no Hub from here: the error must say so
    with pytest.raises(ReleaseError, match="hf://ORG/NAME"):
        publish(release, "hf://just-a-name")
    with pytest.raises(ReleaseError, match="publishing to hf://someone/sim failed"):
        publish(release, "hf://someone/sim")
