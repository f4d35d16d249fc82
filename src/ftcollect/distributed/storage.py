"""Where a distributed run's logs go: `Destination`, a directory every node sees (a shared
file system: a path, or file:///PATH) or an object store URL that fsspec opens (s3://,
gs://, az://, … with the file system's own package installed: s3fs, gcsfs, adlfs).

A task writes its episode in a staging directory (`staging`), where the log is crash-safe
as ever (NAME.mcap.active, renamed when closed), and only a closed log is published
(`publish`), so that a log is under its final name whole or not at all. On a file system
the staging directory is a hidden `.ftcollect-staging/` in the destination, and publishing
is a rename (no copy: the same file system); to an object store, the staging directory is
on the worker's node and publishing one upload under the final name, where an object
appears only once its upload completes. A task killed mid-episode leaves its staging
directory, which the task's next run removes (the same directory for the same episode on
a file system; on the same node for an object store), and which the driver removes when
the run ends (`sweep`).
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
STAGING = ".ftcollect-staging"      # a file-system destination's directory of the logs being written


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
        """An empty directory for the episode `name` to be written in: the same one for the
        same destination and episode, emptied first (a killed run's leftovers)."""
        if self.local:
            d = Path(self.root) / STAGING / name
        else:
            key = hashlib.sha1(self.url.encode()).hexdigest()[:12]
            d = Path(tempfile.gettempdir()) / "ftcollect-staging" / key / name
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        return d

    def publish(self, local: Path, name: str) -> Path | str:
        """The closed log `local` (in its staging directory) under its final `name`; its
        location. A task run again after a publish it never reported writes the same bytes."""
        if self.local:
            os.replace(local, Path(self.root) / name)
        else:
            self.fs.put_file(str(local), f"{self.root}/{name}")
        return self.location(name)

    def sweep(self, names: Sequence[str]) -> None:
        """Remove what killed tasks left of the logs `names` in the staging directory (and
        the directory, once empty)."""
        if not self.local:
            return                    # on the workers' nodes: each task's next run empties its own
        staging = Path(self.root) / STAGING
        for n in names:
            shutil.rmtree(staging / n, ignore_errors=True)
        try:
            staging.rmdir()
        except OSError:
            pass                      # not there, or another run's episodes are in it
