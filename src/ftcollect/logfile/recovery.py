"""Recovery of a log cut short (a crash, a killed process, a full disk, a copy cut off):
every complete chunk of the file is copied into a valid MCAP, and what was lost is said,
in frames.

A log is written as NAME.mcap.active with small chunks (format.CHUNK_SIZE, ~4 s of frames
at 100 Hz), so a crash costs at most the chunk that was still in memory. `scan` walks the
file's records up to the first one that is not all there (the cut) and counts what the
complete chunks hold: frames (the messages on /joint_states), the metadata, the end event.
What was lost is known exactly when the end event survived (RECIPE_end says how many frames
the episode recorded); else, when the cut fell inside a chunk whose header is still there,
that chunk's frames are estimated from its time span and the control period; what lay
beyond the cut cannot be known, and the episode's planned frames (its config) bound it.

`recover` writes the salvaged log to a temporary name beside its destination, syncs it,
renames it to NAME.mcap and only then removes NAME.mcap.active, so a crash at any point
loses nothing; run again it changes nothing. The recovered log says it was salvaged: its
MCAP header's library is "ftcollect/VERSION recover" and it carries a RECOVERY_METADATA
record (the source's name and sha256, frames kept and lost). A file that is no MCAP is
refused with what it looks like.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk

from ftcollect import __version__
from ftcollect.errors import EmptyLogError, RecoveryError
from ftcollect.logfile.format import ACTIVE_SUFFIX, LIBRARY_PREFIX, METADATA_NAME
from ftcollect.logfile.mcap_writer import McapWriter
from ftcollect.logfile.reader import describe_non_mcap
from ftcollect.logfile.records import (MAGIC, OP_CHANNEL, OP_CHUNK, OP_FOOTER, OP_HEADER, OP_MESSAGE, OP_METADATA,
                                       OP_SCHEMA, RECORD_HEAD)
from ftcollect.schemas import typestore

RECOVERY_METADATA = "ftcollect_recovery"        # the metadata record a recovered log carries
RECOVER_LIBRARY = f"{LIBRARY_PREFIX}/{__version__} recover"
_FRAME_TOPIC = "/joint_states"


@dataclass
class Salvage:
    """What the complete part of a log holds, and where and how it was cut."""

    source: Path
    size: int                          # bytes of the file
    complete: bool                     # the footer is there: nothing was cut
    frames: int = 0                    # /joint_states messages in complete chunks
    messages: int = 0
    first_ns: int | None = None        # log times of the first and last frame kept
    last_ns: int | None = None
    metadata: dict[str, str] = field(default_factory=dict)     # the ftcollect record, raw strings
    recovered_from: dict[str, str] | None = None               # a recovered log's RECOVERY_METADATA
    library: str = ""                  # the MCAP header's library
    end_event: dict | None = None      # RECIPE_end, when it survived
    cut_at: int | None = None          # byte offset of the first record not all there
    cut_chunk_frames: int | None = None    # frames of the cut chunk, from its header's time span
    bad_chunks: int = 0                # complete chunks that failed their CRC or decompression
    bad_chunk_frames: int = 0          # their frames, from their headers' time spans

    # -- what was lost, in frames ------------------------------------------------------------
    @property
    def period(self) -> float | None:
        """The control period (s), from the metadata."""
        try:
            return float(self.metadata["control_period"])
        except (KeyError, ValueError):
            return None

    @property
    def planned_frames(self) -> int | None:
        """The frames the episode was to record (its config), or None when unknown."""
        return planned_frames(self.metadata)

    @property
    def frames_lost(self) -> int | None:
        """Frames known to be lost: all of them when `lost_exact`, else those of the cut and
        damaged chunks (estimated from their headers); None when nothing is known."""
        if self.complete:
            return self.bad_chunk_frames
        if self.end_event is not None and isinstance(self.end_event.get("frames"), int):
            return max(0, int(self.end_event["frames"]) - self.frames)
        if self.cut_chunk_frames is None and not self.bad_chunks:
            return None
        return (self.cut_chunk_frames or 0) + self.bad_chunk_frames

    @property
    def lost_exact(self) -> bool:
        """frames_lost is all that was lost (the footer or the end event survived)."""
        return (self.complete or self.end_event is not None) and not self.bad_chunks

    @property
    def frames_lost_at_most(self) -> int | None:
        """The bound on the frames lost (or never recorded): planned minus kept."""
        if self.lost_exact:
            return self.frames_lost
        planned = self.planned_frames
        return None if planned is None else max(planned - self.frames, self.frames_lost or 0)

    def kept_text(self) -> str:
        seconds = f" ({self.frames * self.period:.1f} s)" if self.period else ""
        return f"{self.frames:,} frames{seconds}"

    def lost_text(self) -> str:
        """What was lost, as a sentence fragment ("lost about 431 frames ...")."""
        lost, planned, bound = self.frames_lost, self.planned_frames, self.frames_lost_at_most
        damaged = (f"; {self.bad_chunks} damaged chunk(s) (a failed CRC) dropped with their ~"
                   f"{self.bad_chunk_frames:,} frames" if self.bad_chunks else "")
        if self.lost_exact:
            return "nothing lost" if not lost else f"lost {lost:,} frames"
        of_planned = f" (the episode planned {planned:,})" if planned is not None else ""
        if self.cut_chunk_frames is not None:
            text = f"lost about {self.cut_chunk_frames:,} frames in the chunk that was cut"
            if bound is not None and bound > (lost or 0):
                text += f", at most {bound:,} in all{of_planned}"
            return text + damaged
        where = ("the file ends after its last complete chunk: the chunk being written never reached it"
                 if self.cut_at == self.size else
                 f"the file was cut after its last complete chunk, at byte {self.cut_at:,}")
        if bound is not None:
            return f"how many frames were lost is not known ({where}), at most {bound:,}{of_planned}{damaged}"
        return f"how many frames were lost is not known ({where}; no config in its metadata bounds it){damaged}"

    def describe(self) -> str:
        """kept and lost, as one sentence fragment: "kept 1,290 frames (12.9 s); lost ..."."""
        return f"kept {self.kept_text()}; {self.lost_text()}"

    def as_dict(self) -> dict[str, Any]:
        """For a manifest and the RECOVERY_METADATA record."""
        return {"frames_kept": self.frames, "frames_lost": self.frames_lost, "frames_lost_exact": self.lost_exact,
                "frames_lost_at_most": self.frames_lost_at_most, "frames_planned": self.planned_frames,
                "complete": self.complete, "cut_at_byte": self.cut_at,
                "bytes_lost": 0 if self.cut_at is None else self.size - self.cut_at,
                "damaged_chunks": self.bad_chunks, "summary": self.describe()}


def planned_frames(metadata: dict[str, str]) -> int | None:
    """The frames an episode was to record, from its log's ftcollect metadata (raw strings:
    config, episode), or None when they do not say."""
    try:
        config = json.loads(metadata["config"])
        total, per, index = int(config["frames"]), int(config["episode_frames"]), int(metadata["episode"])
    except (KeyError, ValueError, TypeError):
        return None
    planned = min(per, total - index * per)
    return planned if planned > 0 else None


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _read(path: Path) -> bytes:
    if path.is_dir():
        raise RecoveryError(f"{path} is a directory: give one log file, e.g. {path}/NAME.mcap.active")
    try:
        return path.read_bytes()
    except FileNotFoundError as exc:
        raise RecoveryError(f"{path} does not exist") from exc
    except OSError as exc:
        raise RecoveryError(f"cannot read {path}: {exc.strerror}") from exc


def scan(path: str | os.PathLike, writer: McapWriter | None = None, *, data: bytes | None = None) -> Salvage:
    """Walk a (possibly cut) MCAP up to its first incomplete record; with `writer`, copy the
    schemas, channels, metadata and messages of the complete part into it (not finished).
    Raises RecoveryError for a file that is no MCAP or was cut inside its header."""
    src = Path(path)
    raw = _read(src) if data is None else data
    what = describe_non_mcap(raw[:64])
    if what is not None:
        raise RecoveryError(f"{src} {what}")
    head_end = _header_end(raw)
    if head_end is None:
        raise RecoveryError(f"{src} was cut inside its MCAP header ({len(raw)} bytes): there is nothing in it to "
                            "recover; delete it (the episode has to be recorded again)")
    s = Salvage(source=src, size=len(raw), complete=False, library=_library(raw))
    state = _Copy(writer, s)
    pos, n = head_end, len(raw)
    while pos < n:
        if pos + RECORD_HEAD.size > n:
            break
        opcode, length = RECORD_HEAD.unpack_from(raw, pos)
        end = pos + RECORD_HEAD.size + length
        if end > n:
            if opcode == OP_CHUNK and pos + RECORD_HEAD.size + 16 <= n:
                start_ns, end_ns = struct.unpack_from("<QQ", raw, pos + RECORD_HEAD.size)
                s.cut_chunk_frames = state.frames_between(start_ns, end_ns)
            break
        if opcode == OP_FOOTER:
            s.complete = True
            return s
        try:
            state.top(opcode, memoryview(raw)[pos + RECORD_HEAD.size: end], length)
        except (McapError, ValueError, struct.error, KeyError, UnicodeDecodeError, EOFError):
            break                    # a record that does not parse: damage, taken as the cut
        pos = end
    s.cut_at = pos                   # == size: it ends on a record boundary (the chunk in memory was lost)
    return s


def _header_end(raw: bytes) -> int | None:
    """Where the header record ends, or None when the file is cut before it does."""
    at = len(MAGIC)
    if len(raw) < at + RECORD_HEAD.size:
        return None
    opcode, length = RECORD_HEAD.unpack_from(raw, at)
    end = at + RECORD_HEAD.size + length
    return end if opcode == OP_HEADER and end <= len(raw) else None


def _library(raw: bytes) -> str:
    try:
        at = len(MAGIC) + RECORD_HEAD.size
        n = struct.unpack_from("<I", raw, at)[0]
        m = struct.unpack_from("<I", raw, at + 4 + n)[0]
        return raw[at + 8 + n: at + 8 + n + m].decode()
    except (struct.error, UnicodeDecodeError):
        return ""


class _Copy:
    """The records of the complete part: counted into a Salvage, copied into a writer."""

    def __init__(self, writer: McapWriter | None, s: Salvage) -> None:
        self.w, self.s = writer, s
        self.schemas: dict[int, int] = {}
        self.channels: dict[int, int] = {}
        self.topics: dict[int, str] = {}
        self.store: Any = None

    def frames_between(self, start_ns: int, end_ns: int) -> int | None:
        period = self.s.period
        if not period or end_ns < start_ns:
            return None
        return int(round((end_ns - start_ns) / 1e9 / period)) + 1

    def top(self, opcode: int, content: memoryview, length: int) -> None:
        if opcode not in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_METADATA, OP_CHUNK):
            return                   # indexes, statistics, data end: rebuilt by the writer
        stream = ReadDataStream(io.BytesIO(content))
        if opcode == OP_CHUNK:
            chunk = Chunk.read(stream)
            try:
                records = breakup_chunk(chunk, validate_crc=True)
            except (McapError, ValueError, struct.error, EOFError):    # zstd errors are ValueErrors
                self.s.bad_chunks += 1
                self.s.bad_chunk_frames += self.frames_between(chunk.message_start_time, chunk.message_end_time) or 0
                return
            for r in records:
                self.record(r)
            return
        if opcode == OP_SCHEMA:
            self.record(Schema.read(stream))
        elif opcode == OP_CHANNEL:
            self.record(Channel.read(stream))
        elif opcode == OP_MESSAGE:
            self.record(Message.read(stream, length))
        else:
            self.record(Metadata.read(stream))

    def record(self, r: Any) -> None:
        w, s = self.w, self.s
        if isinstance(r, Schema):
            if r.id not in self.schemas:
                self.schemas[r.id] = w.register_schema(r.name, r.encoding, r.data) if w else r.id
        elif isinstance(r, Channel):
            if r.id not in self.channels:
                schema = self.schemas[r.schema_id] if r.schema_id else 0
                self.channels[r.id] = (w.register_channel(r.topic, r.message_encoding, schema, dict(r.metadata))
                                       if w else r.id)
                self.topics[r.id] = r.topic
        elif isinstance(r, Metadata):
            if r.name == RECOVERY_METADATA:      # recovering a recovered log: a new record replaces it
                s.recovered_from = dict(r.metadata)
                return
            if r.name == METADATA_NAME:
                s.metadata = dict(r.metadata)
            if w:
                w.add_metadata(r.name, dict(r.metadata))
        elif isinstance(r, Message):
            topic = self.topics[r.channel_id]
            if w:
                w.add_message(self.channels[r.channel_id], r.log_time, r.data, r.publish_time, r.sequence)
            s.messages += 1
            if topic == _FRAME_TOPIC:
                s.frames += 1
                s.first_ns = r.log_time if s.first_ns is None else min(s.first_ns, r.log_time)
                s.last_ns = r.log_time if s.last_ns is None else max(s.last_ns, r.log_time)
            elif topic == "/events":
                self._event(bytes(r.data))

    def _event(self, data: bytes) -> None:
        if self.store is None:
            self.store = typestore()
        try:
            text = self.store.deserialize_cdr(data, "std_msgs/msg/String").data
            event = json.loads(text)
        except Exception:        # a foreign /events topic, any way malformed: not ours to read
            return
        if isinstance(event, dict) and str(event.get("event", "")).endswith("_end") and "frames" in event:
            self.s.end_event = event


def salvage_bytes(path: str | os.PathLike, data: bytes | None = None) -> tuple[bytes, Salvage]:
    """The complete chunks of a log cut short as a valid MCAP in memory (marked recovered),
    and what was kept and lost. Raises RecoveryError when there is no frame to salvage."""
    src = Path(path)
    raw = _read(src) if data is None else data
    buf = io.BytesIO()
    w = McapWriter(buf, chunk_size=256 * 1024, library=RECOVER_LIBRARY)
    s = scan(src, w, data=raw)
    if s.frames == 0:
        bound = f" (the episode planned {s.planned_frames:,} frames)" if s.planned_frames else ""
        raise EmptyLogError(f"{src} was cut before its first chunk was complete: it holds no frame to recover"
                            f"{bound}; delete it (the episode has to be recorded again)")
    w.add_metadata(RECOVERY_METADATA, {"source": src.name, "source_sha256": sha256_bytes(raw),
                                       "recovered_by": __version__,
                                       **{k: json.dumps(v) if not isinstance(v, str) else v
                                          for k, v in s.as_dict().items()}})
    w.finish()
    return buf.getvalue(), s


def recovered_from(path: str | os.PathLike) -> dict[str, str] | None:
    """A recovered log's RECOVERY_METADATA record, or None (not recovered, or unreadable)."""
    try:
        with open(path, "rb") as f:
            for m in make_reader(f).iter_metadata():
                if m.name == RECOVERY_METADATA:
                    return dict(m.metadata)
    except (OSError, McapError, ValueError, struct.error):
        return None
    return None


Action = Literal["recovered", "renamed", "copied", "already", "complete"]


@dataclass(frozen=True)
class RecoveryReport:
    source: Path
    output: Path
    action: Action     # recovered: salvaged into output; renamed: a complete .active renamed;
                       # copied: a complete log copied to --out; already: output holds it already;
                       # complete: a complete .mcap, nothing to do
    salvage: Salvage | None     # None when the source was gone already
    removed_source: bool = False

    @property
    def complete(self) -> bool:
        return self.salvage is not None and self.salvage.complete

    @property
    def messages(self) -> int:
        return 0 if self.salvage is None else self.salvage.messages

    def text(self) -> str:
        """What was done, as sentences."""
        s, src, out = self.salvage, self.source, self.output
        removed = f"; removed {src.name}" if self.removed_source else ""
        if self.action == "recovered":
            assert s is not None
            kept = (f"; kept {src.name} (with --out the source stays)"
                    if not self.removed_source and src.exists() else "")
            return f"salvaged {src} into {out}: {s.describe()}{removed}{kept}"
        if self.action == "renamed":
            assert s is not None
            return (f"{src} was complete (it has its footer) but never renamed: renamed it to {out.name}; "
                    f"nothing lost ({s.frames:,} frames)")
        if self.action == "copied":
            assert s is not None
            return f"{src} is complete (it has its footer): copied it to {out} ({s.frames:,} frames)"
        if self.action == "complete":
            return f"{src} is complete (it has its footer): nothing to recover"
        if s is None:
            return f"{src} is gone and {out} is there: recovered or closed already; nothing to do"
        return f"{out} already holds the recovered log of {src}: nothing to do{removed}"


def _default_output(src: Path) -> Path | None:
    return src.with_name(src.name[: -len(ACTIVE_SUFFIX)]) if src.name.endswith(ACTIVE_SUFFIX) else None


def recover(path: str | os.PathLike, output: str | os.PathLike | None = None) -> RecoveryReport:
    """Salvage every complete chunk of a log cut short into a valid MCAP.

    NAME.mcap.active goes to NAME.mcap (or `output`): written to a temporary name beside it,
    synced, renamed, and only then (default output only) the .active removed. A complete
    .active is renamed as it is. Run again, or with an output that already holds the
    recovered log, nothing changes (a leftover .active beside its recovered log, left by a
    crash between the rename and the removal, is removed then). Never overwrites; refuses
    a file that is no MCAP, and one cut before its first chunk was complete.
    """
    src = Path(path)
    default = _default_output(src)
    out = Path(output) if output is not None else default
    if not src.exists() and not src.is_symlink():
        if default is not None and output is None and default.is_file():
            return RecoveryReport(src, default, "already", None)
        raise RecoveryError(f"{src} does not exist")
    raw = _read(src)
    s = scan(src, data=raw)
    if out is None:                       # a .mcap (or other name), no --out
        if s.complete:
            return RecoveryReport(src, src, "complete", s)
        raise RecoveryError(f"{src} was cut short but is not an .active log, so recover does not pick a "
                            f"name beside it: pass --out, e.g. --out {src.with_suffix('').name}.recovered.mcap")
    if out.resolve() == src.resolve():
        raise RecoveryError(f"--out {out} is the file being recovered; choose another path")
    finish = output is None               # the default NAME.mcap: the .active goes once it is there
    try:
        return _put(src, out, raw, s, finish)
    except OSError as exc:
        raise RecoveryError(f"cannot write {out} or remove {src}: {exc.strerror}; {src} is as it was unless "
                            f"{out} now holds its recovered log (run recover again to finish)") from exc


def _put(src: Path, out: Path, raw: bytes, s: Salvage, finish: bool) -> RecoveryReport:
    """The recovered log of `src` (bytes `raw`, scanned as `s`) to `out`; with `finish`, the
    source removed once it is there."""
    if out.exists():
        if _holds(out, sha256_bytes(raw), raw):
            if finish:
                src.unlink()
                _sync_dir(src.parent)
            return RecoveryReport(src, out, "already", s, removed_source=finish)
        raise RecoveryError(f"{out} exists and is not the recovered log of {src}; recover never overwrites: "
                            f"pass --out ANOTHER.mcap, or move {out} away")
    if s.complete and not s.bad_chunks:
        if finish:
            _fsync_file(src)
            _rename_new(src, out)
            return RecoveryReport(src, out, "renamed", s, removed_source=True)
        _write_new(out, raw)
        return RecoveryReport(src, out, "copied", s)
    data, s = salvage_bytes(src, raw)
    _write_new(out, data)
    if finish:
        src.unlink()
        _sync_dir(src.parent)
    return RecoveryReport(src, out, "recovered", s, removed_source=finish)


def _holds(out: Path, digest: str, raw: bytes) -> bool:
    """`out` is what recovering `raw` gives: its recovery record names raw's sha256, or it
    is raw itself (a complete log renamed or copied)."""
    meta = recovered_from(out)
    if meta is not None:
        return meta.get("source_sha256") == digest
    try:
        return out.stat().st_size == len(raw) and out.read_bytes() == raw
    except OSError:
        return False


def _write_new(out: Path, data: bytes) -> None:
    """`data` into the new file `out`: a temporary file beside it, synced, renamed."""
    if not out.parent.is_dir():
        raise RecoveryError(f"cannot write {out}: {out.parent} is not a directory")
    tmp = out.with_name(f".{out.name}.{os.getpid()}.part")
    try:
        # O_EXCL: never someone else's file; mode 0o666 less the umask, as a log gets
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except FileExistsError:
        tmp.unlink()                      # our own, from a recover of this process id that died
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        _rename_new(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _rename_new(src: Path, out: Path) -> None:
    """Rename, refusing to replace a file that appeared meanwhile; then sync the directory."""
    try:
        os.link(src, out)           # atomic, and never replaces a file that appeared meanwhile
    except FileExistsError as exc:
        raise RecoveryError(f"{out} appeared while recovering; recover never overwrites: pass --out "
                            "ANOTHER.mcap") from exc
    except OSError:                 # a file system without hard links: check, then rename
        if out.exists():
            raise RecoveryError(f"{out} appeared while recovering; recover never overwrites: pass --out "
                                "ANOTHER.mcap") from None
        os.rename(src, out)
    else:
        os.unlink(src)
    _sync_dir(out.parent)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _sync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return                  # a platform without directory fds: the rename is all there is
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
