"""MCAP logs: one file per episode, ROS 2 types in CDR, crash-safe.

A log is written as NAME.mcap.active and renamed to NAME.mcap on a clean close, so that
other tools never pick up a half file. Chunks are small (CHUNK_SIZE, ~4 s of frames at
100 Hz), so a crash loses at most the chunk in memory; `recover()` (ftcollect.mcapfile) salvages
every complete chunk of an .active file into a valid MCAP and says how much was lost. The log holds no
wall-clock time: message times are the robot clock, so the same seed gives the same bytes.
"""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ftcollect import __version__
from ftcollect.errors import FtcollectError
from ftcollect.mcapfile import (ACTIVE_SUFFIX, MESSAGE_HEADER, MESSAGE_RECORD_OVERHEAD, OP_MESSAGE, McapWriter,
                               recover)
from ftcollect.schemas import LOG_SCHEMA_VERSION, METADATA_NAME, TOPICS, FixedLayout, typestore

__all__ = ["ACTIVE_SUFFIX", "CHUNK_SIZE", "Frame", "LogError", "LogWriter", "recover"]

CHUNK_SIZE = 256 * 1024   # bytes uncompressed: ~400 frames = ~4 s at 100 Hz


class LogError(FtcollectError):
    """A log cannot be written, read or recovered."""


@dataclass(frozen=True)
class Frame:
    """What one control period puts in the log (arrays (n,) / (6,); wrenches N, Nm)."""

    stamp_ns: int
    position: np.ndarray
    current: np.ndarray
    wrench: np.ndarray | None
    command: np.ndarray
    command_velocity: np.ndarray
    true_wrench: np.ndarray | None


class LogWriter:
    """Write one episode. Use as a context manager; refuses to overwrite a file."""

    def __init__(self, path: str | os.PathLike, metadata: dict[str, Any], joint_names: tuple[str, ...],
                 ft_frame: str = "ft_frame", *, with_truth: bool, with_reference: bool = False,
                 reference_frame: str = "task", chunk_size: int = CHUNK_SIZE) -> None:
        self.path = Path(path)
        self.active = self.path.with_name(self.path.name + ACTIVE_SUFFIX)
        self.metadata = metadata
        self.joint_names = joint_names
        self.ft_frame = ft_frame
        self.with_truth = with_truth
        self.with_reference = with_reference     # a recipe with a reference wrench (csds, pids)
        self.reference_frame = reference_frame   # the frame_id of /reference/wrench
        self.chunk_size = chunk_size
        self.frames = 0
        self._file: Any = None
        self._writer: McapWriter | None = None

    # -- lifecycle ------------------------------------------------------------------------
    def __enter__(self) -> LogWriter:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        for p in (self.path, self.active):
            if p.exists():
                raise LogError(f"{p} exists; logs are never overwritten: choose another --out or "
                               "remove it")
        try:
            self._file = open(self.active, "xb")
        except OSError as exc:
            raise LogError(f"cannot write {self.active}: {exc.strerror}; choose a writable --out") from exc
        w = McapWriter(self._file, chunk_size=self.chunk_size, library=f"ftcollect/{__version__}")
        store = typestore()
        self._channels: dict[str, int] = {}
        for topic in TOPICS.values():
            if topic.name == "/sim/external_wrench" and not self.with_truth:
                continue
            if topic.name == "/reference/wrench" and not self.with_reference:
                continue
            text, _ = store.generate_msgdef(topic.msgtype, ros_version=2)
            schema = w.register_schema(name=topic.msgtype, encoding="ros2msg", data=text.encode())
            self._channels[topic.name] = w.register_channel(topic=topic.name, message_encoding="cdr",
                                                            schema_id=schema)
        w.add_metadata(METADATA_NAME, {k: v if isinstance(v, str) else json.dumps(v, sort_keys=True)
                                       for k, v in {"log_schema_version": LOG_SCHEMA_VERSION,
                                                    "software_version": __version__,
                                                    **self.metadata}.items()})
        self._writer = w
        self._layouts = _layouts(self.joint_names, self.ft_frame, self.reference_frame)
        self._packers = (self._layouts["joint_states"].pack, self._layouts["wrench"].pack_flat,
                         self._layouts["command"].pack)
        ch = self._channels
        self._frame_channels = (ch["/joint_states"], ch["/ft_sensor/wrench"], ch["/joint_command"],
                                ch.get("/sim/external_wrench"))
        # one struct for the four records of a usual frame (header + payload each)
        L = self._layouts
        fixed = MESSAGE_RECORD_OVERHEAD - 9          # record length counts from the channel id
        self._len_js, self._len_ft, self._len_cmd = (fixed + L[k].size for k in ("joint_states", "wrench", "command"))
        self._arg_builders = (L["joint_states"].args, L["wrench"].flat_args, L["command"].args)
        self._frame_struct: struct.Struct | None = None
        self._frame_entries: tuple[tuple[int, int], ...] = ()
        c_true = self._frame_channels[3]
        if c_true is not None:
            parts = [(L["joint_states"].payload_format, L["joint_states"].size, self._frame_channels[0]),
                     (L["wrench"].flat_format, L["wrench"].size, self._frame_channels[1]),
                     (L["command"].payload_format, L["command"].size, self._frame_channels[2]),
                     (L["wrench"].flat_format, L["wrench"].size, c_true)]
            fmt, entries, offset = "<", [], 0
            for payload_format, size, cid in parts:
                fmt += MESSAGE_HEADER + payload_format
                entries.append((cid, offset))
                offset += MESSAGE_RECORD_OVERHEAD + size
            self._frame_struct = struct.Struct(fmt)
            self._frame_entries = tuple(entries)
        self._seq: dict[str, int] = {name: 0 for name in self._channels}

    def close(self) -> None:
        """Finish the file and rename it into place (also after Ctrl-C: the file is whole)."""
        if self._writer is None:
            return
        self._writer.finish()
        self._file.close()
        self._writer = None
        os.replace(self.active, self.path)

    # -- writing ---------------------------------------------------------------------------
    def _add(self, topic: str, stamp_ns: int, data: bytes) -> None:
        assert self._writer is not None
        seq = self._seq[topic]
        self._writer.add_message(self._channels[topic], log_time=stamp_ns, data=data,
                                 publish_time=stamp_ns, sequence=seq)
        self._seq[topic] = seq + 1

    def write(self, f: Frame) -> None:
        self.write_values(f.stamp_ns, f.position, f.current, f.wrench, f.command, f.command_velocity,
                          f.true_wrench)

    def write_values(self, t: int, position: np.ndarray, current: np.ndarray, wrench: np.ndarray | None,
                     command: np.ndarray, command_velocity: np.ndarray,
                     true_wrench: np.ndarray | None) -> None:
        """write() without building a Frame: the tick loop's path (t in ns)."""
        c_js, c_ft, c_cmd, c_true = self._frame_channels
        assert self._writer is not None
        if wrench is not None and true_wrench is not None and self._frame_struct is not None:
            # the usual frame: its four message records in one struct call
            js_args, wr_args, cmd_args = self._arg_builders
            seq = self.frames
            args = [OP_MESSAGE, self._len_js, c_js, seq, t, t, *js_args(t, position, current),
                    OP_MESSAGE, self._len_ft, c_ft, seq, t, t, *wr_args(t, wrench),
                    OP_MESSAGE, self._len_cmd, c_cmd, seq, t, t, *cmd_args(t, command, command_velocity),
                    OP_MESSAGE, self._len_ft, c_true, seq, t, t, *wr_args(t, true_wrench)]
            self._writer.add_records(t, self._frame_struct.pack(*args), self._frame_entries)
            self.frames += 1
            return
        js, wr, cmd = self._packers
        msgs = [(c_js, js(t, position, current))]
        if wrench is not None:
            msgs.append((c_ft, wr(t, wrench)))
        msgs.append((c_cmd, cmd(t, command, command_velocity)))
        if true_wrench is not None and c_true is not None:
            msgs.append((c_true, wr(t, true_wrench)))
        # the frame's messages share its sequence number: the frame index of the episode
        self._writer.add_frame(t, self.frames, msgs)
        self.frames += 1

    def reference(self, stamp_ns: int, wrench: np.ndarray) -> None:
        """The recipe's reference wrench (6,) N, Nm in its task frame, on /reference/wrench."""
        if "/reference/wrench" not in self._channels:
            raise LogError("this log was opened without with_reference=True")
        self._add("/reference/wrench", stamp_ns, self._layouts["reference"].pack_flat(stamp_ns, wrench))

    def event(self, stamp_ns: int, name: str, **fields: Any) -> None:
        """A phase change on /events, as JSON {"event": name, ...}."""
        store = typestore()
        msg = store.types["std_msgs/msg/String"](data=json.dumps({"event": name, **fields}, sort_keys=True))
        self._add("/events", stamp_ns, bytes(store.serialize_cdr(msg, "std_msgs/msg/String")))


def _layouts(joint_names: tuple[str, ...], ft_frame: str, reference_frame: str = "task") -> dict[str, FixedLayout]:
    store = typestore()
    T = store.types
    n = len(joint_names)
    stamp = T["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
    header = T["std_msgs/msg/Header"](stamp=stamp, frame_id="")
    js = T["sensor_msgs/msg/JointState"](header=header, name=list(joint_names), position=np.zeros(n),
                                         velocity=np.zeros(0), effort=np.zeros(n))
    v3 = T["geometry_msgs/msg/Vector3"]
    ws = T["geometry_msgs/msg/WrenchStamped"](
        header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=ft_frame),
        wrench=T["geometry_msgs/msg/Wrench"](force=v3(x=0.0, y=0.0, z=0.0), torque=v3(x=0.0, y=0.0, z=0.0)))
    cmd = T["ftcollect_msgs/msg/JointCommand"](stamp=stamp, position=np.zeros(6), velocity=np.zeros(6))
    return {
        "joint_states": FixedLayout("sensor_msgs/msg/JointState", js, ("position", "effort"), "header.stamp"),
        "wrench": FixedLayout("geometry_msgs/msg/WrenchStamped", ws, ("wrench.force", "wrench.torque"),
                              "header.stamp"),
        "command": FixedLayout("ftcollect_msgs/msg/JointCommand", cmd, ("position", "velocity"), "stamp"),
        "reference": FixedLayout("geometry_msgs/msg/WrenchStamped", _with_frame(ws, reference_frame),
                                 ("wrench.force", "wrench.torque"), "header.stamp"),
    }


def _with_frame(ws, frame_id: str):
    h = ws.header
    return type(ws)(header=type(h)(stamp=h.stamp, frame_id=frame_id), wrench=ws.wrench)
