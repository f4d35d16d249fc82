"""`ftcollect convert`: logs -> a versioned Parquet release, split by episode.

Layout (docs/architecture.md, "One frame, from the robot to a model"):

    <registry>/<name>/<version>/
      README.md        dataset card; HF `configs:` YAML, one config per recipe x IK class
      manifest.json    format version, sources with sha256, frame counts, drops and repairs
                       with reasons, converter parameters, tool version
      stats.json       per column and split: count, mean, std, min, max
      data/<config>/<split>-00000-of-00001.parquet

Everything is written into a hidden temporary directory beside the version and renamed
into place at the end, so an interrupted convert leaves no half release; an existing
version is never overwritten. Splits take whole episodes, assigned from a hash of the
episode id, so re-running gives the same splits and byte-identical Parquet.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from ftcollect import __version__
from ftcollect.datasets.bags import TopicMapping, clean_stream, read_bag
from ftcollect.datasets.signals import DerivativeFilter, Differentiator
from ftcollect.errors import LogError, ReleaseError, TruncatedLogError
from ftcollect.logfile import LogData, is_ftcollect_log, read_log
from ftcollect.planners.ik import ArmIK
from ftcollect.planners.ik_classes import classify, load_ik_classes
from ftcollect.robots.model import RobotModel
from ftcollect.robots.scene import SceneConfig
from ftcollect.robots.tool import ToolInfo
from ftcollect.datasets.parquet import episode_table, moments, split_stats, write_split
from ftcollect.schemas.frames import FRAME_FORMAT_VERSION, Q, QD

SPLITS = ("train", "validation", "test")
_SEMVER = re.compile(r"^\d+\.\d+\.\d+$")



@dataclass(frozen=True)
class ConvertOptions:
    split: tuple[float, float, float] = (0.8, 0.1, 0.1)
    derivative: DerivativeFilter = field(default_factory=DerivativeFilter)
    tare: bool = True        # remove the F/T bias measured on each episode's still segment


@dataclass
class Episode:
    id: str
    recipe: str
    ik_class: int
    table: pa.Table
    moments: tuple              # per float column: count, mean, M2, min, max (parquet.moments)
    source: dict
    dropped: dict[str, int]


@dataclass(frozen=True)
class ReleaseSummary:
    path: Path
    frames: dict[str, dict[str, int]]      # config -> split -> frames
    episodes: int
    dropped: dict[str, int]


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


_KINEMATICS: dict[tuple, ArmIK] = {}     # per (robot, tool): kinematics only, loaded once


def _model_for(log: LogData, cache: dict) -> tuple[ArmIK, ToolInfo]:
    meta = log.metadata
    tool_meta = meta.get("tool") or {}
    key = (meta.get("robot", "vs060"), tool_meta.get("name"))
    if key not in _KINEMATICS:
        model = RobotModel.load(SceneConfig(robot=key[0], tool=key[1]))
        _KINEMATICS[key] = ArmIK(model, "ft_frame")
    ik = cache.setdefault(key, _KINEMATICS[key])
    tool = ToolInfo(name=tool_meta.get("name"), mass=float(tool_meta.get("mass", 0.0)),
                    com=np.asarray(tool_meta.get("com", [0, 0, 0]), dtype=float),
                    tip=np.asarray(tool_meta.get("tip", [0, 0, 0]), dtype=float))
    return ik, tool


def _salvage(path: Path, dropped: dict[str, int]) -> Path:
    """A cut-short log (crash): its complete chunks, recovered into a temporary file."""
    import tempfile

    from ftcollect.logfile import recover

    fd, tmp = tempfile.mkstemp(suffix=".mcap", prefix="ftcollect_salvage_")
    os.close(fd)
    os.unlink(tmp)
    report = recover(path, tmp)
    dropped[f"truncated log {path.name}: bytes lost"] += report.bytes_lost
    warnings.warn(f"{path} was cut short: converted the {report.messages} messages of its complete "
                  f"chunks, lost the last {report.bytes_lost} bytes (counted in the manifest)", stacklevel=3)
    return Path(tmp)


def episode_from_log(path: Path, options: ConvertOptions, cache: dict) -> Episode:
    """One log -> one episode table (derived signals, compensated F/T). A log cut short is
    salvaged first; unsorted, duplicated or non-finite samples are repaired or dropped and
    counted; streams whose stamps then differ are interpolated onto the joint states'."""
    dropped: dict[str, int] = defaultdict(int)
    repaired: dict[str, int] = defaultdict(int)
    try:
        log = read_log(path)
    except TruncatedLogError:
        salvaged = _salvage(path, dropped)
        try:
            log = read_log(salvaged)
        except LogError as exc:
            raise ReleaseError(f"{path} was cut short before its first complete chunk: nothing in it "
                               "to convert; leave it out") from exc
        finally:
            salvaged.unlink(missing_ok=True)
    meta = log.metadata
    if "/ft_sensor/wrench" not in log.topics:
        raise ReleaseError(f"{path} has no /ft_sensor/wrench: nothing to label frames with")
    js = log.topics["/joint_states"]
    t, jv = clean_stream("joint_states", js.time, js.values, dropped, repaired)
    streams = {}
    for topic in ("/ft_sensor/wrench", "/sim/external_wrench"):
        data = log.topics.get(topic)
        if data is None:
            continue
        st, sv = clean_stream(topic.strip("/"), data.time, data.values, dropped, repaired)
        if not np.array_equal(st, t):
            repaired[f"{topic.strip('/')}: interpolated onto the joint-state stamps"] += len(t)
            sv = np.column_stack([np.interp(t, st, sv[:, k]) for k in range(sv.shape[1])])
        streams[topic] = sv
    q, current = jv[:, :6], jv[:, 6:12]
    wrench_raw = streams["/ft_sensor/wrench"]
    true_w = streams.get("/sim/external_wrench")
    period = float(meta.get("control_period", np.median(np.diff(t)) / 1e9))
    qd, qdd = Differentiator(period, 6, options.derivative).batch(q)
    ik, tool = _model_for(log, cache)
    wrench = wrench_raw - tool.weight_wrench(ik.gravity_in_frame(q))
    bias = None
    if options.tare:
        starts, ends = log.event_times("still_start"), log.event_times("still_end")
        if starts and ends:
            still = (t > starts[0]) & (t <= ends[0])
            if still.sum() >= 10:
                bias = wrench[still].mean(axis=0)
                wrench = wrench - bias
        if bias is None:
            dropped["episodes without a still segment: not tared"] += 1
    episode_id = path.name.removesuffix(".active").removesuffix(".mcap")
    dropped.update({f"repaired: {k}": v for k, v in repaired.items()})
    recipe = str(meta.get("recipe", "unknown"))
    ik_class = int(meta.get("ik_class", 0))
    table, floats = episode_table(episode_id, recipe, ik_class, (t - t[0]) / 1e9 if len(t) else t * 1.0,
                                   q, qd, qdd, current, wrench, true_w)
    source = {"file": path.name, "frames": len(t), "episode": episode_id,
              "log_schema_version": meta.get("log_schema_version"), "model_hash": meta.get("model_hash"),
              "ft_bias": None if bias is None else [float(b) for b in bias]}
    return Episode(episode_id, recipe, ik_class, table, moments(floats), source, dict(dropped))


def episodes_from_bag(path: Path, mapping: TopicMapping, options: ConvertOptions) -> list[Episode]:
    """A foreign bag -> one episode per gap-free segment, resampled to the mapping's rate."""
    bag = read_bag(path, mapping)
    stem = path.name.removesuffix(".bag").removesuffix(".mcap")
    ik = _KINEMATICS.get(("vs060", None))
    if mapping.robot == "vs060" and ik is None:
        ik = _KINEMATICS[("vs060", None)] = ArmIK(RobotModel.load(SceneConfig(tool=None)), "ft_frame")
    tool = ToolInfo(name=None, mass=mapping.tool_mass, com=np.asarray(mapping.tool_com, dtype=float),
                    tip=np.zeros(3))
    classes = load_ik_classes() if mapping.robot == "vs060" and mapping.ik_class == 0 else None
    digest = sha256_of(path) if path.is_file() else None
    out = []
    for k, seg in enumerate(bag.segments):
        episode_id = f"{stem}_seg{k:03d}"
        qd, qdd = Differentiator(1.0 / mapping.rate, 6, options.derivative).batch(seg.position)
        wrench = seg.wrench
        if mapping.tool_mass > 0 and mapping.robot == "vs060" and ik is not None:
            wrench = wrench - tool.weight_wrench(ik.gravity_in_frame(seg.position))
        ik_class = mapping.ik_class
        if classes is not None and ik is not None:
            labels = [classify(q, classes, ik) for q in seg.position[:: max(1, len(seg.position) // 20)]]
            found = [c for c in labels if c is not None]
            ik_class = max(set(found), key=found.count) if found else 0
        table, floats = episode_table(episode_id, mapping.recipe, ik_class, seg.time - seg.time[0],
                                       seg.position, qd, qdd, seg.current, wrench, None)
        source = {"file": path.name, "frames": len(seg.time), "episode": episode_id,
                  "segment": [float(seg.time[0]), float(seg.time[-1])]}
        if digest:
            source["sha256"] = digest
        dropped = dict(bag.dropped) if k == 0 else {}
        if k == 0:
            dropped.update({f"repaired: {r}": n for r, n in bag.repaired.items()})
        out.append(Episode(episode_id, mapping.recipe, ik_class, table, moments(floats), source, dropped))
    return out


def assign_splits(episode_ids: list[str], fractions: tuple[float, float, float]) -> dict[str, str]:
    """Whole episodes to splits, from a hash of their ids: the same ids give the same
    splits; with three or more episodes every split gets at least one."""
    if len(fractions) != 3 or any(f < 0 for f in fractions) or abs(sum(fractions) - 1) > 1e-6:
        raise ReleaseError(f"--split must be three fractions adding to 1, got {fractions}")
    order = sorted(episode_ids, key=lambda e: hashlib.sha256(e.encode()).hexdigest())
    n = len(order)
    counts = [int(np.floor(f * n)) for f in fractions]
    for k in np.argsort([-(f * n - c) for f, c in zip(fractions, counts)]):
        if sum(counts) < n:
            counts[k] += 1
    if n >= 3:
        for k in range(3):
            if counts[k] == 0 and fractions[k] > 0:
                donor = int(np.argmax(counts))
                counts[donor] -= 1
                counts[k] += 1
    out, i = {}, 0
    for split, c in zip(SPLITS, counts):
        for e in order[i:i + c]:
            out[e] = split
        i += c
    return out


def _card(name: str, version: str, configs: dict[str, dict[str, int]]) -> str:
    lines = ["---", f"pretty_name: {name}", "license: other", "task_categories:", "- robotics",
             "tags:", "- robotics", "- force-torque", "- sensorless-force-estimation", "- ftcollect",
             "size_categories:", f"- {_size_category(sum(sum(s.values()) for s in configs.values()))}",
             "configs:"]
    for k, (config, splits) in enumerate(sorted(configs.items())):
        lines.append(f"- config_name: {config}")
        lines.append("  data_files:")
        for split in SPLITS:
            if split in splits:
                lines.append(f"  - split: {split}")
                lines.append(f"    path: data/{config}/{split}-*.parquet")
        if k == 0:
            lines.append("  default: true")
    lines.append("---")
    lines += ["", f"# {name} {version}", "",
              "Frames of joint states, motor currents and wrist F/T readings from ftcollect, one row "
              "per control period. Wrenches are in the F/T sensor frame with the tool's weight removed; "
              "`true_*` is the simulator's ground truth (empty for real robots). Units: rad, rad/s, "
              "rad/s^2, A, N, Nm. Splits hold whole episodes.", "",
              "| config | " + " | ".join(SPLITS) + " |", "|---|" + "---|" * len(SPLITS)]
    for config, splits in sorted(configs.items()):
        lines.append(f"| {config} | " + " | ".join(str(splits.get(s, 0)) for s in SPLITS) + " |")
    lines += ["", f"Frame format {FRAME_FORMAT_VERSION}; see manifest.json for sources and parameters.", ""]
    return "\n".join(lines)


def _plots(root: Path, by_config: dict[str, list[Episode]]) -> None:
    """plots/<config>_velocity.png per config, plots/tool_positions.png for all."""
    from ftcollect.datasets.plots import tool_positions, velocity_histograms

    out = root / "plots"
    out.mkdir(parents=True)
    positions = {}
    ik = _KINEMATICS.get(("vs060", "sphere50")) or next(iter(_KINEMATICS.values()), None)
    for config, eps in sorted(by_config.items()):
        # every 4th frame: the histograms' shape, at a quarter of the cost
        qd = np.vstack([np.column_stack([e.table.column(c).to_numpy()[::4] for c in QD]) for e in eps])
        velocity_histograms(qd, config, out / f"{config}_velocity.png")
        if ik is not None:
            q = np.vstack([np.column_stack([e.table.column(c).to_numpy() for c in Q])[::10] for e in eps])
            positions[config] = ik.forward_batch(q)[1]
    if positions:
        tool_positions(positions, out / "tool_positions.png")


def _size_category(n: int) -> str:
    for limit, label in ((1_000, "n<1K"), (10_000, "1K<n<10K"), (100_000, "10K<n<100K"),
                         (1_000_000, "100K<n<1M"), (10_000_000, "1M<n<10M")):
        if n < limit:
            return label
    return "10M<n<100M"


def convert(inputs: list[str | Path], name: str, version: str, registry: str | Path,
            options: ConvertOptions = ConvertOptions(), *, mapping: TopicMapping | None = None) -> ReleaseSummary:
    """Convert ftcollect logs (files or directories of *.mcap) and, with a topic mapping,
    other robots' bags (rosbag2 directories, .mcap, ROS 1 .bag) into a release."""
    if not _SEMVER.match(version):
        raise ReleaseError(f"version {version!r} is not semantic (X.Y.Z)")
    if not re.match(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", name):
        raise ReleaseError(f"release name {name!r}: use letters, digits, '_', '-', '.'")
    files: list[Path] = []
    bags: list[Path] = []
    for item in map(Path, inputs):
        if item.is_dir() and (item / "metadata.yaml").is_file():
            bags.append(item)                                  # a rosbag2 directory
        elif item.is_dir():
            found = sorted(item.glob("*.mcap")) + sorted(item.glob("*.mcap.active")) + sorted(item.glob("*.bag"))
            files += [f for f in found if is_ftcollect_log(f)]
            bags += [f for f in found if not is_ftcollect_log(f)]
        elif item.is_file():
            (files if is_ftcollect_log(item) else bags).append(item)
        else:
            raise ReleaseError(f"input {item} does not exist")
    if not files and not bags:
        raise ReleaseError("no .mcap logs in the inputs")
    if bags and mapping is None:
        raise ReleaseError(f"{bags[0]} is not an ftcollect log: pass --mapping FILE (topics, joint names, "
                           "units) to convert other robots' bags")
    final = Path(registry) / name / version
    if final.exists():
        raise ReleaseError(f"{final} exists; a published version never changes: bump --version")
    cache: dict = {}
    # the sources' checksums in a thread while the episodes are read (hashlib releases the
    # GIL on large buffers, so this runs on the other core)
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=1) as hasher:
        digests = hasher.map(sha256_of, files)
        episodes = [episode_from_log(f, options, cache) for f in files]
        for e, digest in zip(episodes, digests):
            e.source["sha256"] = digest
    for bag in bags:
        assert mapping is not None
        episodes += episodes_from_bag(bag, mapping, options)
    ids = [e.id for e in episodes]
    if len(set(ids)) != len(ids):
        raise ReleaseError("two inputs have the same episode id (file name); rename one")
    by_config: dict[str, list[Episode]] = defaultdict(list)
    for e in episodes:
        by_config[f"{e.recipe}_ik{e.ik_class}"].append(e)
    tmp = final.parent / f".{version}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    frames: dict[str, dict[str, int]] = {}
    stats: dict = {}
    dropped: dict[str, int] = defaultdict(int)
    for e in episodes:
        for k, v in e.dropped.items():
            dropped[k] += v
    members: dict[str, dict[str, list[str]]] = {}
    from concurrent.futures import ThreadPoolExecutor

    try:
        # the plots render in a thread while the Parquet files are written (Arrow releases
        # the GIL); the figures use matplotlib's object API, no shared pyplot state
        plotter = ThreadPoolExecutor(max_workers=1)
        plotting = plotter.submit(_plots, tmp, by_config)
        for config, eps in sorted(by_config.items()):
            split_of = assign_splits([e.id for e in eps], options.split)
            members[config] = {s: sorted(e for e, sp in split_of.items() if sp == s) for s in SPLITS}
            frames[config], stats[config] = {}, {}
            for split in SPLITS:
                chosen = sorted((e for e in eps if split_of[e.id] == split), key=lambda e: e.id)
                if not chosen:
                    continue
                frames[config][split] = write_split([e.table for e in chosen], tmp / "data" / config, split)
                stats[config][split] = split_stats([e.moments for e in chosen])
        manifest = {
            "format_version": FRAME_FORMAT_VERSION, "name": name, "version": version,
            "ftcollect_version": __version__,
            "sources": [e.source for e in sorted(episodes, key=lambda e: e.id)],
            "splits": members,
            "frames": frames, "dropped": dict(sorted(dropped.items())), "repaired": {},
            "converter": {"split": list(options.split), "derivative": options.derivative.as_dict(),
                          "gravity_compensation": "tool metadata of each log; for bags the mapping's tool",
                          "bias_removal": "mean of the still segment (events still_start/still_end)"
                          if options.tare else None,
                          "resampling": None if mapping is None else
                          {"rate": mapping.rate, "max_gap": mapping.max_gap, "stamps": mapping.stamps,
                           "method": "linear interpolation"},
                          "mapping": None if mapping is None else {k: (list(v) if isinstance(v, tuple) else v)
                                                                   for k, v in mapping.__dict__.items()}},
        }
        plotting.result()
        plotter.shutdown()
        (tmp / "stats.json").write_text(json.dumps(stats, indent=2, sort_keys=True) + "\n")
        (tmp / "README.md").write_text(_card(name, version, frames))
        manifest["files"] = {str(f.relative_to(tmp)): sha256_of(f) for f in sorted(tmp.rglob("*")) if f.is_file()}
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ReleaseSummary(path=final, frames=frames, episodes=len(episodes), dropped=dict(dropped))
