"""`ftcollect convert`: logs -> a versioned Parquet release, split by episode.

Layout (docs/architecture.md, "One frame, from the robot to a model"):

    <registry>/<name>/<version>/
      README.md        dataset card; HF `configs:` YAML, one config per recipe x IK class
      manifest.json    format version, sources with sha256, frame counts, drops and repairs
                       with reasons, converter parameters, tool version, and per config the
                       effort its i1..i6 columns hold (below)
      stats.json       per column and split: count, mean, std, min, max
      data/<config>/<split>-00000-of-00001.parquet

Everything is written into a hidden temporary directory beside the version and renamed
into place at the end, so an interrupted convert leaves no half release; an existing
version is never overwritten. Splits take whole episodes, assigned from a hash of the
episode id, so re-running gives the same splits and byte-identical Parquet; a config of
fewer than three episodes leaves a split empty, and convert warns.

A log cut short (NAME.mcap.active, or a .mcap without its footer) is salvaged in memory
(logfile/recovery.py: its complete chunks), nothing is written beside it, and convert
warns once per file with the frames kept and lost; the manifest's source of that episode
records them under "salvaged". A complete log still named .active (its recording was
killed between closing and renaming it) is taken whole, with the same warning. Inputs
are refused before anything is read when two give one episode id (the file name, without
.mcap / .mcap.active), and after reading when two are the same bytes or one is the
recovered log of another: the message names both files.

The current columns i1..i6 hold each input's joint-state effort, which is the motor current
(A) on most arms and the joint torque (Nm) on some (a log's metadata says which, a bag's
mapping its effort_quantity). The manifest records it per config, `"effort": {CONFIG:
{"quantity": "current", "unit": "A"}}` (or "torque", "Nm"); a release without the key
(written before it) holds motor currents (`config_effort`). One config never mixes the
two: convert refuses such inputs (EffortMismatchError), naming them.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import warnings
from collections import Counter, defaultdict
from collections.abc import Callable, Sequence
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa

from ftcollect import __version__
from ftcollect.datasets.bags import BagData, TopicMapping, arm, clean_stream, read_bag
from ftcollect.datasets.signals import DerivativeFilter, Differentiator
from ftcollect.distributed.storage import STAGING as STAGING_DIR
from ftcollect.errors import (EffortMismatchError, EmptyLogError, MappingError, NoFramesError, RecoveryError,
                              ReleaseError, TruncatedLogError)
from ftcollect.logfile import (ACTIVE_SUFFIX, EffortQuantity, LogData, describe_effort, effort_record,
                               is_ftcollect_log, log_effort, read_log)
from ftcollect.logfile.format import EFFORT_KEY, EFFORT_UNITS
from ftcollect.logfile.recovery import RECOVERY_METADATA, recovered_from, salvage_bytes, scan
from ftcollect.planners.ik import ArmIK
from ftcollect.planners.ik_classes import classify, load_ik_classes
from ftcollect.robots.model import RobotModel
from ftcollect.robots.scene import SceneConfig, ToolName
from ftcollect.robots.tool import ToolInfo
from ftcollect.robots.urdf import UrdfArm
from ftcollect.datasets.parquet import episode_table, moments, split_stats, write_split
from ftcollect.schemas.frames import FRAME_FORMAT_VERSION, Q, QD

if TYPE_CHECKING:
    from ftcollect.distributed.executor import RayExecutor

SPLITS = ("train", "validation", "test")
MIN_EPISODES = 3             # per config: one for each split
_SEMVER = re.compile(r"^\d+\.\d+\.\d+$")

Warn = Callable[[str], None]
ProgressCallback = Callable[[int, int], None]      # (inputs done, inputs in all)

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
    repaired: dict[str, int] = field(default_factory=dict)
    period: float = 0.01        # s between frames
    effort: EffortQuantity = "current"      # what its current columns hold (logfile/format.py)
    # the robot's kinematics (forward_batch(q) -> the F/T frame's poses), for the coverage
    # plots; None where the robot is not described
    kinematics: Any = None


@dataclass(frozen=True)
class ReleaseSummary:
    path: Path
    frames: dict[str, dict[str, int]]      # config -> split -> frames
    episodes: int
    dropped: dict[str, int]                # reason -> count, over all episodes
    repaired: dict[str, int] = field(default_factory=dict)
    episodes_per_config: dict[str, dict[str, int]] = field(default_factory=dict)   # config -> split -> episodes
    salvaged: dict[str, dict] = field(default_factory=dict)   # file -> what was kept and lost (recovery.py)
    warnings: tuple[str, ...] = ()         # as they were given to `warn`
    effort: dict[str, EffortQuantity] = field(default_factory=dict)   # config -> what its i1..i6 hold


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


_KINEMATICS: dict[tuple, ArmIK] = {}     # per (robot, tool): kinematics only, loaded once


def _log_kinematics(description: str, tool: ToolName | None) -> ArmIK:
    """The F/T frame's kinematics of a log's robot description (a name, or a description
    directory: its files) and tool, loaded once per process."""
    key = (description, tool)
    if key not in _KINEMATICS:
        _KINEMATICS[key] = ArmIK(RobotModel.load(SceneConfig(robot=description, tool=tool)), "ft_frame")
    return _KINEMATICS[key]


def _model_for(log: LogData, cache: dict) -> tuple[ArmIK, ToolInfo]:
    meta = log.metadata
    tool_meta = meta.get("tool") or {}
    key = (meta.get("description") or meta.get("robot", "vs060"), tool_meta.get("name"))
    ik = cache.setdefault(key, _log_kinematics(*key))
    tool = ToolInfo(name=tool_meta.get("name"), mass=float(tool_meta.get("mass", 0.0)),
                    com=np.asarray(tool_meta.get("com", [0, 0, 0]), dtype=float),
                    tip=np.asarray(tool_meta.get("tip", [0, 0, 0]), dtype=float))
    return ik, tool


def _warn_default(message: str) -> None:
    warnings.warn(message, UserWarning, stacklevel=3)


def episode_id(path: Path) -> str:
    """An episode's id: its log's file name without .mcap.active / .mcap."""
    return path.name.removesuffix(ACTIVE_SUFFIX).removesuffix(".mcap")


def _read(path: Path, warn: Warn) -> tuple[LogData, dict | None]:
    """A log, salvaged in memory when it was cut short, and what salvage kept and lost (or
    what `ftcollect recover` recorded, for a recovered log)."""
    if not path.name.endswith(ACTIVE_SUFFIX):
        try:
            log = read_log(path)
        except TruncatedLogError:
            return _salvaged(path, warn)
        record = log.other_metadata.get(RECOVERY_METADATA)
        return log, None if record is None else {"by": "ftcollect recover", **_parsed(record)}
    return _salvaged(path, warn)


def _parsed(record: dict[str, str]) -> dict:
    out: dict = {}
    for k, v in record.items():
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def _salvaged(path: Path, warn: Warn) -> tuple[LogData, dict]:
    """A log cut short: its complete chunks, salvaged in memory, and one warning."""
    try:
        s = scan(path)
        if s.complete and not s.bad_chunks:        # whole, never renamed: read as it is
            log = read_log(path)
            warn(f"{path} is complete (it has its footer) but still named .active: its recording was killed "
                 f"between closing and renaming it; converted all its {s.frames:,} frames "
                 f"(`ftcollect recover {path}` renames it)")
            return log, {"by": "convert", **s.as_dict()}
        data, s = salvage_bytes(path)
    except EmptyLogError:
        raise                                     # convert leaves it out, with a warning
    except RecoveryError as exc:
        raise ReleaseError(f"{exc}, or leave it out of the inputs") from exc
    warn(f"{path} was cut short: converted the {s.kept_text()} of its complete chunks; {s.lost_text()}; "
         "recorded in the manifest")
    return read_log(path, data=data), {"by": "convert", **s.as_dict()}


def episode_from_log(path: Path, options: ConvertOptions, cache: dict, warn: Warn | None = None) -> Episode:
    """One log -> one episode table (derived signals, compensated F/T). A log cut short is
    salvaged in memory first (with a warning); unsorted, duplicated or non-finite samples
    are repaired or dropped and counted; streams whose stamps then differ are interpolated
    onto the joint states'."""
    dropped: dict[str, int] = defaultdict(int)
    repaired: dict[str, int] = defaultdict(int)
    log, salvaged = _read(path, warn or _warn_default)
    meta = log.metadata
    if "/ft_sensor/wrench" not in log.topics:
        raise ReleaseError(f"{path} has no /ft_sensor/wrench: nothing to label frames with")
    js = log.topics["/joint_states"]
    t, jv = clean_stream("joint_states", js.time, js.values, dropped, repaired)
    streams = {}
    for topic in ("/ft_sensor/wrench", "/sim/external_wrench", "/joint_command"):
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
    command = streams["/joint_command"][:, :6] if "/joint_command" in streams else None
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
    effort = log_effort(meta, path)
    eid = episode_id(path)
    recipe = str(meta.get("recipe", "unknown"))
    ik_class = int(meta.get("ik_class", 0))
    table, floats = episode_table(eid, recipe, ik_class, (t - t[0]) / 1e9 if len(t) else t * 1.0,
                                   q, qd, qdd, current, wrench, true_w, command)
    source = {"file": path.name, "frames": len(t), "episode": eid,
              "log_schema_version": meta.get("log_schema_version"), "model_hash": meta.get("model_hash"),
              "description": meta.get("description") or meta.get("robot", "vs060"),
              "tool": (meta.get("tool") or {}).get("name"),
              "ft_bias": None if bias is None else [float(b) for b in bias],
              "wrench": {"tool_weight": None if tool.mass <= 0 else
                         {"tool": tool.name, "mass_kg": float(tool.mass), "com_m": [float(c) for c in tool.com],
                          "through": "the log's robot description (the sensor frame's orientation from q)"},
                         "bias": None if bias is None else
                         {"from": "mean over the still segment (events still_start/still_end)",
                          "value": [float(b) for b in bias]}}}
    if salvaged is not None:
        source["salvaged"] = salvaged
    return Episode(eid, recipe, ik_class, table, moments(floats), source, dict(dropped), dict(repaired), period,
                   effort, ik)


def episodes_from_bag(path: Path, mapping: TopicMapping, options: ConvertOptions, warn: Warn | None = None
                      ) -> list[Episode]:
    """A foreign bag -> one episode per gap-free segment, resampled to the mapping's rate."""
    bag = read_bag(path, mapping)
    for message in bag.warnings:
        (warn or _warn_default)(message)
    stem = path.name.removesuffix(".bag").removesuffix(".mcap")
    ik = _bag_kinematics(mapping)
    tool = ToolInfo(name=None, mass=mapping.tool_mass, com=np.asarray(mapping.tool_com, dtype=float),
                    tip=np.zeros(3))
    if mapping.tool_mass > 0 and ik is None:
        raise MappingError(f"tool_mass = {mapping.tool_mass:g} kg, but the mapping names no robot whose kinematics "
                           "ftcollect knows (robot = \"vs060\", or urdf and ft_frame): the tool's weight cannot be "
                           "taken off the "
                           "wrench. Name the robot, or set tool_mass = 0 to keep the wrench as recorded")
    weights = [tool.weight_wrench(ik.gravity_in_frame(seg.position)) if ik is not None and tool.mass > 0
               else np.zeros((len(seg.time), 6)) for seg in bag.segments]
    bias = _still_bias(bag, mapping, weights) if mapping.still and options.tare else None
    record = {"tool_weight": None if ik is None or tool.mass <= 0 else
              {"mass_kg": tool.mass, "com_m": [float(c) for c in tool.com],
               "through": f"the kinematics of {mapping.robot or Path(mapping.urdf).name} (the sensor frame's "
                          "orientation from q)"},
              "bias": None if bias is None else
              {"from": "mean over the still interval", "still_s": [float(v) for v in mapping.still],
               "value": [float(b) for b in bias]}}
    classes = load_ik_classes() if mapping.robot == "vs060" and mapping.ik_class == 0 else None
    # a rosbag2 directory: every file of it (metadata.yaml and its storage files)
    digest: str | dict[str, str] = sha256_of(path) if path.is_file() else {
        str(f.relative_to(path)): sha256_of(f) for f in sorted(path.rglob("*")) if f.is_file()}
    out = []
    for k, seg in enumerate(bag.segments):
        eid = f"{stem}_seg{k:03d}"
        qd, qdd = Differentiator(bag.period, 6, options.derivative).batch(seg.position)
        wrench = seg.wrench - weights[k] - (0.0 if bias is None else bias)
        ik_class = mapping.ik_class
        if classes is not None and isinstance(ik, ArmIK):
            labels = [classify(q, classes, ik) for q in seg.position[:: max(1, len(seg.position) // 20)]]
            found = [c for c in labels if c is not None]
            ik_class = max(set(found), key=found.count) if found else 0
        table, floats = episode_table(eid, mapping.recipe, ik_class, seg.time - seg.time[0],
                                       seg.position, qd, qdd, seg.current, wrench, None)
        source = {"file": path.name, "frames": len(seg.time), "episode": eid,
                  "segment": [float(seg.time[0]), float(seg.time[-1])], "streams": bag.streams,
                  "joint_names": list(bag.joint_names), "wrench": record}
        source["sha256" if isinstance(digest, str) else "files_sha256"] = digest
        dropped = dict(bag.dropped) if k == 0 else {}
        repaired = dict(bag.repaired) if k == 0 else {}
        out.append(Episode(eid, mapping.recipe, ik_class, table, moments(floats), source, dropped, repaired,
                           bag.period, mapping.effort_quantity, ik))
    return out


def _bag_kinematics(mapping: TopicMapping) -> ArmIK | UrdfArm | None:
    """The kinematics of the robot a mapping names (robot = "vs060", or urdf and ft_frame),
    loaded once; None for a robot ftcollect does not describe."""
    if mapping.urdf:
        return arm(mapping)
    if mapping.robot != "vs060":
        return None
    key = ("vs060", None)
    if key not in _KINEMATICS:
        _KINEMATICS[key] = ArmIK(RobotModel.load(SceneConfig(tool=None)), "ft_frame")
    return _KINEMATICS[key]


def _still_bias(bag: BagData, mapping: TopicMapping, weights: list[np.ndarray]) -> np.ndarray:
    """The sensor's bias: the mean wrench (less the tool's weight) over the mapping's still
    interval, seconds from the bag's first message; MappingError where it holds too few frames."""
    t0, t1 = mapping.still
    picked = [seg.wrench[m] - w[m] for seg, w in zip(bag.segments, weights)
              for m in [(seg.time - bag.start >= t0) & (seg.time - bag.start <= t1)] if m.any()]
    n = sum(len(x) for x in picked)
    if n < 10:
        spans = ", ".join(f"[{seg.time[0] - bag.start:.2f}, {seg.time[-1] - bag.start:.2f}]" for seg in bag.segments)
        raise MappingError(f"still = [{t0:g}, {t1:g}] s holds {n} output frames of {bag.path.name} (its segments, s "
                           f"from its first message: {spans or 'none'}); give an interval inside one, at least 10 "
                           "frames long, where the arm is still and nothing touches the tool")
    return np.concatenate(picked).mean(axis=0)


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


def wrench_treatment(eps: list[Episode]) -> tuple[str, str]:
    """(the sensor's bias, the tool's weight) as a config's episodes had them taken off the
    F/T, from what each episode's source records (sources[].wrench)."""
    def said(key: str, done: Callable[[dict], str]) -> str:
        kinds = {done(e.source["wrench"][key]) if e.source.get("wrench", {}).get(key) else "not removed"
                 for e in eps}
        return kinds.pop() if len(kinds) == 1 else "differs by episode (manifest.json's sources[].wrench)"
    bias = said("bias", lambda b: "removed: mean over the still interval " + str(b["still_s"]) + " s"
                if "still_s" in b else "removed: mean over the still segment")
    weight = said("tool_weight", lambda w: f"removed ({w['mass_kg']:g} kg)")
    return bias, weight


def _card(name: str, version: str, configs: dict[str, dict[str, int]], effort: dict[str, EffortQuantity],
          by_config: dict[str, list[Episode]]) -> str:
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
              "Frames of joint states, joint efforts and wrist F/T readings from ftcollect, one row "
              "per control period. Wrenches are in the F/T sensor frame; the table says per config whether "
              "the sensor's bias and the tool's weight were taken off them (manifest.json's "
              "`sources[].wrench`: how, per source). `true_*` is the simulator's ground truth (empty for "
              "real robots); `q_cmd1..q_cmd6` the joint position setpoints sent to the robot (empty where the "
              "source has none, as other robots' bags). Units: rad, rad/s, rad/s^2, N, Nm. Splits hold whole episodes.", "",
              "The columns i1..i6 hold the robot's joint effort: the motor current (A) for most arms, "
              "the joint torque (Nm) for those that report it; the table's effort column, and "
              "manifest.json's `effort`, say which for each config. A model trained on one cannot take "
              "the other.", "",
              "| config | effort | F/T bias | tool weight | " + " | ".join(SPLITS) + " |",
              "|---|---|---|---|" + "---|" * len(SPLITS)]
    for config, splits in sorted(configs.items()):
        bias, weight = wrench_treatment(by_config[config])
        lines.append(f"| {config} | {describe_effort(effort[config])} | {bias} | {weight} | "
                     + " | ".join(str(splits.get(s, 0)) for s in SPLITS) + " |")
    lines += ["", f"Frame format {FRAME_FORMAT_VERSION}; see manifest.json for sources and parameters.", ""]
    return "\n".join(lines)


def _plots(root: Path, by_config: dict[str, list[Episode]]) -> None:
    """plots/<config>_velocity.png per config, plots/tool_positions.png for all."""
    from ftcollect.datasets.plots import tool_positions, velocity_histograms

    out = root / "plots"
    out.mkdir(parents=True)
    positions = {}
    for config, eps in sorted(by_config.items()):
        # every 4th frame: the histograms' shape, at a quarter of the cost
        qd = np.vstack([np.column_stack([e.table.column(c).to_numpy()[::4] for c in QD]) for e in eps])
        velocity_histograms(qd, config, out / f"{config}_velocity.png")
        # where the sensor went, each episode through its own robot's kinematics
        placed = [e.kinematics.forward_batch(np.column_stack([e.table.column(c).to_numpy() for c in Q])[::10])[1]
                  for e in eps if e.kinematics is not None]
        if placed:
            positions[config] = np.vstack(placed)
    if positions:
        tool_positions(positions, out / "tool_positions.png")


def _size_category(n: int) -> str:
    for limit, label in ((1_000, "n<1K"), (10_000, "1K<n<10K"), (100_000, "10K<n<100K"),
                         (1_000_000, "100K<n<1M"), (10_000_000, "1M<n<10M")):
        if n < limit:
            return label
    return "10M<n<100M"


BAG_SUFFIXES = (".bag", ".mcap")


def _inputs(inputs: list[str | Path]) -> tuple[list[Path], list[tuple[Path, int]], list[str]]:
    """(ftcollect logs, other bags each with the index of the input it was found under,
    what was left out and why) of the inputs: files, and directories searched at any depth
    (a directory holding metadata.yaml is a rosbag2 bag, not searched further)."""
    files: list[Path] = []
    bags: list[tuple[Path, int]] = []
    skipped: list[str] = []
    for k, item in enumerate(map(Path, inputs)):
        if item.is_dir() and (item / "metadata.yaml").is_file():
            bags.append((item, k))                             # a rosbag2 directory
        elif item.is_dir():
            found_logs, found_bags, left = _search(item)
            files += found_logs
            bags += [(b, k) for b in found_bags]
            skipped += left
        elif item.is_file():
            if is_ftcollect_log(item):
                files.append(item)
            else:
                bags.append((item, k))
        else:
            raise ReleaseError(f"input {item} does not exist")
    if not files and not bags:
        raise ReleaseError(f"no logs in {', '.join(map(str, inputs))}: convert takes NAME.mcap and NAME.mcap.active "
                           "files, or directories holding them (other robots' bags with --mapping FILE)"
                           + (f"; left out: {'; '.join(skipped)}" if skipped else ""))
    return files, bags, skipped


def _search(root: Path) -> tuple[list[Path], list[Path], list[str]]:
    """Every log and bag under root at any depth, in path order, and what was left out."""
    logs: list[Path] = []
    bags: list[Path] = []
    left: list[str] = []
    others: Counter = Counter()
    for here, dirs, names in os.walk(root):
        d = Path(here)
        dirs.sort()
        if STAGING_DIR in dirs:                               # a distributed run's unpublished episodes
            dirs.remove(STAGING_DIR)
            left.append(f"{d / STAGING_DIR}: the episodes a distributed run (--executor ray) is writing, or was "
                        "when it was killed; each is published beside it once closed, so none in it is a log yet "
                        "(delete it once no run writes there)")
        if (d / "metadata.yaml").is_file() and d != root:
            bags.append(d)                                    # a rosbag2 bag: its files are its own
            dirs[:] = []
            continue
        for n in sorted(names):
            f = d / n
            if n.endswith(ACTIVE_SUFFIX) or n.endswith(".mcap"):
                (logs if is_ftcollect_log(f) else bags).append(f)
            elif n.endswith(".bag"):
                bags.append(f)
            elif n.endswith(".db3"):
                left.append(f"{f}: a rosbag2 storage file without the bag's metadata.yaml beside it (rosbags needs "
                            "the whole bag directory)")
            else:
                others[f.suffix or "(no suffix)"] += 1
    if others:
        left.append(f"{sum(others.values())} other file(s) under {root} that are neither logs nor bags ("
                    + ", ".join(f"{n} {suffix}" for suffix, n in sorted(others.items())) + ")")
    return logs, bags, left


def _mappings(mapping: TopicMapping | Sequence[TopicMapping] | None, inputs: int) -> list[TopicMapping]:
    """The mappings, one for every input or one per input (in the order given)."""
    if mapping is None:
        return []
    if isinstance(mapping, TopicMapping):
        return [mapping]
    listed = list(mapping)
    if len(listed) not in (1, inputs):
        raise ReleaseError(f"{len(listed)} mappings for {inputs} inputs: give one --mapping for every input, or one "
                           "per input in the order of the inputs (convert a.bag b/ --mapping a.toml --mapping "
                           "b.toml)")
    return listed


def _plain_mapping(m: TopicMapping) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in m.__dict__.items()}


def _resampling(mappings: list[TopicMapping]) -> dict | None:
    if not mappings:
        return None
    rates = {m.rate for m in mappings}
    return {"rate": rates.pop() if len(rates) == 1 else "per mapping (converter.mappings[].rate)",
            "max_gap": [m.max_gap for m in mappings] if len(mappings) > 1 else mappings[0].max_gap,
            "stamps": [m.stamps for m in mappings] if len(mappings) > 1 else mappings[0].stamps,
            "method": "each stream faster than the rate low-passed (sources[].streams: its filter, cut-off and "
                      "compensated delay), then linear interpolation"}


def _clash(eid: str, paths: list[Path]) -> str:
    """Why two inputs give one episode id, and what to do."""
    a, b = sorted(paths, key=lambda p: p.name.endswith(ACTIVE_SUFFIX))[:2]
    if b.name.endswith(ACTIVE_SUFFIX) and not a.name.endswith(ACTIVE_SUFFIX) and a.parent == b.parent:
        record = recovered_from(a)
        if record is not None and record.get("source_sha256") == sha256_of(b):
            return (f"{a} and {b} are one episode ({eid}): {a.name} is the recovered log of {b.name}; remove "
                    f"{b.name} (`ftcollect recover {b}` does it) and convert again")
        return (f"{a} and {b} are one episode ({eid}): a log and a recording of the same name cut short; look at "
                f"both with `ftcollect info`, then remove or rename one and convert again")
    return (f"{a} and {b} give the same episode id {eid} (the file name): rename one or leave one out")


def _check_duplicates(episodes: list[Episode], paths: dict[str, Path]) -> None:
    """No log twice: not the same bytes under two names, nor a log and its recovered copy."""
    by_digest: dict[str, str] = {}
    for e in episodes:
        digest = e.source.get("sha256")
        if digest is None or "segment" in e.source:
            continue
        if digest in by_digest:
            raise ReleaseError(f"{paths[by_digest[digest]]} and {paths[e.id]} are the same log (the same sha256): "
                               "leave one out")
        by_digest[digest] = e.id
    for e in episodes:
        salvaged = e.source.get("salvaged") or {}
        origin = by_digest.get(str(salvaged.get("source_sha256")))
        if salvaged.get("by") == "ftcollect recover" and origin is not None:
            raise ReleaseError(f"{paths[e.id]} is the recovered log of {paths[origin]}, which is an input too: "
                               f"leave one out (remove {paths[origin].name} once the recovered log is checked)")


def _few_episodes(config: str, eps: list[Episode], split_of: dict[str, str],
                  fractions: tuple[float, float, float]) -> str | None:
    """The warning for a config whose episodes cannot fill every split, with how to get more."""
    if len(eps) >= MIN_EPISODES:
        return None
    empty = [s for s, f in zip(SPLITS, fractions) if f > 0 and s not in split_of.values()]
    if not empty:
        return None
    seconds = sum(len(e.table) * e.period for e in eps)
    if all("segment" in e.source for e in eps):
        how = "a bag gives one episode per gap-free segment: convert more bags of it"
    else:
        how = (f"record it as at least {MIN_EPISODES} episodes: a shorter --episode, e.g. --episode "
               f"{max(1, int(seconds // MIN_EPISODES))}s for its {seconds:.0f} s")
    n = len(eps)
    return (f"{config} has {n} episode{'s' if n != 1 else ''} and splits take whole episodes, so "
            f"{' and '.join(empty)} get{'s' if len(empty) == 1 else ''} none of it; {how}")


def _one_effort(config: str, eps: list[Episode]) -> EffortQuantity:
    """The effort quantity of a config's episodes; EffortMismatchError when they differ."""
    files: dict[EffortQuantity, list[str]] = defaultdict(list)
    for e in eps:
        if e.source["file"] not in files[e.effort]:
            files[e.effort].append(e.source["file"])
    if len(files) == 1:
        return next(iter(files))

    def listed(names: list[str]) -> str:
        shown = ", ".join(names[:3])
        return shown + (f" and {len(names) - 3} more" if len(names) > 3 else "")

    kinds = "; ".join(f"{describe_effort(q)} in {listed(names)}" for q, names in sorted(files.items()))
    raise EffortMismatchError(
        f"{config} would mix joint efforts of two kinds: {kinds}. One config, and a model trained on it, "
        "takes one kind: convert the logs of each kind into a release of its own (one `ftcollect convert` for "
        "the motor-current logs, another for the joint-torque ones)")


def config_effort(manifest: dict, config: str) -> EffortQuantity:
    """What the current columns of a release's config hold: "current" (motor current, A) or
    "torque" (joint torque, Nm), as its manifest says; a release written before the manifest
    said it holds motor currents."""
    record = (manifest.get(EFFORT_KEY) or {}).get(config)
    if record is None:
        return "current"
    quantity = record.get("quantity") if isinstance(record, dict) else None
    if quantity not in EFFORT_UNITS or record.get("unit") != EFFORT_UNITS[quantity]:
        raise ReleaseError(f"the manifest's effort of {config} is {json.dumps(record)}, neither motor current "
                           "(A) nor joint torque (Nm): the manifest is damaged; convert the logs again")
    return quantity


def count_sentences(counts: dict[str, int]) -> list[str]:
    """Drop and repair counts (the manifest's keys, "stream: reason") as phrases."""
    out = []
    for key, n in sorted(counts.items()):
        if not n:
            continue
        stream, _, reason = key.partition(": ")
        plural = "s" if n != 1 else ""
        if reason == "duplicated stamp":
            out.append(f"{n:,} {stream} sample{plural} with a duplicated stamp dropped")
        elif reason == "non-finite sample":
            out.append(f"{n:,} non-finite {stream} sample{plural} dropped")
        elif reason == "out-of-order stamps sorted":
            out.append(f"{n:,} out-of-order {stream} stamp{plural} sorted")
        elif reason == "interpolated onto the joint-state stamps":
            out.append(f"{n:,} {stream} sample{plural} interpolated onto the joint-state stamps")
        elif key == "episodes without a still segment: not tared":
            out.append(f"{n:,} episode{plural} without a still segment, not tared")
        elif key == "segment shorter than two output samples":
            out.append(f"{n:,} bag segment{plural} shorter than two output samples dropped")
        else:
            out.append(f"{key}: {n:,}")
    return out


def _log_episode(f: Path, options: ConvertOptions, cache: dict, note: Warn) -> Episode | None:
    """The episode of the log f, or None (said) for a log that holds no frame."""
    try:
        return episode_from_log(f, options, cache, note)
    except EmptyLogError:
        note(f"{f} was cut before its first chunk (~4 s of frames) reached the file: it holds no frame, "
             "so it is left out; delete it")
    except NoFramesError:
        note(f"{f} holds no frame: its run stopped before its first recorded frame (`ftcollect info {f}` "
             "says why), so it is left out")
    return None


def _bag_episodes(bag: Path, k: int, mapping: TopicMapping, options: ConvertOptions, note: Warn) -> list[Episode]:
    """The episodes of the bag found under the k-th input, read with its mapping."""
    out = episodes_from_bag(bag, mapping, options, note)
    for e in out:
        e.source["mapping"] = k
    return out


# a task of a distributed convert: ("log", path, options) or ("bag", path, input index, mapping, options)
_Piece = tuple


def _read_piece(piece: _Piece, count: object) -> tuple[list[Episode], list[str]]:
    """One input read in a Ray task: its episodes (their kinematics left for the driver to
    attach: a MuJoCo model is not sent back) and what it said, in order."""
    said: list[str] = []
    if piece[0] == "log":
        _, f, options = piece
        e = _log_episode(f, options, {}, said.append)
        if e is not None:
            e.source["sha256"] = sha256_of(f)
        eps = [] if e is None else [e]
    else:
        _, bag, k, mapping, options = piece
        eps = _bag_episodes(bag, k, mapping, options, said.append)
    return [dataclasses.replace(e, kinematics=None) for e in eps], said


def warm_reader() -> None:
    """A Ray worker's first-call costs of reading, paid while the driver prepares (the
    executor's preload): pyarrow's lazy imports on its first array of numpy values (pandas,
    where installed: ~0.4 s) and the ROS type store of the log's schemas."""
    from ftcollect.schemas.ros import typestore

    pa.array(np.zeros(1))
    typestore()


def _read_on_ray(executor: RayExecutor, files: list[Path], bags: list[tuple[Path, int]], mappings: list[TopicMapping],
                 options: ConvertOptions, note: Warn, step: ProgressCallback) -> list[Episode]:
    """The inputs read as Ray tasks; the episodes and what was said in the inputs' order,
    as a local convert has them."""
    # the paths as given (what the warnings and the manifest say): on a cluster of several
    # nodes, absolute paths of a file system every node mounts alike
    pieces: list[_Piece] = [("log", f, options) for f in files] + [("bag", b, k, mappings[k], options) for b, k in bags]
    finished = [0]

    def done(index: int, result: tuple[list[Episode], list[str]]) -> None:
        # the kinematics loaded here while the other inputs are still read
        piece = pieces[index]
        for e in result[0]:
            e.kinematics = _kinematics_of(e, mappings[piece[2]] if piece[0] == "bag" else None)
        finished[0] += 1
        step(finished[0], len(pieces))
    results = executor.map(_read_piece, pieces, done=done, here=True)
    episodes: list[Episode] = []
    for eps, said in results:
        for message in said:
            note(message)
        episodes += eps
    _check_duplicates([e for (eps, _), p in zip(results, pieces) if p[0] == "log" for e in eps],
                      {episode_id(f): f for f in files})
    return episodes


def _kinematics_of(e: Episode, mapping: TopicMapping | None) -> Any:
    """An episode's kinematics in this process, as episode_from_log or episodes_from_bag gave it."""
    if mapping is not None:
        return _bag_kinematics(mapping)
    return _log_kinematics(e.source["description"], e.source["tool"])


def convert(inputs: list[str | Path], name: str, version: str, registry: str | Path,
            options: ConvertOptions = ConvertOptions(), *,
            mapping: TopicMapping | Sequence[TopicMapping] | None = None,
            progress: ProgressCallback | None = None, warn: Warn | None = None,
            executor: RayExecutor | None = None) -> ReleaseSummary:
    """Convert ftcollect logs (files or directories of *.mcap and *.mcap.active) and, with a
    topic mapping, other robots' bags (rosbag2 directories, .mcap, ROS 1 .bag) into a release.
    Directories are searched at any depth; what is left out is said. `mapping`: one for every
    bag, or a sequence of one per input (the bags found under the n-th input read with the
    n-th mapping).

    progress(done, total) is called as the inputs are read (total: their number); warn(text)
    once per log salvaged and per config of fewer than three episodes (default: a
    UserWarning). The warnings are in the summary and the manifest too.

    `executor`: the inputs are read and derived in Ray tasks (one per log or bag, on paths
    every node sees), the release written here once: the same bytes as without."""
    if not _SEMVER.match(version):
        raise ReleaseError(f"version {version!r} is not semantic (X.Y.Z)")
    if not re.match(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", name):
        raise ReleaseError(f"release name {name!r}: use letters, digits, '_', '-', '.'")
    files, found, skipped = _inputs(inputs)
    mappings = _mappings(mapping, len(inputs))
    if found and not mappings:
        raise ReleaseError(f"{found[0][0]} is not an ftcollect log: pass --mapping FILE (topics, joint names, "
                           "units) to convert other robots' bags")
    bags = [(bag, 0 if len(mappings) == 1 else k) for bag, k in found]
    by_id: dict[str, list[Path]] = defaultdict(list)
    for f in files:
        by_id[episode_id(f)].append(f)
    for eid, paths in sorted(by_id.items()):
        if len(paths) > 1:
            raise ReleaseError(_clash(eid, paths))
    final = Path(registry) / name / version
    if final.exists():
        raise ReleaseError(f"{final} exists; a published version never changes: bump --version")
    said: list[str] = []

    def note(message: str) -> None:
        said.append(message)
        (warn or _warn_default)(message)

    for message in skipped:
        note(f"left out: {message}")

    total = len(files) + len(bags)
    step = progress or (lambda done, total: None)
    step(0, total)
    cache: dict = {}
    # the sources' checksums in a thread while the episodes are read (hashlib releases the
    # GIL on large buffers, so this runs on the other core)
    from concurrent.futures import ThreadPoolExecutor

    episodes: list[Episode] = []
    if executor is not None:
        episodes = _read_on_ray(executor, files, bags, mappings, options, note, step)
    else:
        with ThreadPoolExecutor(max_workers=1) as hasher:
            digests = hasher.map(sha256_of, files)
            for done, (f, digest) in enumerate(zip(files, digests), 1):
                e = _log_episode(f, options, cache, note)
                if e is not None:
                    e.source["sha256"] = digest
                    episodes.append(e)
                step(done, total)
        _check_duplicates(episodes, {episode_id(f): f for f in files})
        for done, (bag, k) in enumerate(bags, len(files) + 1):
            episodes += _bag_episodes(bag, k, mappings[k], options, note)
            step(done, total)
    if not episodes:
        raise ReleaseError(f"no episode to convert: every input was left out ({said[-1] if said else 'no frames'})")
    ids = [e.id for e in episodes]
    if len(set(ids)) != len(ids):
        twice = sorted({i for i in ids if ids.count(i) > 1})
        raise ReleaseError(f"two inputs give the episode id {twice[0]} (a log and a bag segment, or two bags of "
                           "one name): rename one or leave one out")
    by_config: dict[str, list[Episode]] = defaultdict(list)
    for e in episodes:
        by_config[f"{e.recipe}_ik{e.ik_class}"].append(e)
    effort = {config: _one_effort(config, eps) for config, eps in sorted(by_config.items())}
    tmp = final.parent / f".{version}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    frames: dict[str, dict[str, int]] = {}
    counts: dict[str, dict[str, int]] = {}
    stats: dict = {}
    dropped: dict[str, int] = defaultdict(int)
    repaired: dict[str, int] = defaultdict(int)
    for e in episodes:
        for reason, n in e.dropped.items():
            dropped[reason] += n
        for reason, n in e.repaired.items():
            repaired[reason] += n
    members: dict[str, dict[str, list[str]]] = {}
    split_of = {config: assign_splits([e.id for e in eps], options.split) for config, eps in by_config.items()}
    for config, eps in sorted(by_config.items()):
        few = _few_episodes(config, eps, split_of[config], options.split)
        if few:
            note(few)
    # the plots render in a thread while the Parquet files are written (Arrow releases
    # the GIL); the figures use matplotlib's object API, no shared pyplot state
    plotter = ThreadPoolExecutor(max_workers=1)
    try:
        plotting = plotter.submit(_plots, tmp, by_config)
        for config, eps in sorted(by_config.items()):
            members[config] = {s: sorted(e for e, sp in split_of[config].items() if sp == s) for s in SPLITS}
            frames[config], stats[config], counts[config] = {}, {}, {}
            for split in SPLITS:
                chosen = sorted((e for e in eps if split_of[config][e.id] == split), key=lambda e: e.id)
                if not chosen:
                    continue
                frames[config][split] = write_split([e.table for e in chosen], tmp / "data" / config, split,
                                                    effort[config])
                stats[config][split] = split_stats([e.moments for e in chosen])
                counts[config][split] = len(chosen)
        manifest = {
            "format_version": FRAME_FORMAT_VERSION, "name": name, "version": version,
            "ftcollect_version": __version__,
            "sources": [e.source for e in sorted(episodes, key=lambda e: e.id)],
            "splits": members,
            "frames": frames, "dropped": dict(sorted(dropped.items())), "repaired": dict(sorted(repaired.items())),
            "warnings": said,
            EFFORT_KEY: {config: effort_record(q) for config, q in effort.items()},
            "converter": {"split": list(options.split), "derivative": options.derivative.as_dict(),
                          "gravity_compensation": "per source, sources[].wrench.tool_weight (null: not removed)",
                          "bias_removal": "per source, sources[].wrench.bias (null: not removed)" if options.tare
                          else None,
                          "salvage": "logs cut short: the frames of their complete chunks (see sources[].salvaged)",
                          "resampling": _resampling(mappings),
                          # the mappings the bags were read with (sources[].mapping: which)
                          "mappings": [_plain_mapping(m) for m in mappings],
                          "mapping": _plain_mapping(mappings[0]) if len(mappings) == 1 else None},
        }
        plotting.result()
        plotter.shutdown()
        (tmp / "stats.json").write_text(json.dumps(stats, indent=2, sort_keys=True) + "\n")
        (tmp / "README.md").write_text(_card(name, version, frames, effort, by_config))
        manifest["files"] = {str(f.relative_to(tmp)): sha256_of(f) for f in sorted(tmp.rglob("*")) if f.is_file()}
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        os.rename(tmp, final)
    except BaseException:
        plotter.shutdown(cancel_futures=True)     # the plots stop writing into tmp first
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    salvaged = {e.source["file"]: e.source["salvaged"] for e in sorted(episodes, key=lambda e: e.id)
                if "salvaged" in e.source}
    return ReleaseSummary(path=final, frames=frames, episodes=len(episodes), dropped=dict(dropped),
                          repaired=dict(repaired), episodes_per_config=counts, salvaged=salvaged,
                          warnings=tuple(said), effort=effort)
