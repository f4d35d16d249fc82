"""LogWriter: one episode into one MCAP log, as the tick loop produces it (format.py).

A log is written as NAME.mcap.active and renamed to NAME.mcap on a clean close (also after
Ctrl-C: the file is whole), so that other tools never pick up a half file. Chunks are small
(CHUNK_SIZE) and each goes to the operating system when it is full, so a crash or SIGKILL
loses at most the chunk in memory; `recover()` salvages every
complete chunk of an .active file. The log holds no wall-clock time: message times are the
robot clock, so the same seed gives the same bytes (on the same machine and libraries).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ftcollect import __version__
from ftcollect.errors import LogError
from ftcollect.logfile import tap as _tap
from ftcollect.logfile.format import (ACTIVE_SUFFIX, CHUNK_SIZE, LIBRARY_PREFIX, LOG_SCHEMA_VERSION, METADATA_NAME,
                                      TOPICS, layouts)
from ftcollect.logfile.mcap_writer import McapWriter, RecordBlock
from ftcollect.logfile.records import MESSAGE_RECORD_OVERHEAD
from ftcollect.schemas import FixedLayout, typestore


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
        self._tap: _tap.Tap | None = None          # a live viewer's (logfile/tap.py), taken when opened
        self._tap_key = ""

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
        try:
            self._start()
        except BaseException:
            self._file.close()
            self.active.unlink(missing_ok=True)
            raise

    def _start(self) -> None:
        """The header, schemas, channels and metadata; the per-frame blocks."""
        w = McapWriter(self._file, chunk_size=self.chunk_size, library=f"{LIBRARY_PREFIX}/{__version__}")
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
        self._file.flush()          # a killed process leaves an MCAP that says what it was, never 0 bytes
        self._tap = _tap.current()
        if self._tap is not None:
            self._tap_key = self._tap.opened(self.metadata, self.joint_names, self.ft_frame, self.reference_frame)
        self._layouts = layouts(self.joint_names, self.ft_frame, self.reference_frame)
        # frames wait in a block of message records until their chunk is full (or an event
        # comes): per frame only its arrays are copied in; see RecordBlock
        self._blocks: dict[tuple[bool, bool, bool, bool], tuple[RecordBlock, tuple]] = {}
        self._block: RecordBlock | None = None
        self._block_key: tuple[bool, bool, bool, bool] | None = None
        self._views: tuple = ()
        self._times = np.zeros(0, dtype=np.int64)
        self._rows = 0
        self._row_limit = 0
        self._block_frame0 = 0
        self._seq: dict[str, int] = {name: 0 for name in self._channels}

    def close(self) -> None:
        """Finish the file and rename it into place (also after Ctrl-C: the file is whole)."""
        if self._writer is None:
            return
        self._flush_frames()
        self._writer.finish()
        self._file.close()
        self._writer = None
        os.replace(self.active, self.path)
        self._untap()

    def _untap(self) -> None:
        if self._tap is not None:
            self._tap.closed(self._tap_key)
            self._tap = None

    def discard(self) -> None:
        """Close and remove the unfinished file (an episode that recorded nothing)."""
        if self._writer is None:
            return
        self._file.close()
        self._writer = None
        self.active.unlink(missing_ok=True)
        self._untap()

    # -- writing ---------------------------------------------------------------------------
    def _add(self, topic: str, stamp_ns: int, data: bytes) -> None:
        assert self._writer is not None
        self._flush_frames()                  # the file keeps the order things happened in
        seq = self._seq[topic]
        self._writer.add_message(self._channels[topic], log_time=stamp_ns, data=data,
                                 publish_time=stamp_ns, sequence=seq)
        self._seq[topic] = seq + 1

    def write(self, f: Frame) -> None:
        self.write_values(f.stamp_ns, f.position, f.current, f.wrench, f.command, f.command_velocity,
                          f.true_wrench)

    def write_values(self, t: int, position: np.ndarray, current: np.ndarray, wrench: np.ndarray | None,
                     command: np.ndarray, command_velocity: np.ndarray,
                     true_wrench: np.ndarray | None, reference: np.ndarray | None = None,
                     wrench_stamp: int | None = None) -> None:
        """write() without building a Frame: the tick loop's path (t in ns). `reference`: the
        recipe's reference wrench of this frame, on /reference/wrench (as reference()).
        `wrench_stamp` (ns, robot clock): when the F/T sample was taken, if not at t (a real
        sensor's latest sample, aligned to the robot's period): the wrench message's header
        stamp, so that its age is t minus it; None: the sample is the frame's own."""
        if self._tap is not None:
            self._tap.frame(self._tap_key, t, position, current, wrench, command, command_velocity, true_wrench,
                            reference)
        key = (wrench is not None, true_wrench is not None, reference is not None, wrench_stamp is not None)
        if key != self._block_key or self._rows == self._row_limit:
            self._start_block(key)
        r = self._rows
        self._times[r] = t
        js_position, js_effort, ft, cmd_position, cmd_velocity, truth, ref = self._views
        js_position[r] = position
        js_effort[r] = current
        cmd_position[r] = command
        cmd_velocity[r] = command_velocity
        if wrench is not None:
            ft[r] = wrench
            if wrench_stamp is not None:
                stamps = self._wrench_stamps
                assert stamps is not None
                stamps[r] = wrench_stamp
        if true_wrench is not None:
            truth[r] = true_wrench
        if reference is not None:
            ref[r] = reference
        self._rows = r + 1
        self.frames += 1
        if r + 1 == self._row_limit:
            self._flush_frames()

    def _start_block(self, key: tuple[bool, bool, bool, bool]) -> None:
        self._flush_frames()
        if key not in self._blocks:
            self._blocks[key] = self._make_block(key)
        self._block, self._views = self._blocks[key]
        self._times = self._block.times
        self._wrench_stamps = self._block.stamps.get(1)        # the wrench is message 1 when stamped
        self._block_key = key
        # the block ends with the frame that fills the open chunk: a block never spans two
        # chunks, and a chunk ends after a whole frame
        assert self._writer is not None
        room = max(1, -(-self._writer.chunk_room // self._block.row_size))
        self._row_limit = min(self._block.capacity, room)
        self._block_frame0 = self.frames

    def _make_block(self, key: tuple[bool, bool, bool, bool]) -> tuple[RecordBlock, tuple]:
        with_ft, with_truth, with_reference, ft_stamped = key
        if with_truth and "/sim/external_wrench" not in self._channels:
            raise LogError("this log was opened without with_truth=True")
        if with_reference and "/reference/wrench" not in self._channels:
            raise LogError("this log was opened without with_reference=True")
        L, ch = self._layouts, self._channels

        def message(topic: str, layout: FixedLayout, flat: bool = False) -> tuple:
            arrays = list(layout.array_offsets)
            if flat:           # a wrench's force and torque follow each other: one array of 6
                arrays = [(arrays[0][0], sum(n for _, n in arrays))]
            return ch[topic], layout.template, layout.stamp_offset, arrays

        messages = [message("/joint_states", L["joint_states"])]
        if with_ft:
            messages.append(message("/ft_sensor/wrench", L["wrench"], flat=True))
        messages.append(message("/joint_command", L["command"]))
        if with_truth:
            messages.append(message("/sim/external_wrench", L["wrench"], flat=True))
        if with_reference:
            messages.append(message("/reference/wrench", L["reference"], flat=True))
        size = sum(MESSAGE_RECORD_OVERHEAD + len(m[1]) for m in messages)
        block = RecordBlock(messages, capacity=-(-self.chunk_size // size) + 1,
                            own_stamps=(1,) if with_ft and ft_stamped else ())
        arrays = iter(block.arrays)
        js = next(arrays)
        ft = next(arrays)[0] if with_ft else None
        cmd = next(arrays)
        truth = next(arrays)[0] if with_truth else None
        ref = next(arrays)[0] if with_reference else None
        return block, (js[0], js[1], ft, cmd[0], cmd[1], truth, ref)

    def _flush_frames(self) -> None:
        """The buffered frames to the writer (a full chunk goes to the file then)."""
        k = self._rows
        if not k:
            return
        block = self._block
        assert block is not None and self._writer is not None and self._block_key is not None
        frame0 = self._block_frame0
        # the frame's messages share its sequence number, the frame index of the episode;
        # /reference/wrench numbers its own messages
        sequences = [frame0] * (len(block.entries) - self._block_key[2])
        if self._block_key[2]:
            topic = "/reference/wrench"
            sequences.append(self._seq[topic])
            self._seq[topic] += k
        self._writer.add_block(block.times[:k], block.pack(k, tuple(sequences)), block.row_size, block.entries)
        self._rows = 0
        self._row_limit = 0
        self._block_frame0 = self.frames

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
        if self._tap is not None:
            self._tap.event(self._tap_key, stamp_ns, name, fields)

