"""A release as a LeRobotDataset v3.0: every documented key of the format, with its type,
read back with pyarrow, pandas and the `datasets` library, values equal to the release's."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import datasets
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from ftcollect.cli import main
from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.datasets.lerobot import STATS, export_lerobot, task_text
from ftcollect.datasets.release import convert
from ftcollect.errors import ReleaseError
from ftcollect.schemas.frames import CURRENT, Q, Q_CMD, QD, TRUE_WRENCH, WRENCH
from ftcollect.sim.backend import sim_backend

FEATURES = {"observation.state": Q, "observation.velocity": QD, "observation.effort": CURRENT,
            "observation.wrench": WRENCH, "action": Q_CMD, "sim.external_wrench": TRUE_WRENCH}
DEFAULTS = {"timestamp": "float32", "frame_index": "int64", "episode_index": "int64", "index": "int64",
            "task_index": "int64"}


@pytest.fixture(scope="module")
def release(tmp_path_factory) -> Path:
    logs = tmp_path_factory.mktemp("logs")
    collect_fsds(FsdsConfig(ik_class=1, frames=1500, episode_frames=300, seed=11), logs, sim_backend, workers=1)
    collect_fsds(FsdsConfig(ik_class=2, frames=900, episode_frames=300, seed=12), logs, sim_backend, workers=1)
    registry = tmp_path_factory.mktemp("registry")
    return convert([logs], "lr", "1.0.0", registry, warn=lambda m: None).path


@pytest.fixture(scope="module")
def exported(release, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("lerobot") / "ds"
    result = CliRunner().invoke(main, ["export-release", str(release), "--format", "lerobot", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "LeRobotDataset v3.0" in result.output and "action" in result.output
    return out


def _release_frames(release: Path) -> pd.DataFrame:
    parts = []
    for f in sorted((release / "data").glob("*/*.parquet")):
        df = pd.read_parquet(f)
        df["config"] = f.parent.name
        df["split"] = f.name.split("-")[0]
        parts.append(df)
    return pd.concat(parts, ignore_index=True)


def test_info_json_has_every_key_of_the_format_with_its_type(exported, release):
    info = json.loads((exported / "meta" / "info.json").read_text())
    manifest = json.loads((release / "manifest.json").read_text())
    types = {"codebase_version": str, "robot_type": (str, type(None)), "total_episodes": int, "total_frames": int,
             "total_tasks": int, "chunks_size": int, "data_files_size_in_mb": (int, float),
             "video_files_size_in_mb": (int, float), "fps": int, "splits": dict, "data_path": str,
             "video_path": (str, type(None)), "features": dict}
    for key, kind in types.items():
        assert isinstance(info[key], kind), key
    assert info["codebase_version"] == "v3.0" and info["fps"] == 100 and info["robot_type"] == "vs060"
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    frames = sum(n for splits in manifest["frames"].values() for n in splits.values())
    assert info["total_frames"] == frames == 2400
    assert info["total_episodes"] == len(manifest["sources"]) == 8 and info["total_tasks"] == 2
    # the splits are consecutive episode ranges covering them all, in train, validation, test order
    spans = [tuple(int(x) for x in info["splits"][s].split(":")) for s in ("train", "validation", "test")
             if s in info["splits"]]
    assert spans[0][0] == 0 and spans[-1][1] == 8 and all(a[1] == b[0] for a, b in zip(spans, spans[1:]))
    for name, columns in FEATURES.items():
        f = info["features"][name]
        assert f == {"dtype": "float32", "shape": [6], "names": list(columns)}, name
    for name, dtype in DEFAULTS.items():
        assert info["features"][name] == {"dtype": dtype, "shape": [1], "names": None}
    assert info["ftcollect"]["units"]["observation.effort"] == "A"
    assert info["ftcollect"]["manifest_sha256"] == hashlib.sha256((release / "manifest.json").read_bytes()).hexdigest()


def test_data_read_with_pyarrow_equals_the_release(exported, release):
    info = json.loads((exported / "meta" / "info.json").read_text())
    files = sorted((exported / "data").glob("chunk-*/file-*.parquet"))
    assert [f.relative_to(exported).as_posix() for f in files] == ["data/chunk-000/file-000.parquet"]
    table = pq.read_table(files[0])
    assert table.column_names == list(info["features"])
    for name in FEATURES:
        assert table.schema.field(name).type == pa.list_(pa.float32(), 6)
    assert table.schema.field("timestamp").type == pa.float32()
    for name in list(DEFAULTS)[1:]:
        assert table.schema.field(name).type == pa.int64()
    assert json.loads(table.schema.metadata[b"huggingface"])["info"]["features"]["action"] == \
        {"feature": {"dtype": "float32", "_type": "Value"}, "length": 6, "_type": "List"}
    np.testing.assert_array_equal(table.column("index").to_numpy(), np.arange(table.num_rows))
    episodes = pq.read_table(exported / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pandas()
    src = _release_frames(release)
    tasks = pd.read_parquet(exported / "meta" / "tasks.parquet")
    for _, ep in episodes.iterrows():
        rows = table.slice(ep["dataset_from_index"], ep["length"]).to_pandas()
        mine = src[src.episode == ep["ftcollect/episode"]].sort_values("frame")
        assert len(mine) == ep["length"] == ep["dataset_to_index"] - ep["dataset_from_index"]
        assert (rows.episode_index == ep["episode_index"]).all()
        np.testing.assert_array_equal(rows.frame_index, np.arange(len(mine)))
        np.testing.assert_array_equal(rows.timestamp, mine.time.to_numpy().astype(np.float32))
        for name, columns in FEATURES.items():
            np.testing.assert_array_equal(np.stack(rows[name].to_numpy()),
                                          mine[list(columns)].to_numpy().astype(np.float32))
        task = tasks.index[rows.task_index.iloc[0]]
        assert list(ep["tasks"]) == [task] == [task_text(mine.config.iloc[0])]
        assert ep["ftcollect/split"] == mine.split.iloc[0]
        assert ep["data/chunk_index"] == 0 and ep["data/file_index"] == 0
        assert ep["meta/episodes/chunk_index"] == 0 and ep["meta/episodes/file_index"] == 0
        state = mine[list(Q)].to_numpy().astype(np.float32)
        np.testing.assert_allclose(ep["stats/observation.state/mean"], state.astype(float).mean(axis=0), rtol=1e-12)
        assert list(ep["stats/observation.state/count"]) == [len(mine)]
    np.testing.assert_array_equal(episodes.episode_index, np.arange(len(episodes)))


def test_tasks_and_stats_are_lerobots(exported):
    tasks = pd.read_parquet(exported / "meta" / "tasks.parquet")
    assert tasks.index.name == "task" and list(tasks.columns) == ["task_index"]
    assert tasks.task_index.dtype == np.int64 and list(tasks.task_index) == list(range(len(tasks)))
    assert list(tasks.index) == [task_text("fsds_ik1"), task_text("fsds_ik2")]
    info = json.loads((exported / "meta" / "info.json").read_text())
    stats = json.loads((exported / "meta" / "stats.json").read_text())
    table = pq.read_table(exported / "data" / "chunk-000" / "file-000.parquet")
    assert set(stats) == set(info["features"])
    for name, f in info["features"].items():
        s = stats[name]
        assert set(s) == set(STATS), name
        assert s["count"] == [info["total_frames"]]
        values = np.stack(table.column(name).to_numpy(zero_copy_only=False)) if f["names"] else \
            table.column(name).to_numpy()[:, None]
        for key in STATS:
            if key != "count":
                assert len(s[key]) == f["shape"][0], (name, key)
        np.testing.assert_allclose(s["mean"], values.astype(float).mean(axis=0), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(s["std"], values.astype(float).std(axis=0), rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(s["min"], values.min(axis=0))
        np.testing.assert_allclose(s["q50"], np.quantile(values.astype(float), 0.5, axis=0))
        assert np.all(np.array(s["q01"]) <= np.array(s["q99"]))


def test_the_datasets_library_reads_it_with_lerobots_features(exported, tmp_path):
    info = json.loads((exported / "meta" / "info.json").read_text())
    # the features as LeRobot builds them from info.json (get_hf_features_from_features)
    features = datasets.Features({
        name: datasets.Value(f["dtype"]) if f["shape"] == [1] else
        datasets.Sequence(length=f["shape"][0], feature=datasets.Value(f["dtype"]))
        for name, f in info["features"].items()})
    files = [str(f) for f in sorted((exported / "data").glob("*/*.parquet"))]
    ds = datasets.Dataset.from_parquet(files, features=features, cache_dir=str(tmp_path / "cache"))
    assert len(ds) == info["total_frames"]
    assert ds.features == features                  # the schema's own metadata says the same
    table = pq.read_table(files[0])
    row = ds.with_format("numpy")[123]
    np.testing.assert_array_equal(row["observation.wrench"], table.column("observation.wrench")[123].values)
    episodes = datasets.Dataset.from_parquet(str(exported / "meta" / "episodes" / "chunk-000" / "file-000.parquet"),
                                             cache_dir=str(tmp_path / "cache"))
    assert len(episodes) == info["total_episodes"]


def test_a_config_without_commands_has_no_action_and_bad_requests_are_refused(release, tmp_path):
    # a release whose fsds_ik2 came from a source without a joint command (a bag's)
    copy = tmp_path / "rel"
    shutil.copytree(release, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    for f in sorted((copy / "data" / "fsds_ik2").glob("*.parquet")):
        t = pq.read_table(f)
        for c in Q_CMD:
            t = t.set_column(t.schema.get_field_index(c), t.schema.field(c), pa.nulls(t.num_rows, pa.float64()))
        pq.write_table(t, f)
        manifest["files"][str(f.relative_to(copy))] = hashlib.sha256(f.read_bytes()).hexdigest()
    (copy / "manifest.json").write_text(json.dumps(manifest))
    r = export_lerobot(copy, tmp_path / "ds")
    assert "action" not in r.features and any("no action" in n for n in r.notes)
    assert export_lerobot(copy, tmp_path / "ds1", configs=("fsds_ik1",)).features[4] == "action"
    with pytest.raises(ReleaseError, match="not empty"):
        export_lerobot(copy, tmp_path / "ds")
    with pytest.raises(ReleaseError, match="no config fsds_ik9"):
        export_lerobot(copy, tmp_path / "ds2", configs=("fsds_ik9",))
    result = CliRunner().invoke(main, ["export-release", str(copy), "--format", "lerobot", "--out",
                                       str(tmp_path / "ds"), "--configs", "fsds_ik1"])
    assert result.exit_code != 0 and "not empty" in result.output and "Traceback" not in result.output
    # a damaged file is refused before anything is written
    f = next((copy / "data" / "fsds_ik1").glob("*.parquet"))
    f.write_bytes(f.read_bytes()[:-1] + b"\0")
    with pytest.raises(ReleaseError, match="damaged"):
        export_lerobot(copy, tmp_path / "ds3")
    assert not (tmp_path / "ds3").exists()
