"""CDR payloads whose varying parts are scalars scattered through a fixed message.

A viewer's /tf and /markers messages have the same structure every frame (the same frames,
names and arrows); only stamps and a few float64 fields change. `Scattered` serializes the
message once with rosbags, each varying field holding a sentinel, finds where each sentinel
lies, and then packs new values into the fixed bytes between them in one struct call: the
bytes rosbags would give (tested), at a few microseconds instead of a few hundred.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence

from ftcollect.errors import LiveError

Stamp = tuple[int, int]                 # sec, nanosec


def sentinel_double(k: int) -> float:
    return 0.987654321 + (k + 1) * 1.2345678912345e-7


def sentinel_stamp(k: int) -> Stamp:
    return 0x5A5A0000 + k, 0x3C3C0000 + k


class Scattered:
    """`make(doubles, stamps) -> bytes` builds the message with these values in its varying
    fields; it is called once, with sentinels, to find them. pack(doubles, stamps) then gives
    the payload of any values."""

    def __init__(self, make: Callable[[Sequence[float], Sequence[Stamp]], bytes], doubles: int, stamps: int) -> None:
        probe_d = [sentinel_double(k) for k in range(doubles)]
        probe_s = [sentinel_stamp(k) for k in range(stamps)]
        data = make(probe_d, probe_s)
        cuts = []
        for k, v in enumerate(probe_d):
            cuts.append((self._find(data, struct.pack("<d", v), f"double {k}"), "d", k))
        for k, (sec, nsec) in enumerate(probe_s):
            cuts.append((self._find(data, struct.pack("<iI", sec, nsec), f"stamp {k}"), "iI", k))
        cuts.sort()
        fmt, pos, self._pieces, self._order = "<", 0, [], []
        for offset, kind, k in cuts:
            self._pieces.append(data[pos:offset])
            fmt += f"{offset - pos}s{kind}"
            self._order.append((kind, k))
            pos = offset + 8
        self._pieces.append(data[pos:])
        fmt += f"{len(data) - pos}s"
        self._struct = struct.Struct(fmt)
        self.size = len(data)

    @staticmethod
    def _find(data: bytes, pattern: bytes, what: str) -> int:
        offset = data.find(pattern)
        if offset < 0 or data.find(pattern, offset + 1) >= 0:
            raise LiveError(f"the {what} of a viewer message is not found once in its bytes")
        return offset

    def pack(self, doubles: Sequence[float], stamps: Sequence[Stamp]) -> bytes:
        args: list = []
        for piece, (kind, k) in zip(self._pieces, self._order):
            args.append(piece)
            if kind == "d":
                args.append(doubles[k])
            else:
                args.extend(stamps[k])
        args.append(self._pieces[-1])
        return self._struct.pack(*args)
