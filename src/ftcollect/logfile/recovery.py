"""Recovery of a log cut short (a crash, a killed process, a full disk): every complete
chunk of the file is copied into a valid MCAP, and what was lost is said.

A log is written as NAME.mcap.active with small chunks (format.CHUNK_SIZE, ~4 s of frames
at 100 Hz), so a crash costs at most the chunk that was still in memory.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from ftcollect import __version__
from ftcollect.errors import RecoveryError
from ftcollect.logfile.format import ACTIVE_SUFFIX
from ftcollect.logfile.mcap_writer import McapWriter


@dataclass(frozen=True)
class RecoveryReport:
    source: Path
    output: Path
    messages: int
    bytes_read: int
    bytes_lost: int
    complete: bool     # the source had its footer: nothing was lost


def recover(path: str | os.PathLike, output: str | os.PathLike | None = None) -> RecoveryReport:
    """Salvage every complete chunk of a (truncated) MCAP into a valid file.

    output defaults to the name without `.active` (NAME.mcap), or NAME.recovered.mcap when
    that exists. Schemas, channels, metadata and messages are copied in file order.
    """
    src = Path(path)
    if not src.is_file():
        raise RecoveryError(f"{src} does not exist")
    if output is None:
        base = src.with_name(src.name[: -len(ACTIVE_SUFFIX)]) if src.name.endswith(ACTIVE_SUFFIX) else src
        output = base if base != src and not base.exists() else base.with_suffix(".recovered.mcap")
    out = Path(output)
    if out.exists():
        raise RecoveryError(f"{out} exists; pass another output path")
    size = src.stat().st_size
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    messages = 0
    complete = False
    last_good = 0
    with open(src, "rb") as f, open(out, "xb") as g:
        w = McapWriter(g, chunk_size=256 * 1024, library=f"ftcollect/{__version__} recover")
        reader = StreamReader(f, skip_magic=False)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = w.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel):
                    channels[record.id] = w.register_channel(record.topic, record.message_encoding,
                                                             schemas[record.schema_id], dict(record.metadata))
                elif isinstance(record, Message):
                    w.add_message(channels[record.channel_id], record.log_time, record.data,
                                  record.publish_time, record.sequence)
                    messages += 1
                    last_good = f.tell()
                elif isinstance(record, Metadata):
                    w.add_metadata(record.name, dict(record.metadata))
            complete = True
        except (McapError, struct.error, EOFError):
            pass            # the cut: everything before it is copied; zstd/lz4 errors included
        w.finish()
    return RecoveryReport(source=src, output=out, messages=messages, bytes_read=last_good if not complete else size,
                          bytes_lost=0 if complete else size - last_good, complete=complete)
