"""MCAP's records as bytes: opcodes, the layouts ftcollect writes and reads directly, and the
two reads that need no full parser (a file's header, one chunk's records).

Everything else that knows MCAP's byte layout builds on these: the writer
(mcap_writer.py), the fast reader (reader.py) and the header test of `is_ftcollect_log`
(format.py). The layouts are those of the MCAP specification (mcap.dev/spec): every record
is opcode (uint8), content length (uint64 LE), content.
"""

from __future__ import annotations

import struct
from typing import BinaryIO

import numpy as np
import zstandard

from ftcollect.errors import LogError

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA = 0x07, 0x08, 0x0B, 0x0C
OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0D, 0x0E, 0x0F

RECORD_HEAD = struct.Struct("<BQ")                  # opcode, content length
# a message record: opcode, length, channel id (u16), sequence (u32), log time, publish time
# (u64 each), then the payload
MESSAGE_HEADER = "BQHIQQ"
MESSAGE = struct.Struct("<" + MESSAGE_HEADER)
MESSAGE_FIXED = 2 + 4 + 8 + 8                        # content bytes before the payload
MESSAGE_RECORD_OVERHEAD = MESSAGE.size               # record bytes before the payload (31)
MESSAGE_LENGTH_OFFSET = 1                            # where the content length sits in the record


def string(s: str) -> bytes:
    """An MCAP string: uint32 length, UTF-8 bytes."""
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def string_map(m: dict[str, str]) -> bytes:
    """An MCAP map<string, string>, keys sorted: uint32 byte length, then the pairs."""
    body = b"".join(string(k) + string(v) for k, v in sorted(m.items()))
    return struct.pack("<I", len(body)) + body


def record(opcode: int, content: bytes) -> bytes:
    return RECORD_HEAD.pack(opcode, len(content)) + content


def read_header(f: BinaryIO) -> tuple[str, str] | None:
    """(profile, library) of the header record at the start of `f`, or None when the file
    does not start with MCAP's magic and a header."""
    head = f.read(len(MAGIC) + RECORD_HEAD.size)
    if len(head) < len(MAGIC) + RECORD_HEAD.size or head[:len(MAGIC)] != MAGIC:
        return None
    opcode, length = RECORD_HEAD.unpack_from(head, len(MAGIC))
    if opcode != OP_HEADER or length > 1 << 16:
        return None
    content = f.read(length)
    try:
        n = struct.unpack_from("<I", content, 0)[0]
        profile = content[4:4 + n].decode()
        m = struct.unpack_from("<I", content, 4 + n)[0]
        library = content[8 + n:8 + n + m].decode()
    except (struct.error, UnicodeDecodeError):
        return None
    return profile, library


def read_chunk_records(f: BinaryIO, offset: int, dctx: zstandard.ZstdDecompressor) -> np.ndarray:
    """The records of the chunk record at `offset`, decompressed, as uint8."""
    f.seek(offset)
    head = f.read(RECORD_HEAD.size)
    if len(head) < RECORD_HEAD.size or head[0] != OP_CHUNK:
        raise LogError("a chunk index points at no chunk; the file is damaged: run ftcollect recover")
    content = f.read(RECORD_HEAD.unpack(head)[1])
    # chunk: start time, end time, uncompressed size (u64 each), uncompressed crc (u32),
    # compression (string), records (uint64 length + bytes)
    usize = struct.unpack_from("<Q", content, 16)[0]
    clen = struct.unpack_from("<I", content, 28)[0]
    compression = content[32:32 + clen].decode()
    pos = 32 + clen
    rlen = struct.unpack_from("<Q", content, pos)[0]
    records = content[pos + 8: pos + 8 + rlen]
    if compression == "zstd":
        records = dctx.decompress(records, max_output_size=usize)
    elif compression:
        raise LogError(f"chunk compression {compression!r} is not supported by the fast reader; "
                       "ftcollect writes zstd")
    return np.frombuffer(records, dtype=np.uint8)


def read_message_index(f: BinaryIO, offset: int) -> np.ndarray:
    """The (log time, offset in the chunk's records) pairs, (k, 2) uint64, of the message
    index record at `offset`."""
    f.seek(offset)
    head = f.read(RECORD_HEAD.size)
    body = f.read(RECORD_HEAD.unpack(head)[1])
    # channel id (u16), then the pairs as an array: uint32 byte length, 16 bytes a pair
    n = struct.unpack_from("<I", body, 2)[0] // 16
    return np.frombuffer(body, dtype="<u8", count=2 * n, offset=6).reshape(n, 2)
