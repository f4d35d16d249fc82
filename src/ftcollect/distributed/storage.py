"""Where a distributed run's logs go: `Destination`, a directory every node sees (a shared
file system: a path, or file:///PATH) or an object store URL that fsspec opens (s3://,
gs://, az://, … with the file system's own package installed: s3fs, gcsfs, adlfs).

A task writes its episode in a staging directory of its own node (`staging`), where the
log is crash-safe as ever (NAME.mcap.active, renamed when closed), and only a closed log is
published (`publish`): on a file system copied to a hidden `.NAME.mcap.part-ID` beside its
final name, synced and renamed, so that a log is under its final name whole or not at all;
to an object store uploaded under its final name, where an object appears only once its
upload completes. A task killed mid-episode leaves its staging directory, which the task's
next run on that node removes (`staging` is the same directory for the same episode), and
at most a `.part-ID` file in the destination, which the driver removes when the run ends
(`sweep`).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ftcollect.errors import ExecutorError, LogError

ACTIVE = ".active"         # a log being written (logfile/format.py's ACTIVE_SUFFIX)


def _filesystem(where: str) -> tuple[Any, str]:
    try:
        from fsspec.core import url_to_fs
    except ImportError as exc:
        raise ExecutorError("an output URL needs fsspec: pip install 'ftcollect[ray]'") from exc
    try:
        return url_to_fs(where)
    except (ImportError, ValueError) as exc:
        protocol = where.split("://", 1)[0]
        raise ExecutorError(f"--out {where}: fsspec cannot open {protocol}:// ({exc}); install its file system "
                            f"(s3fs for s3://, gcsfs for gs://, adlfs for az://) on every node, or give a "
                            f"shared directory") from exc


class Destination:
    """A run's output, `where`: a directory (made absolute: every node resolves it alike) or
    an fsspec URL."""

    def __init__(self, where: str | Path) -> None:
        text = str(where)
        if "://" not in text:
            text = os.path.abspath(text)
        self.fs, root = _filesystem(text)
        self.root = root.rstrip("/") or "/"
        from fsspec.implementations.local import LocalFileSystem
        self.local = isinstance(self.fs, LocalFileSystem)
        self.url = text

    def location(self, name: str) -> Path | str:
        """Where the file `name` is: a Path on a file system, the URL on an object store."""
        return Path(self.root) / name if self.local else self.fs.unstrip_protocol(f"{self.root}/{name}")

    def check(self, names: Sequence[str]) -> None:
        """The destination can be written and none of the logs `names` exists yet."""
        probe = f"{self.root}/.ftcollect_write_test-{uuid.uuid4().hex}"
        try:
            self.fs.makedirs(self.root, exist_ok=True)
            self.fs.pipe_file(probe, b"")
            self.fs.rm_file(probe)
        except (OSError, PermissionError) as exc:
            raise LogError(f"cannot write to {self.url}: {exc}; choose a writable --out") from exc
        for n in names:
            for candidate in (n, n + ACTIVE):
                if self.fs.exists(f"{self.root}/{candidate}"):
                    raise LogError(f"{self.location(candidate)} exists; logs are never overwritten: choose another "
                                   "--out or --seed")

    def staging(self, name: str) -> Path:
        """An empty directory on this node for the episode `name` to be written in: the same
        one for the same destination and episode, emptied first (a killed run's leftovers)."""
        key = hashlib.sha1(self.url.encode()).hexdigest()[:12]
        d = Path(tempfile.gettempdir()) / "ftcollect-staging" / key / name
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        return d

    def publish(self, local: Path, name: str) -> Path | str:
        """The closed log `local` under its final `name`, whole or not at all; its location."""
        final = f"{self.root}/{name}"
        if self.local:
            part = f"{self.root}/.{name}.part-{uuid.uuid4().hex}"
            with open(local, "rb") as src, open(part, "wb") as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
                dst.flush()
                os.fsync(dst.fileno())
            os.replace(part, final)   # a run again after a publish it never reported: the same bytes
        else:
            self.fs.put_file(str(local), final)
        return self.location(name)

    def sweep(self, names: Sequence[str]) -> int:
        """Remove the `.NAME.part-ID` files a killed publish left of the logs `names`; how many."""
        if not self.local:
            return 0                  # an upload cut short leaves no object
        wanted = {f".{n}.part-" for n in names}
        removed = 0
        for entry in os.scandir(self.root):
            if entry.name.startswith(".") and ".part-" in entry.name and \
                    entry.name[:entry.name.index(".part-") + 6] in wanted:
                os.unlink(entry.path)
                removed += 1
        return removed
