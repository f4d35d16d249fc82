"""Many messages of one fixed layout decoded at once: sensor_msgs/JointState (the same joint
names and array lengths in every message, as a driver publishes them) and
geometry_msgs/WrenchStamped, in ROS 2's CDR and ROS 1's serialization.

rosbags deserializes a message into Python objects, about 20 µs each; a bag of an hour of
1 kHz F/T holds millions. Here the layout (where the stamp and the float64 arrays lie, how
long a message is) is taken from the first message, checked against rosbags' own
deserialization of it, and every message of that length whose other bytes (the frame id,
the joint names, the array counts; not ROS 1's sequence number) equal the first's is
decoded from one byte matrix with numpy views. The others, where the layout changes, are
left to rosbags (`Fixed.fallback`). Values come out bit for bit as rosbags gives them: the
same float64 bytes, and the stamp as sec + nanosec * 1e-9 in float64.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
FAST_TYPES = (JOINT_STATE, WRENCH_STAMPED)


@dataclass
class Layout:
    """Where the fields of one message layout lie (byte offsets into the raw message)."""

    length: int
    stamp: int                                     # int32/uint32 sec, then uint32 nanosec
    arrays: dict[str, tuple[int, int]]             # field -> (offset, float64 count)
    variable: list[tuple[int, int]]                # byte ranges that may differ between messages
    names: tuple[str, ...] = ()                    # JointState: the joint names
    sec_dtype: str = "<i4"


@dataclass
class Fixed:
    """A topic's messages decoded: the rows of the fixed layout (their indices in the
    topic's message order) and the indices left to rosbags."""

    rows: np.ndarray                               # (k,) indices of the fast rows
    sec: np.ndarray                                # (k,) header stamps of those
    nanosec: np.ndarray
    arrays: dict[str, np.ndarray] = field(default_factory=dict)   # field -> (k, count) float64
    fallback: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    layout: Layout | None = None

    def stamps(self) -> np.ndarray:
        """(k,) s, as sec + nanosec * 1e-9 (the float64 operations of the per-message path)."""
        return self.sec.astype(np.float64) + self.nanosec.astype(np.float64) * 1e-9


def _align(pos: int, n: int) -> int:
    return pos + (-pos) % n


class _Cursor:
    """Walk one raw message as its serialization lays it out, recording offsets."""

    def __init__(self, raw: bytes, ros1: bool) -> None:
        self.raw, self.ros1 = raw, ros1
        self.base = 0 if ros1 else 4                # CDR: a 4-byte encapsulation header
        self.pos = self.base

    def align(self, n: int) -> None:
        if not self.ros1:
            self.pos = self.base + _align(self.pos - self.base, n)

    def u32(self) -> int:
        self.align(4)
        (v,) = struct.unpack_from("<I", self.raw, self.pos)
        self.pos += 4
        return int(v)

    def string(self) -> str:
        n = self.u32()
        text = bytes(self.raw[self.pos:self.pos + n])
        self.pos += n
        return (text[:-1] if not self.ros1 and text.endswith(b"\0") else text).decode("utf-8", "replace")

    def doubles(self) -> tuple[int, int]:
        """(offset, count) of a float64 sequence (ROS 2: count, then aligned data)."""
        count = self.u32()
        if count:
            self.align(8)
        at = self.pos
        self.pos += 8 * count
        return at, count


def layout_of(raw: bytes, msgtype: str, ros1: bool) -> Layout | None:
    """The layout of this message (None for a type or an encoding not handled here)."""
    if msgtype not in FAST_TYPES or (not ros1 and bytes(raw[:2]) != b"\x00\x01"):     # CDR little endian only
        return None
    c = _Cursor(raw, ros1)
    variable: list[tuple[int, int]] = []
    try:
        if ros1:
            variable.append((c.pos, 4))              # the header's sequence number
            c.pos += 4
        stamp = c.pos
        c.pos += 8
        variable.append((stamp, 8))
        c.string()                                  # frame_id
        arrays: dict[str, tuple[int, int]] = {}
        names: tuple[str, ...] = ()
        if msgtype == JOINT_STATE:
            names = tuple(c.string() for _ in range(c.u32()))
            for name in ("position", "velocity", "effort"):
                at, count = c.doubles()
                arrays[name] = (at, count)
                variable.append((at, 8 * count))
        else:
            c.align(8)
            arrays["wrench"] = (c.pos, 6)
            variable.append((c.pos, 48))
            c.pos += 48
    except (struct.error, IndexError):
        return None
    if c.pos != len(raw):
        return None
    return Layout(len(raw), stamp, arrays, variable, names, "<u4" if ros1 else "<i4")


def _agrees(layout: Layout, raw: bytes, msg: Any, msgtype: str) -> bool:
    """The layout reads the first message as rosbags deserialized it."""
    sec = int(np.frombuffer(raw, layout.sec_dtype, 1, layout.stamp)[0])
    nanosec = int(np.frombuffer(raw, "<u4", 1, layout.stamp + 4)[0])
    if (sec, nanosec) != (int(msg.header.stamp.sec), int(msg.header.stamp.nanosec)):
        return False
    if msgtype == JOINT_STATE:
        if layout.names != tuple(msg.name):
            return False
        fields = {k: np.asarray(getattr(msg, k), dtype=np.float64) for k in layout.arrays}
    else:
        w = msg.wrench
        fields = {"wrench": np.array([w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z])}
    for k, (at, count) in layout.arrays.items():
        got = np.frombuffer(raw, "<f8", count, at) if count else np.zeros(0)
        if got.shape != fields[k].shape or got.tobytes() != fields[k].tobytes():
            return False
    return True


def decode(raws: list[bytes], msgtype: str, ros1: bool, first: Any) -> Fixed | None:
    """The messages `raws` of one topic (in order) decoded where they share the first's
    layout; `first`: rosbags' deserialization of raws[0], to check the layout on. None when
    the type or its first message's layout is not one handled here."""
    if not raws:
        return None
    layout = layout_of(raws[0], msgtype, ros1)
    if layout is None or not _agrees(layout, raws[0], first, msgtype):
        return None
    lengths = np.fromiter((len(r) for r in raws), dtype=np.int64, count=len(raws))
    same = np.flatnonzero(lengths == layout.length)
    matrix = np.frombuffer(b"".join(raws[k] for k in same), dtype=np.uint8).reshape(len(same), layout.length)
    constant = np.ones(layout.length, dtype=bool)
    for at, n in layout.variable:
        constant[at:at + n] = False
    reference = np.frombuffer(raws[0], dtype=np.uint8)
    ok = (matrix[:, constant] == reference[constant]).all(axis=1)
    rows = same[ok]
    fast = matrix[ok]
    fallback = np.setdiff1d(np.arange(len(raws)), rows, assume_unique=True)
    out = Fixed(rows=rows, sec=fast[:, layout.stamp:layout.stamp + 4].copy().view(layout.sec_dtype).ravel(),
                nanosec=fast[:, layout.stamp + 4:layout.stamp + 8].copy().view("<u4").ravel(),
                fallback=fallback, layout=layout)
    for k, (at, count) in layout.arrays.items():
        out.arrays[k] = fast[:, at:at + 8 * count].copy().view("<f8").reshape(len(rows), count)
    return out
