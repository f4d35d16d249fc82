"""`ftcollect export-release --format lerobot`: a release as a LeRobotDataset (codebase v3.0).

LeRobot (huggingface/lerobot) keeps a dataset as Parquet files and a few metadata files;
v3.0 packs many episodes per file. What is written, after LeRobot's own writer
(src/lerobot/datasets/utils.py and lerobot_dataset.py, v3.0):

    meta/info.json      codebase_version "v3.0", robot_type, total_episodes, total_frames,
                        total_tasks, chunks_size, data_files_size_in_mb,
                        video_files_size_in_mb, fps, splits ({"train": "0:N", ...}: episode
                        ranges), data_path, video_path (null: no video), features
                        ({name: {dtype, shape, names}}); and "ftcollect": the release it came
                        from, its manifest's sha256, units and what the effort is
    meta/stats.json     per feature: min, max, mean, std, count, q01, q10, q50, q90, q99
                        (exact, over every frame), lists of the feature's length
    meta/tasks.parquet  one task per config (recipe x IK class): the task string as the
                        pandas index "task", and task_index (int64), row i = task i
    meta/episodes/chunk-000/file-000.parquet
                        one row per episode in episode order: episode_index, tasks,
                        length, data/chunk_index, data/file_index, dataset_from_index,
                        dataset_to_index, stats/<feature>/<stat> (the episode's own),
                        ftcollect/episode and ftcollect/split (the release's episode id
                        and split), meta/episodes/chunk_index, meta/episodes/file_index
    data/chunk-CCC/file-FFF.parquet
                        the frames, episodes whole and in order, a new file once one
                        passes data_files_size_in_mb, chunks_size files per chunk folder

The features: `observation.state` (q1..q6, rad), `observation.velocity` (qd1..qd6, rad/s,
the release's zero-phase derivative), `observation.effort` (i1..i6: the motor current, A,
or the joint torque, Nm, where the release says so; configs of both are refused),
`observation.wrench` (fx..tz, N and Nm in the sensor frame, tared as the release's card
says), `action` (q_cmd1..q_cmd6, the joint position setpoint, rad; left out, and said,
where a config has none, as other robots' bags), `sim.external_wrench` (the simulator's
truth, only where every config has it), then LeRobot's own: `timestamp` (s from the
episode's first frame, the release's time column), `frame_index`, `episode_index`, `index`
(global, contiguous), `task_index`. Every vector is float32 (LeRobot's dtype for state and
action), a fixed-size list in Arrow with the `datasets` library's feature metadata in the
schema (key "huggingface"), as `datasets.Dataset.to_parquet` writes it.

Episodes are ordered by split (train, validation, test: info.json's splits are their
ranges), then config, then episode id. One dataset has one fps: configs of different
frame periods are refused (export them one at a time with --configs). A release frame
period that is no whole number of frames per second (a bag at its native rate) is written
with fps rounded, and said. Everything is written into a hidden directory beside the
output and renamed into place at the end; an existing output is never replaced.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ftcollect import __version__
from ftcollect.datasets.registry import read_manifest, read_verified
from ftcollect.datasets.release import SPLITS, config_effort
from ftcollect.errors import ReleaseError
from ftcollect.logfile.format import EFFORT_UNITS
from ftcollect.schemas.frames import CURRENT, Q, Q_CMD, QD, TRUE_WRENCH, WRENCH

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000                 # files per chunk folder (LeRobot's DEFAULT_CHUNK_SIZE)
DATA_FILE_SIZE_MB = 100            # a data file is closed once it passes this (DEFAULT_DATA_FILE_SIZE_IN_MB)
VIDEO_FILE_SIZE_MB = 200           # no video here; the key is LeRobot's default
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)      # stats q01, q10, q50, q90, q99
STATS = ("min", "max", "mean", "std", "count") + tuple(f"q{int(round(q * 100)):02d}" for q in QUANTILES)
DEFAULT_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")

RECIPE_TASKS = {
    "fsds": "free motion, the operator pushing the tool now and then",
    "csds": "sliding the tool on a plate under force control",
    "hgds": "the operator guiding the tool by hand",
    "pids": "inserting a pin in a hole under force control",
    "excite": "exciting trajectories for identifying the arm's dynamics",
}


@dataclass(frozen=True)
class Vector:
    """A vector feature: its release columns and unit."""

    name: str
    columns: tuple[str, ...]
    unit: str
    what: str


@dataclass(frozen=True)
class LerobotSummary:
    path: Path
    episodes: int
    frames: int
    fps: int
    features: tuple[str, ...]
    tasks: tuple[str, ...]
    data_files: int
    notes: tuple[str, ...] = field(default=())


def task_text(config: str) -> str:
    """The task string of a config (recipe_ikN)."""
    recipe, _, ik = config.rpartition("_ik")
    what = RECIPE_TASKS.get(recipe, f"the {recipe} recipe" if recipe else config)
    return f"{recipe or config}, IK class {ik}: {what}" if ik.isdigit() else f"{config}: {what}"


def _hf_feature(dtype: str, length: int | None) -> dict:
    value = {"dtype": dtype, "_type": "Value"}
    return value if length is None else {"feature": value, "length": length, "_type": "List"}


def _vector(values: np.ndarray) -> pa.Array:
    n, k = values.shape
    return pa.FixedSizeListArray.from_arrays(pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1)), k)


def _stats(values: np.ndarray, integer: bool = False) -> dict[str, list]:
    """LeRobot's statistics of (n, k) values: min, max, mean, std (population), count [n],
    and the quantiles; lists of k (count: of 1)."""
    x = values.astype(np.float64)
    cast = (lambda a: [int(v) for v in a]) if integer else (lambda a: [float(v) for v in a])
    out: dict[str, list] = {"min": cast(values.min(axis=0)), "max": cast(values.max(axis=0)),
                            "mean": [float(v) for v in x.mean(axis=0)], "std": [float(v) for v in x.std(axis=0)],
                            "count": [int(len(values))]}
    for q, key in zip(QUANTILES, STATS[5:]):
        out[key] = [float(v) for v in np.quantile(x, q, axis=0)]
    return out


def _tasks_table(tasks: list[str]) -> pa.Table:
    """meta/tasks.parquet as pandas writes a frame indexed by "task" with a task_index
    column, so that pandas.read_parquet gives LeRobot's tasks frame back."""
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                     "numpy_type": "int64", "metadata": None},
                    {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object",
                     "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.0",
    }
    return pa.table({"task_index": pa.array(np.arange(len(tasks), dtype=np.int64)), "task": pa.array(tasks)},
                    schema=pa.schema([("task_index", pa.int64()), ("task", pa.string())],
                                     metadata={b"pandas": json.dumps(pandas_meta).encode()}))


def _read_config(release: Path, manifest: dict, config: str, verify: bool) -> dict[str, pa.Table]:
    out = {}
    for split in SPLITS:
        if not manifest.get("frames", {}).get(config, {}).get(split):
            continue
        rel = f"data/{config}/{split}-00000-of-00001.parquet"
        check: Callable[[], None] = lambda: None
        try:
            if verify:
                buffer, check = read_verified(release, rel, manifest)
                table = pq.read_table(pa.BufferReader(buffer))
            else:
                table = pq.read_table(release / rel)
        except (pa.ArrowInvalid, OSError) as exc:
            check()                     # a damaged file is said to be damaged
            raise ReleaseError(f"{release / rel} is not readable as Parquet ({exc}); `ftcollect datasets verify "
                               f"{release}` lists what is wrong with the release") from exc
        check()
        out[split] = table
    return out


def _episodes_of(table: pa.Table) -> list[tuple[str, int, int]]:
    """(episode id, first row, rows) of a split's table, in its order."""
    ids = table.column("episode").to_numpy(zero_copy_only=False)
    if not len(ids):
        return []
    change = np.flatnonzero(ids[1:] != ids[:-1]) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(ids)]])
    return [(str(ids[s]), int(s), int(e - s)) for s, e in zip(starts, ends)]


def export_lerobot(release: str | Path, out: str | Path, *, configs: tuple[str, ...] | None = None,
                   robot_type: str | None = None, data_file_size_mb: float = DATA_FILE_SIZE_MB,
                   verify: bool = True) -> LerobotSummary:
    """Write the release's configs (all, or `configs`) as one LeRobotDataset v3.0 in `out`."""
    root = Path(release)
    manifest = read_manifest(root)
    final = Path(out)
    if final.exists() and (not final.is_dir() or any(final.iterdir())):
        raise ReleaseError(f"{final} exists and is not empty; an export never replaces files: choose another --out")
    have = sorted(manifest.get("frames", {}))
    chosen = sorted(configs) if configs else have
    unknown = [c for c in chosen if c not in have]
    if unknown:
        raise ReleaseError(f"{root} has no config {', '.join(unknown)}; it has {', '.join(have) or 'none'}")
    if not chosen:
        raise ReleaseError(f"{root} has no frames to export")
    efforts = {c: config_effort(manifest, c) for c in chosen}
    if len(set(efforts.values())) > 1:
        listed = ", ".join(f"{c} {q}" for c, q in efforts.items())
        raise ReleaseError(f"the configs' effort columns hold different quantities ({listed}); a LeRobot dataset "
                           "has one observation.effort: export them one kind at a time with --configs")
    effort = next(iter(efforts.values()))
    notes: list[str] = []
    tables = {c: _read_config(root, manifest, c, verify) for c in chosen}

    # one fps: the median frame step of every config
    periods = {}
    for c, splits in tables.items():
        steps = [np.diff(t.column("time").to_numpy()[s: s + n]) for t in splits.values()
                 for _, s, n in _episodes_of(t) if n > 1]
        if steps:
            periods[c] = float(np.median(np.concatenate(steps)))
    if not periods:
        raise ReleaseError(f"{root}: no episode of two frames or more, so no frame rate to give the dataset")
    rates = {c: 1.0 / p for c, p in periods.items()}
    lo, hi = min(rates.values()), max(rates.values())
    if hi - lo > 1e-3 * hi:
        listed = ", ".join(f"{c} {r:.4g} Hz" for c, r in rates.items())
        raise ReleaseError(f"the configs' frames come at different rates ({listed}); a LeRobot dataset has one "
                           "fps: export them one rate at a time with --configs")
    fps = int(round(lo))
    if abs(lo - fps) > 1e-3 * lo:
        notes.append(f"the frames come at {lo:.4g} Hz, not a whole number: info.json's fps is {fps}, and each "
                     "frame's timestamp is its own time")

    def has(columns: tuple[str, ...]) -> bool:
        return all(t.column(columns[0]).null_count == 0 for splits in tables.values() for t in splits.values())

    unit = EFFORT_UNITS[effort]
    vectors = [Vector("observation.state", Q, "rad", "joint positions"),
               Vector("observation.velocity", QD, "rad/s", "joint velocities (the release's derivative of q)"),
               Vector("observation.effort", CURRENT, unit,
                      "motor currents" if effort == "current" else "joint torques"),
               Vector("observation.wrench", WRENCH, "N, Nm", "F/T sensor wrench in the sensor frame")]
    if has(Q_CMD):
        vectors.append(Vector("action", Q_CMD, "rad", "joint position setpoints sent to the robot"))
    else:
        notes.append("no action feature: a config has no joint command (q_cmd1..q_cmd6 null, as in other robots' "
                     "bags)")
    if has(TRUE_WRENCH):
        vectors.append(Vector("sim.external_wrench", TRUE_WRENCH, "N, Nm",
                              "the simulator's true external wrench at the sensor"))

    tasks = [task_text(c) for c in chosen]
    task_of = {c: k for k, c in enumerate(chosen)}
    # episodes in order: split, config, id
    order = [(split, c, eid, s, n) for split in SPLITS for c in chosen if split in tables[c]
             for eid, s, n in sorted(_episodes_of(tables[c][split]))]
    tmp = final.parent / f".{final.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    features: dict[str, dict] = {}
    for v in vectors:
        features[v.name] = {"dtype": "float32", "shape": [len(v.columns)], "names": list(v.columns)}
    features["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
    for name in DEFAULT_FEATURES[1:]:
        features[name] = {"dtype": "int64", "shape": [1], "names": None}
    hf = {name: _hf_feature(f["dtype"], f["shape"][0] if f["names"] is not None else None)
          for name, f in features.items()}
    schema = pa.schema([(v.name, pa.list_(pa.float32(), len(v.columns))) for v in vectors]
                       + [("timestamp", pa.float32())] + [(n, pa.int64()) for n in DEFAULT_FEATURES[1:]],
                       metadata={b"huggingface": json.dumps({"info": {"features": hf}}).encode()})
    episode_rows: list[dict] = []
    everything: dict[str, list[np.ndarray]] = {name: [] for name in features}
    splits_range: dict[str, list[int]] = {}
    chunk, file_index, files = 0, 0, 0
    writer: pq.ParquetWriter | None = None
    sink = None
    index = 0
    try:
        for episode_index, (split, c, eid, s, n) in enumerate(order):
            t = tables[c][split].slice(s, n)
            values = {v.name: np.column_stack([t.column(col).to_numpy() for col in v.columns]) for v in vectors}
            values["timestamp"] = t.column("time").to_numpy().astype(np.float32)[:, None]
            values["frame_index"] = np.arange(n, dtype=np.int64)[:, None]
            values["episode_index"] = np.full((n, 1), episode_index, dtype=np.int64)
            values["index"] = np.arange(index, index + n, dtype=np.int64)[:, None]
            values["task_index"] = np.full((n, 1), task_of[c], dtype=np.int64)
            arrays = [_vector(values[v.name]) for v in vectors] + \
                [pa.array(values[name][:, 0]) for name in DEFAULT_FEATURES]
            if writer is not None and sink is not None and sink.tell() >= data_file_size_mb * 1e6:
                writer.close()
                sink.close()
                writer = None
                file_index += 1
                if file_index == CHUNKS_SIZE:
                    chunk, file_index = chunk + 1, 0
            if writer is None:
                path = tmp / DATA_PATH.format(chunk_index=chunk, file_index=file_index)
                path.parent.mkdir(parents=True, exist_ok=True)
                sink = pa.OSFile(str(path), "wb")
                writer = pq.ParquetWriter(sink, schema, compression="snappy", use_dictionary=True)
                files += 1
            writer.write_table(pa.Table.from_arrays(arrays, schema=schema))
            row: dict = {"episode_index": episode_index, "tasks": [tasks[task_of[c]]], "length": n,
                         "data/chunk_index": chunk, "data/file_index": file_index,
                         "dataset_from_index": index, "dataset_to_index": index + n}
            for name in features:
                x = values[name].astype(np.float32) if features[name]["dtype"] == "float32" else values[name]
                for stat, value in _stats(x, integer=features[name]["dtype"] == "int64").items():
                    row[f"stats/{name}/{stat}"] = value
                everything[name].append(x)
            row["ftcollect/episode"] = eid          # the release's episode id and split
            row["ftcollect/split"] = split
            row["meta/episodes/chunk_index"] = 0
            row["meta/episodes/file_index"] = 0
            episode_rows.append(row)
            span = splits_range.setdefault(split, [episode_index, episode_index + 1])
            span[1] = episode_index + 1
            index += n
        if writer is not None and sink is not None:
            writer.close()
            sink.close()
        episodes_path = tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
        episodes_path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(episode_rows), episodes_path, compression="snappy")
        pq.write_table(_tasks_table(tasks), tmp / "meta" / "tasks.parquet", compression="snappy")
        stats = {name: _stats(np.concatenate(parts), integer=features[name]["dtype"] == "int64")
                 for name, parts in everything.items()}
        (tmp / "meta" / "stats.json").write_text(json.dumps(stats, indent=4) + "\n")
        info = {
            "codebase_version": CODEBASE_VERSION, "robot_type": robot_type or _robot_type(manifest),
            "total_episodes": len(order), "total_frames": index, "total_tasks": len(tasks),
            "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": data_file_size_mb,
            "video_files_size_in_mb": VIDEO_FILE_SIZE_MB, "fps": fps,
            "splits": {split: f"{a}:{b}" for split, (a, b) in splits_range.items()},
            "data_path": DATA_PATH, "video_path": None, "features": features,
            "ftcollect": {
                "release": manifest.get("name"), "version": manifest.get("version"),
                "frame_format": manifest.get("format_version"),
                "manifest_sha256": hashlib.sha256((root / "manifest.json").read_bytes()).hexdigest(),
                "configs": {c: {"task_index": task_of[c], "effort": efforts[c]} for c in chosen},
                "units": {v.name: v.unit for v in vectors} | {"timestamp": "s"},
                "meaning": {v.name: v.what for v in vectors},
                "exported_by": f"ftcollect {__version__}",
            },
        }
        (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=4) + "\n")
        final.parent.mkdir(parents=True, exist_ok=True)
        if final.exists():
            final.rmdir()                   # empty (checked above)
        os.rename(tmp, final)
    except BaseException:
        if writer is not None:
            writer.close()
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return LerobotSummary(final, len(order), index, fps, tuple(features), tuple(tasks), files, tuple(notes))


def _robot_type(manifest: dict) -> str | None:
    """The robot the sources name (their description, or a bag mapping's robot), if one."""
    names = {s.get("description") for s in manifest.get("sources", []) if s.get("description")}
    names |= {m.get("robot") for m in manifest.get("converter", {}).get("mappings") or [] if m.get("robot")}
    return next(iter(names)) if len(names) == 1 else None

