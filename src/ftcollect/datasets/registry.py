"""Registries of releases: list, verify, publish.

A registry is a directory of <name>/<version>/ releases. `verify` recomputes every file's
sha256 against the manifest, checks each Parquet file's schema and row count; `publish`
copies a release into another registry and verifies the copy before it becomes visible.
`read_verified` maps one file of a release and checks its sha256 while the caller parses
it (what the training commands do with each file they read).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ftcollect.datasets.release import SPLITS, sha256_of
from ftcollect.errors import ReleaseError
from ftcollect.schemas.frames import SCHEMAS


@dataclass(frozen=True)
class ReleaseInfo:
    path: Path
    name: str
    version: str
    frames: dict[str, dict[str, int]]
    format_version: str


def read_manifest(release: str | Path) -> dict:
    path = Path(release) / "manifest.json"
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise ReleaseError(f"{release} is not a release: cannot read {path.name} ({exc.strerror})") from exc
    except json.JSONDecodeError as exc:
        raise ReleaseError(f"{path} is not valid JSON: {exc}") from exc


def read_verified(release: str | Path, rel: str, manifest: dict | None = None,
                  hasher: Executor | None = None) -> tuple[pa.Buffer, Callable[[], None]]:
    """The file `rel` of a release (a path inside it, as the manifest lists it) mapped into
    memory, and `check()`, which raises a ReleaseError naming the file when its sha256
    differs from the manifest's. The sha256 is computed in `hasher` (a thread: hashlib
    releases the GIL) while the caller parses the buffer, or at once without one; call
    `check()` before using anything read from it. A file missing or not in the manifest
    is refused at once."""
    root = Path(release)
    m = manifest if manifest is not None else read_manifest(root)
    expected = m.get("files", {}).get(rel)
    what_to_do = (f"download or publish the release again (`ftcollect datasets verify {root}` lists "
                  "every problem), or pass --no-verify to read it as it is")
    if expected is None:
        raise ReleaseError(f"{root / rel} is not in {root}/manifest.json, so its checksum cannot be "
                           f"checked; {what_to_do}")
    try:
        buffer = pa.memory_map(str(root / rel)).read_buffer()
    except OSError as exc:
        raise ReleaseError(f"{root / rel} cannot be read ({exc}); {what_to_do}") from exc

    def digest() -> str:
        return hashlib.sha256(memoryview(buffer)).hexdigest()

    future = hasher.submit(digest) if hasher is not None else None
    actual = digest() if future is None else None

    def check() -> None:
        if (future.result() if future is not None else actual) != expected:
            raise ReleaseError(f"{root / rel} is damaged: its sha256 differs from the manifest's; {what_to_do}")
    return buffer, check


def list_releases(registry: str | Path) -> list[ReleaseInfo]:
    """Every <name>/<version> with a manifest, sorted by name and version."""
    root = Path(registry)
    if not root.is_dir():
        raise ReleaseError(f"registry {root} is not a directory")
    out = []
    for manifest in sorted(root.glob("*/*/manifest.json")):
        m = json.loads(manifest.read_text())
        out.append(ReleaseInfo(manifest.parent, m["name"], m["version"], m["frames"], m["format_version"]))
    return sorted(out, key=lambda r: (r.name, tuple(int(x) for x in r.version.split("."))))


def verify(release: str | Path) -> list[str]:
    """The problems found (empty when the release is intact): checksums, schema, counts."""
    root = Path(release)
    m = read_manifest(root)
    problems = []
    schema = SCHEMAS.get(str(m.get("format_version")))
    if schema is None:
        problems.append(f"frame format {m.get('format_version')} (this ftcollect reads {', '.join(SCHEMAS)})")
    for rel, digest in sorted(m.get("files", {}).items()):
        f = root / rel
        if not f.is_file():
            problems.append(f"{rel}: missing")
        elif sha256_of(f) != digest:
            problems.append(f"{rel}: checksum differs from the manifest")
    listed = set(m.get("files", {})) | {"manifest.json"}
    for f in sorted(root.rglob("*")):
        if f.is_file() and str(f.relative_to(root)) not in listed:
            problems.append(f"{f.relative_to(root)}: not in the manifest")
    for config, splits in m.get("frames", {}).items():
        for split, n in splits.items():
            f = root / "data" / config / f"{split}-00000-of-00001.parquet"
            if not f.is_file() or split not in SPLITS:
                continue
            try:
                meta = pq.ParquetFile(f)
            except (pa.ArrowInvalid, OSError) as exc:
                problems.append(f"{f.relative_to(root)}: not readable as Parquet ({exc})")
                continue
            if schema is not None and not meta.schema_arrow.equals(schema, check_metadata=False):
                problems.append(f"{f.relative_to(root)}: schema differs from frame format {m.get('format_version')}")
            if meta.metadata.num_rows != n:
                problems.append(f"{f.relative_to(root)}: {meta.metadata.num_rows} rows, manifest says {n}")
    return problems


def publish(release: str | Path, registry: str | Path) -> Path:
    """Copy a verified release to <registry>/<name>/<version>, verified again there."""
    src = Path(release)
    problems = verify(src)
    if problems:
        raise ReleaseError(f"{src} does not verify: " + "; ".join(problems))
    m = read_manifest(src)
    if str(registry).startswith("hf://"):
        return _publish_hub(src, str(registry)[len("hf://"):], m)
    final = Path(registry) / m["name"] / m["version"]
    if final.exists():
        raise ReleaseError(f"{final} exists; a published version never changes")
    tmp = final.parent / f".{m['version']}.publish-{os.getpid()}"
    final.parent.mkdir(parents=True, exist_ok=True)
    try:
        shutil.copytree(src, tmp)
        problems = verify(tmp)
        if problems:
            raise ReleaseError(f"the copy in {tmp} does not verify: " + "; ".join(problems))
        os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def _publish_hub(src: Path, repo_id: str, manifest: dict) -> Path:
    """Upload the release as a dataset repository and tag the commit v<version>. Needs the
    `hub` extra (huggingface_hub) and a token (HF_TOKEN or `huggingface-cli login`)."""
    if repo_id.count("/") != 1:
        raise ReleaseError(f"hf://{repo_id}: give the Hub repository as hf://ORG/NAME")
    try:
        from huggingface_hub import HfApi
    except ImportError as exc:
        raise ReleaseError("publishing to the Hugging Face Hub needs huggingface_hub: "
                           "pip install 'ftcollect[hub]'") from exc
    api = HfApi()
    tag = f"v{manifest['version']}"
    try:
        api.create_repo(repo_id, repo_type="dataset", exist_ok=True)
        if any(t.name == tag for t in api.list_repo_refs(repo_id, repo_type="dataset").tags):
            raise ReleaseError(f"hf://{repo_id} already has {tag}; a published version never changes")
        commit = api.upload_folder(folder_path=str(src), repo_id=repo_id, repo_type="dataset",
                                   commit_message=f"{manifest['name']} {manifest['version']} (ftcollect)")
        api.create_tag(repo_id, tag=tag, revision=commit.oid, repo_type="dataset")
    except ReleaseError:
        raise
    except Exception as exc:  # network, authentication, permissions: say which and stop
        raise ReleaseError(f"publishing to hf://{repo_id} failed: {exc}") from exc
    return Path(f"hf://{repo_id}@{tag}")
