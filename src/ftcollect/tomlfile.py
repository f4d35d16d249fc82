"""TOML files into dataclasses, for every file ftcollect reads (scenes, IK classes, robot
parameters, bag mappings): one reader, one check of the keys, the same messages.

Each file's own module says what its keys mean; these only say, in the caller's error
class, which keys are unknown or missing and which are known.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
from collections.abc import Collection, Mapping
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any, TypeVar

from ftcollect.errors import FtcollectError

T = TypeVar("T")


def read_toml(path: str | os.PathLike | Traversable, error: type[FtcollectError], what: str) -> dict[str, Any]:
    """The tables of a TOML file; an unreadable or malformed file raises `error`, naming the
    file as `what` (e.g. "scene file")."""
    source = path if isinstance(path, (Path, Traversable)) else Path(path)
    try:
        text = source.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror}") from exc
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{what} {path} is not valid TOML: {exc}") from exc


def check_keys(raw: Mapping[str, Any], known: Collection[str], error: type[FtcollectError], where: str, *,
               required: Collection[str] = ()) -> None:
    """Refuse a table with keys not in `known`, or without every key of `required`."""
    unknown = sorted(set(raw) - set(known))
    missing = sorted(set(required) - set(raw))
    if unknown or missing:
        parts = ([f"unknown keys {unknown}"] if unknown else []) + ([f"missing keys {missing}"] if missing else [])
        raise error(f"{where}: {', '.join(parts)}; known keys: {sorted(known)}")


def from_table(kind: type[T], raw: Mapping[str, Any], error: type[FtcollectError], where: str) -> T:
    """A dataclass of `kind` from a table of its fields (TOML arrays become tuples)."""
    check_keys(raw, {f.name for f in dataclasses.fields(kind)}, error, where)  # type: ignore[arg-type]
    return kind(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()})
