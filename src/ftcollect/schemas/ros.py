"""ROS 2 types (CDR) of ftcollect's messages, and fixed-layout packing of their payloads.

Every payload of a topic has one byte layout when its arrays have fixed lengths and its
strings fixed contents (joint names, frame ids). `FixedLayout` serializes one reference
message with rosbags, finds where the stamp and each float64 array sit, and then writes
new values into a copy of those bytes: identical to rosbags' output (tested), at a
fraction of its cost per message.
"""

from __future__ import annotations

import struct
from functools import lru_cache
from importlib import resources

import numpy as np
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from rosbags.typesys.store import Typestore

from ftcollect.errors import LogError

@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """ROS 2 Humble types plus ftcollect's own messages."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    msg_dir = resources.files("ftcollect.schemas").joinpath("msg")
    for entry in sorted(msg_dir.iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".msg"):
            name = f"ftcollect_msgs/msg/{entry.name[:-4]}"
            store.register(get_types_from_msg(entry.read_text(), name))
    return store


def _stamp(store: Typestore, sec: int = 0, nanosec: int = 0):
    return store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


class FixedLayout:
    """Pack messages of one type whose only varying parts are the stamp and float arrays.

    `fields` name the float64 array fields (dotted for nested ones), in the order pack()
    takes them; `reference` is a message with the fixed parts (names, frame id) set.
    """

    def __init__(self, msgtype: str, reference, fields: tuple[str, ...], stamp_field: str) -> None:
        store = typestore()
        self.msgtype = msgtype
        template = bytes(store.serialize_cdr(reference, msgtype))
        self.template = template
        self._stamp_offset = self._locate_stamp(store, reference, stamp_field)
        self._arrays = [self._locate_array(store, reference, f) for f in fields]
        self.stamp_offset = self._stamp_offset                  # byte offsets in the payload
        self.array_offsets = tuple(self._arrays)                # ((offset, count), ...)
        # the fixed bytes between the varying parts, in order: pack() joins them
        cuts = sorted([(self._stamp_offset, 8)] + [(o, 8 * n) for o, n in self._arrays])
        pieces, pos = [], 0
        for offset, length in cuts:
            pieces.append(template[pos:offset])
            pos = offset + length
        pieces.append(template[pos:])
        self._pieces = pieces
        self._stamp_first = cuts[0][0] == self._stamp_offset
        # one struct call per message: fixed pieces as bytes fields between stamp and arrays
        fmt = f"<{len(pieces[0])}siI"
        for k, (_, n) in enumerate(self._arrays):
            fmt += f"{len(pieces[k + 1])}s{n}d"
        self.payload_format = fmt[1:] + f"{len(pieces[-1])}s"      # without the byte order
        self.size = len(template)
        self._struct = struct.Struct("<" + self.payload_format)
        # arrays that follow each other with nothing between (a wrench's force and torque)
        # can also be given as one: pack_flat(stamp, values) with all floats in field order
        self._flat: struct.Struct | None = None
        self.flat_format = ""
        if all(len(piece) == 0 for piece in pieces[2:-1]):
            n = sum(size for _, size in self._arrays)
            self.flat_format = f"{len(pieces[0])}siI{len(pieces[1])}s{n}d{len(pieces[-1])}s"
            self._flat = struct.Struct("<" + self.flat_format)
        if not self._stamp_first or [o for o, _ in cuts[1:]] != [o for o, _ in self._arrays]:
            raise LogError(f"{msgtype}: expected the stamp first and the arrays in field order")

    def _locate_stamp(self, store: Typestore, reference, field: str) -> int:
        probe = _with(reference, field, _stamp(store, 0x5A5A5A5A, 0x3C3C3C3C))
        data = bytes(store.serialize_cdr(probe, self.msgtype))
        offset = data.find(struct.pack("<iI", 0x5A5A5A5A, 0x3C3C3C3C))
        if offset < 0:
            raise LogError(f"cannot locate {field} in {self.msgtype}")
        return offset

    def _locate_array(self, store: Typestore, reference, field: str) -> tuple[int, int]:
        old = _get(reference, field)
        value = np.array([old.x, old.y, old.z]) if hasattr(old, "x") else np.asarray(old, dtype=float)
        marker = np.arange(1, value.size + 1) * 1.2345678912345e-7 + 0.987654321
        probe = _with(reference, field, _like(_get(reference, field), marker))
        data = bytes(store.serialize_cdr(probe, self.msgtype))
        offset = data.find(marker.astype("<f8").tobytes())
        if offset < 0:
            raise LogError(f"cannot locate {field} in {self.msgtype}")
        return offset, value.size

    def pack_flat(self, stamp_ns: int, values: np.ndarray) -> bytes:
        """pack() for a layout whose arrays are contiguous, with all their floats in one array."""
        if self._flat is None:
            raise LogError(f"{self.msgtype}: the arrays are not contiguous; use pack()")
        return self._flat.pack(*self.flat_args(stamp_ns, values))

    def pack(self, stamp_ns: int, *arrays: np.ndarray) -> bytes:
        """The payload with this stamp (ns) and these float64 arrays, in `fields` order."""
        return self._struct.pack(*self.args(stamp_ns, *arrays))

    def args(self, stamp_ns: int, *arrays: np.ndarray) -> list:
        """The values `payload_format` packs, for building several payloads in one call."""
        p = self._pieces
        args: list = [p[0], stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000]
        for k, values in enumerate(arrays):
            args.append(p[k + 1])
            args.extend(values.tolist())
        args.append(p[-1])
        return args

    def flat_args(self, stamp_ns: int, values: np.ndarray) -> list:
        """The values `flat_format` packs (see pack_flat)."""
        p = self._pieces
        return [p[0], stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000, p[1], *values.tolist(), p[-1]]


def _get(msg, dotted: str):
    for part in dotted.split("."):
        msg = getattr(msg, part)
    return msg


def _like(old, values: np.ndarray):
    # wrench fields are Vector3 messages: rebuild them from 3 values
    if hasattr(old, "x"):
        return type(old)(x=float(values[0]), y=float(values[1]), z=float(values[2]))
    return values


def _with(msg, dotted: str, value):
    import dataclasses

    head, _, rest = dotted.partition(".")
    if not rest:
        return dataclasses.replace(msg, **{head: value})
    return dataclasses.replace(msg, **{head: _with(getattr(msg, head), rest, value)})
