"""Other robots' recordings: ROS 2 bags (rosbag2 directories, sqlite3 or mcap; lone .mcap)
and ROS 1 .bag files through rosbags, with a topic/field mapping, resampled onto one clock.

A mapping (TOML, or the same keys from flags) says where things are:

    joint_states = "/arm/joint_states"     # sensor_msgs/JointState: position (and effort)
    joint_names = ["j1", "j2", "j3", "j4", "j5", "j6"]   # output order, matched by name
    joint_order = ""                       # without joint_names: "as-published" takes the bag's
                                           #   order; else the names must be `robot`'s own
    current_topic = ""                     # "" = JointState.effort of joint_states
    current_field = "effort"
    effort_quantity = "current"            # what that field holds: "current" (motor current,
                                           #   A) or "torque" (joint torque, Nm)
    current_scale = 1.0                    # to A, or Nm for torque (0.001 for mA)
    wrench = "/ft/wrench"                  # geometry_msgs/WrenchStamped
    force_scale = 1.0                      # to N
    torque_scale = 1.0                     # to Nm
    stamps = "header"                      # "header" or "log"
    rate = 100.0                           # Hz, the output clock; "native": the joint states'
                                           #   own stamps are the frames (the robot's own rate)
    max_gap = 0.1                          # s without a sample that splits the episode
    recipe = "fsds"
    robot = "vs060"                        # known kinematics: classify(q), gravity compensation
    urdf = "ur5.urdf"                      # or another arm's URDF (relative to this file) ...
    ft_frame = "tool0"                     #   ... and its frame the F/T measures in
    ik_class = 0                           # 0: label by classify(q) (known robots)
    tool_mass = 0.0                        # kg, for gravity compensation (0: none; needs robot)
    tool_com = [0.0, 0.0, 0.0]             # m, sensor frame
    still = [0.5, 2.5]                     # s from the bag's start, arm still, tool free: the
                                           #   wrench's mean there is the sensor's bias ([]: kept)

The release records effort_quantity per config (manifest.json's effort): its i1..i6 columns
hold that quantity, and a model trained on one refuses the other.

Real bags are messy: every stream is sorted by stamp, exact duplicates dropped,
non-finite samples dropped (each counted per reason), then put on the output clock within
the spans all streams cover: a stream faster than the output low-passed first, without
delay (datasets/resample.py: F/T at 1 kHz holds vibration that point-wise sampling would fold
into the model's band), then linearly interpolated; a stream slower than the output is
interpolated and said. A gap longer than max_gap in any stream ends one segment (episode)
and starts the next.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader

from ftcollect.datasets.fastdecode import decode
from ftcollect.datasets.resample import lowpass, native_rate
from ftcollect.errors import MappingError, RobotDescriptionError
from ftcollect.logfile.format import EFFORT_UNITS, EffortQuantity
from ftcollect.robots.model import RobotModel
from ftcollect.robots.scene import SceneConfig
from ftcollect.robots.urdf import UrdfArm, urdf_joints
from ftcollect.schemas import typestore
from ftcollect.tomlfile import from_table, read_toml



@dataclass(frozen=True)
class TopicMapping:
    joint_states: str = "/joint_states"
    joint_names: tuple[str, ...] = ()
    # without joint_names: "" takes the bag's names only where they are the mapped robot's
    # own; "as-published" takes the order the bag publishes them in, whatever they are
    joint_order: str = ""
    current_topic: str = ""
    current_field: str = "effort"
    effort_quantity: EffortQuantity = "current"     # what current_field holds: motor current or joint torque
    current_scale: float = 1.0                      # to A, or to Nm for torque
    wrench: str = "/ft_sensor/wrench"
    force_scale: float = 1.0
    torque_scale: float = 1.0
    stamps: str = "header"
    rate: float | str = 100.0       # Hz of the output clock, or "native": the joint states' own stamps
    max_gap: float = 0.1
    recipe: str = "fsds"
    robot: str = ""               # "vs060": its kinematics label the IK class and remove the tool weight
    # another arm's kinematics: its URDF (relative to the mapping file) and the frame of it the
    # F/T measures in, for the tool's weight and the sensor's positions
    urdf: str = ""
    ft_frame: str = ""
    ik_class: int = 0
    tool_mass: float = 0.0
    tool_com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # [t0, t1] s from the bag's first message: the arm still and nothing touching the tool;
    # the wrench's mean there (less the tool's weight) is the sensor's bias, taken off every
    # frame of the bag. () : the bias stays in
    still: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.urdf and not self.ft_frame:
            raise MappingError(f"urdf = {self.urdf!r} needs ft_frame = \"...\": the frame of the URDF the F/T "
                               "sensor measures in (e.g. \"tool0\" where it sits on the flange)")
        if self.urdf and self.robot:
            raise MappingError(f"robot = {self.robot!r} and urdf = {self.urdf!r}: name the robot's kinematics once")
        if self.still and not (len(self.still) == 2 and 0 <= self.still[0] < self.still[1]):
            raise MappingError(f"still = {list(self.still)}: give [t0, t1], seconds from the bag's first message "
                               "with 0 <= t0 < t1, where the arm is still and nothing touches the tool")
        if isinstance(self.rate, str):
            if self.rate != "native":
                raise MappingError(f"rate = {self.rate!r}: give the output clock's rate in Hz as a number (100.0), "
                                   "or \"native\" for the joint states' own clock")
        elif not (np.isfinite(self.rate) and self.rate > 0):
            raise MappingError(f"rate = {self.rate!r}: the output clock's rate in Hz, above 0 (e.g. 100.0)")
        if not (np.isfinite(self.max_gap) and self.max_gap > 0):
            raise MappingError(f"max_gap = {self.max_gap!r}: the seconds without a sample that split an episode, "
                               "above 0 (e.g. 0.1)")
        for key in ("current_scale", "force_scale", "torque_scale"):
            value = getattr(self, key)
            if not (np.isfinite(value) and value != 0):
                raise MappingError(f"{key} = {value!r}: the factor to SI units, finite and not 0 (0.001 for mA)")
        if not (np.isfinite(self.tool_mass) and self.tool_mass >= 0):
            raise MappingError(f"tool_mass = {self.tool_mass!r}: kg, 0 or more (0: no gravity compensation)")
        if self.effort_quantity not in EFFORT_UNITS:
            raise MappingError(f"effort_quantity = {self.effort_quantity!r}: write \"current\" ({self.current_field} "
                               "is the motor current, A after current_scale) or \"torque\" (the joint torque, Nm "
                               "after current_scale)")

    @classmethod
    def load(cls, path: str | Path) -> TopicMapping:
        raw = read_toml(path, MappingError, "mapping")
        if isinstance(raw.get("urdf"), str) and raw["urdf"] and not Path(raw["urdf"]).is_absolute():
            raw["urdf"] = str((Path(path).parent / raw["urdf"]).resolve())     # beside the mapping file
        return cls.from_dict(raw, f"mapping {path}")

    @classmethod
    def from_dict(cls, raw: dict, where: str = "mapping") -> TopicMapping:
        try:
            m = from_table(cls, raw, MappingError, where)
        except MappingError as exc:       # a value __post_init__ refused: name the file
            if str(exc).startswith(where):
                raise
            raise MappingError(f"{where}: {exc}") from exc
        if m.joint_order not in ("", "as-published"):
            raise MappingError(f"joint_order = {m.joint_order!r}: leave it out and give joint_names, or write "
                               "\"as-published\" to take the joints in the order the bag publishes them")
        if m.stamps not in ("header", "log"):
            raise MappingError(f"stamps must be 'header' or 'log', got {m.stamps!r}")
        return m


@dataclass
class Segment:
    """One gap-free stretch on the output clock: arrays (n, 6)."""

    time: np.ndarray          # s, on the bag's clock
    position: np.ndarray
    current: np.ndarray
    wrench: np.ndarray


@dataclass
class BagData:
    path: Path
    segments: list[Segment]
    dropped: Counter = field(default_factory=Counter)
    repaired: Counter = field(default_factory=Counter)
    # per stream (joint_states, current, wrench): its own rate and what was done to put it
    # on the output clock (the anti-aliasing low-pass where it was downsampled)
    streams: dict[str, dict] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    joint_names: tuple[str, ...] = ()     # the bag's joints in the order of the columns q1..q6
    start: float = 0.0                    # s, the bag's first stamp on the mapped topics
    period: float = 0.01                  # s between output frames (native: the joint states' median)


def _stamp(msg, log_time: int, mode: str) -> float:
    if mode == "header" and hasattr(msg, "header"):
        return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    return log_time * 1e-9


def clean_stream(name: str, t: np.ndarray, v: np.ndarray, dropped: dict, repaired: dict
                 ) -> tuple[np.ndarray, np.ndarray]:
    """One stream (stamps (k,), values (k, m)) sorted by stamp, with duplicated stamps and
    non-finite samples dropped; each repair and drop counted under `name`."""
    if len(t) and np.any(np.diff(t) < 0):
        repaired[f"{name}: out-of-order stamps sorted"] += int(np.sum(np.diff(t) < 0))
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
    finite = np.isfinite(v).all(axis=1) & np.isfinite(t)
    if not finite.all():
        dropped[f"{name}: non-finite sample"] += int((~finite).sum())
        t, v = t[finite], v[finite]
    if len(t) > 1:
        dup = np.concatenate([[False], np.diff(t) == 0])
        if dup.any():
            dropped[f"{name}: duplicated stamp"] += int(dup.sum())
            t, v = t[~dup], v[~dup]
    return t, v


def read_bag(path: str | Path, mapping: TopicMapping, *, fast: bool = True) -> BagData:
    """Read and resample one bag (rosbag2 directory, .mcap or ROS 1 .bag). `fast`: the
    fixed-layout topics decoded many messages at once (datasets/fastdecode.py), the same
    values bit for bit; False: every message through rosbags' deserializer."""
    p = Path(path)
    dropped: Counter = Counter()
    repaired: Counter = Counter()
    try:
        reader = AnyReader([p], default_typestore=typestore())
        reader.open()
    except Exception as exc:  # rosbags raises several unrelated types for unreadable bags
        raise MappingError(f"{p} is not a bag rosbags can read ({exc})") from exc
    try:
        topics = {c.topic: c for c in reader.connections}
        for need in filter(None, (mapping.joint_states, mapping.wrench, mapping.current_topic)):
            if need not in topics:
                raise MappingError(f"topic {need} not in {p.name}; topics: {', '.join(sorted(topics))}; "
                                   "pass the right one in the mapping (joint_states / wrench / current_topic)")
        _check_types(topics, mapping, p)
        conns = [topics[mapping.joint_states], topics[mapping.wrench]]
        if mapping.current_topic:
            conns.append(topics[mapping.current_topic])
        got: dict[str, tuple[list[int], list[bytes]]] = {c.topic: ([], []) for c in conns}
        for conn, log_time, raw in reader.messages(connections=conns):
            log_times, raws = got[conn.topic]
            log_times.append(log_time)
            raws.append(raw)
        ros1 = not reader.is2
        deserialize = reader.deserialize
        js = got[mapping.joint_states]
        names, js_t, js_q, js_i = _joint_states(js[0], js[1], topics[mapping.joint_states].msgtype, ros1, deserialize,
                                                mapping, fast)
        cur_t: list[float] = []
        cur_v: list[np.ndarray] = []
        if mapping.current_topic:
            conn = topics[mapping.current_topic]
            for log_time, raw in zip(*got[mapping.current_topic]):
                msg: Any = deserialize(raw, conn.msgtype)
                cur_t.append(_stamp(msg, log_time, mapping.stamps))
                cur_v.append(np.asarray(getattr(msg, mapping.current_field), dtype=float))
        ft = got[mapping.wrench]
        ft_t, ft_v = _wrenches(ft[0], ft[1], topics[mapping.wrench].msgtype, ros1, deserialize, mapping, fast)
    finally:
        reader.close()
    if not len(js_t) or not len(ft_t):
        raise MappingError(f"{p.name} has no messages on {mapping.joint_states} or {mapping.wrench} (an empty bag)")
    if len(names) != 6:
        raise MappingError(f"{len(names)} joints in {mapping.joint_states}; the frame schema has 6")
    if mapping.current_topic:
        q_t, q = clean_stream("joint_states", np.array(js_t), np.array(js_q), dropped, repaired)
        i_t, i = clean_stream("current", np.array(cur_t), np.array(cur_v) * mapping.current_scale, dropped, repaired)
    else:                   # one message, one sample: cleaned (and each drop counted) once
        q_t, both = clean_stream("joint_states", np.array(js_t),
                                 np.hstack([np.array(js_q), np.array(js_i) * mapping.current_scale]), dropped, repaired)
        q, i_t, i = both[:, :6], q_t, both[:, 6:]
    scale = np.array([mapping.force_scale] * 3 + [mapping.torque_scale] * 3)
    w_t, w = clean_stream("wrench", np.array(ft_t), np.array(ft_v) * scale, dropped, repaired)
    bag = BagData(path=p, segments=[], dropped=dropped, repaired=repaired, joint_names=tuple(names),
                  start=float(min(np.min(js_t), np.min(ft_t), *(cur_t[:1] or [np.inf]))))
    bag.segments = _resample({"joint_states": (q_t, q), "current": (i_t, i), "wrench": (w_t, w)}, mapping, bag)
    return bag


def robot_joint_names(robot: str) -> tuple[str, ...]:
    """The joint names of a robot description ftcollect ships (robots/), base to tool; ()
    for none or one it does not know."""
    if not robot:
        return ()
    try:
        return tuple(RobotModel.load(SceneConfig(robot=robot, tool=None)).joint_names)
    except RobotDescriptionError:
        return ()


def _joint_states(log_times: list[int], raws: list[bytes], msgtype: str, ros1: bool, deserialize: Any,
                  mapping: TopicMapping, fast: bool
                  ) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, np.ndarray]:
    """(joint names in column order, stamps (n,), positions (n, 6), the current field (n, 6),
    NaN where a message has none) of the joint-state messages, in their order."""
    n = len(raws)
    names = mapping.joint_names
    t, q, cur = np.empty(n), np.empty((n, len(names) or 6)), np.empty((n, len(names) or 6))
    todo: np.ndarray = np.arange(n)
    if n and fast:
        first = deserialize(raws[0], msgtype)
        fixed = decode(raws, msgtype, ros1, first)
        if fixed is not None and fixed.layout is not None and len(fixed.rows):
            published = list(fixed.layout.names)
            names = names or _published_order(tuple(published), mapping)
            idx = _index(names, published, mapping)
            t, q, cur = np.empty(n), np.empty((n, len(names))), np.empty((n, len(names)))
            t[fixed.rows] = fixed.stamps() if mapping.stamps == "header" else \
                np.asarray(log_times, dtype=np.int64)[fixed.rows] * 1e-9
            q[fixed.rows] = fixed.arrays["position"][:, idx]
            field_values = fixed.arrays[mapping.current_field]
            cur[fixed.rows] = field_values[:, idx] if field_values.shape[1] else np.nan
            todo = fixed.fallback
    for k in todo:                             # rosbags, message by message
        msg: Any = deserialize(raws[k], msgtype)
        published = list(msg.name)
        if not names:
            names = _published_order(tuple(published), mapping)
            t, q, cur = np.empty(n), np.empty((n, len(names))), np.empty((n, len(names)))
        idx = _index(names, published, mapping)
        t[k] = _stamp(msg, log_times[k], mapping.stamps)
        q[k] = np.asarray(msg.position, dtype=float)[idx]
        effort = np.asarray(getattr(msg, mapping.current_field), dtype=float)
        cur[k] = effort[idx] if effort.size else np.nan
    return tuple(names), t, q, cur


def _index(names: tuple[str, ...], published: list[str], mapping: TopicMapping) -> list[int]:
    try:
        return [published.index(j) for j in names]
    except ValueError as exc:
        raise MappingError(f"joint names {list(names)} do not match {published} in {mapping.joint_states}; set "
                           "joint_names in the mapping") from exc


def _wrenches(log_times: list[int], raws: list[bytes], msgtype: str, ros1: bool, deserialize: Any,
              mapping: TopicMapping, fast: bool) -> tuple[np.ndarray, np.ndarray]:
    """(stamps (n,), wrenches (n, 6)) of the F/T messages, in their order."""
    n = len(raws)
    t, w = np.empty(n), np.empty((n, 6))
    todo: np.ndarray = np.arange(n)
    if n and fast:
        fixed = decode(raws, msgtype, ros1, deserialize(raws[0], msgtype))
        if fixed is not None:
            t[fixed.rows] = fixed.stamps() if mapping.stamps == "header" else \
                np.asarray(log_times, dtype=np.int64)[fixed.rows] * 1e-9
            w[fixed.rows] = fixed.arrays["wrench"]
            todo = fixed.fallback
    for k in todo:
        msg: Any = deserialize(raws[k], msgtype)
        x = msg.wrench
        t[k] = _stamp(msg, log_times[k], mapping.stamps)
        w[k] = [x.force.x, x.force.y, x.force.z, x.torque.x, x.torque.y, x.torque.z]
    return t, w


_ARMS: dict[tuple, UrdfArm] = {}


def arm(mapping: TopicMapping) -> UrdfArm:
    """The URDF arm a mapping names (urdf, ft_frame), loaded once: its six joints those of
    joint_names where they are the URDF's own names, else the URDF's six in its order (the
    bag's joint_names then say which column is which, base to tool)."""
    key = (mapping.urdf, mapping.ft_frame, mapping.joint_names)
    if key not in _ARMS:
        own = set(urdf_joints(mapping.urdf))
        joints = mapping.joint_names if mapping.joint_names and set(mapping.joint_names) <= own else ()
        _ARMS[key] = UrdfArm(mapping.urdf, mapping.ft_frame, joints)
    return _ARMS[key]


def _published_order(published: tuple[str, ...], mapping: TopicMapping) -> tuple[str, ...]:
    """The bag's joints as published, where the mapping allows it: they are the mapped
    robot's own names (put in its order), or joint_order = "as-published"."""
    own = urdf_joints(mapping.urdf) if mapping.urdf else robot_joint_names(mapping.robot)
    if own and set(own) == set(published):
        return own
    if mapping.joint_order == "as-published":
        return published
    whose = f"{mapping.robot}'s ({', '.join(own)})" if own else "a robot ftcollect knows (robot = ...)"
    raise MappingError(f"{mapping.joint_states} names its joints {', '.join(published)}, which are not {whose}: "
                       "the order of q1..q6 cannot be known from them. Set joint_names = [...] to the bag's names "
                       "base to tool, or joint_order = \"as-published\" if the bag publishes them in that order")


# what the mapped topics must carry: (mapping key, message types read)
_TYPES = {"joint_states": ("sensor_msgs/msg/JointState",), "wrench": ("geometry_msgs/msg/WrenchStamped",)}


def _check_types(topics: dict[str, Any], mapping: TopicMapping, path: Path) -> None:
    """Each mapped topic has a message type the reader knows how to read, and the current
    field exists on its type."""
    for key, types in _TYPES.items():
        topic = getattr(mapping, key)
        have = topics[topic].msgtype
        if have not in types:
            raise MappingError(f"{key} = {topic!r} in {path.name} carries {have}, not {' or '.join(types)}; "
                               f"map {key} to a topic of that type")
    source = mapping.current_topic or mapping.joint_states
    msgtype = topics[source].msgtype
    fields = {f for f, *_ in typestore().fielddefs[msgtype][1]} if msgtype in typestore().fielddefs else set()
    if fields and mapping.current_field not in fields:
        raise MappingError(f"current_field = {mapping.current_field!r}: {source} ({msgtype}) has no such field; "
                           f"its fields: {', '.join(sorted(fields))}")


def _spans(t: np.ndarray, max_gap: float) -> list[tuple[float, float]]:
    cuts = np.flatnonzero(np.diff(t) > max_gap)
    starts = np.concatenate([[t[0]], t[cuts + 1]])
    ends = np.concatenate([t[cuts], [t[-1]]])
    return list(zip(starts, ends))


def _resample(streams: dict[str, tuple[np.ndarray, np.ndarray]], mapping: TopicMapping, bag: BagData
              ) -> list[Segment]:
    """The output clock over the spans every stream covers without a gap; each stream faster
    than the output low-passed first (datasets/resample.py), each one slower said."""
    series = list(streams.values())
    spans = _spans(series[0][0], mapping.max_gap)
    for t, _ in series[1:]:
        other = _spans(t, mapping.max_gap)
        spans = [(max(a, c), min(b, d)) for a, b in spans for c, d in other if min(b, d) > max(a, c)]
    native = mapping.rate == "native"
    rate = native_rate(series[0][0]) if native else float(mapping.rate)
    bag.period = 1.0 / rate if rate > 0 else 0.01
    for name, (t, _) in streams.items():
        own = native_rate(t)
        bag.streams[name] = {"native_hz": own, "output_hz": rate, "method": "linear interpolation"}
        if native and name == "joint_states":
            bag.streams[name]["method"] = "as recorded: its stamps are the frames"
        elif 0 < own < rate * (1 - 1e-3):
            bag.warnings.append(f"{bag.path.name}: {name} comes at {own:.4g} Hz, below the output's {rate:.4g} Hz: "
                                "its frames between samples are interpolated, not measured"
                                + ("" if native else " (rate = \"native\" keeps the joint states' own clock)"))
    segments = []
    for a, b in spans:
        if native:                                   # the joint states' own stamps in the span
            t_js = series[0][0]
            clock = t_js[(t_js >= a) & (t_js <= b)]
        else:
            clock = a + np.arange(int(np.floor((b - a) * rate + 1e-9)) + 1) / rate
        if len(clock) < 2:
            bag.dropped["segment shorter than two output samples"] += 1
            continue
        cols = []
        for name, (t, v) in streams.items():
            # the span's samples and one beyond each end (the edges are interpolated between them)
            lo, hi = max(int(np.searchsorted(t, a, "right")) - 1, 0), int(np.searchsorted(t, b, "left")) + 1
            ts, vs, filt = lowpass(t[lo:hi], v[lo:hi], rate)
            if filt is not None and not (native and name == "joint_states"):
                bag.streams[name].update(method="anti-aliasing low-pass, then linear interpolation",
                                         antialias=filt.as_dict())
            elif native and name == "joint_states":
                ts, vs = t[lo:hi], v[lo:hi]
            cols.append(np.column_stack([np.interp(clock, ts, vs[:, k]) for k in range(vs.shape[1])]))
        segments.append(Segment(time=clock, position=cols[0], current=cols[1], wrench=cols[2]))
    return segments
