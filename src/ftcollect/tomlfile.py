"""TOML files into dataclasses, for every file ftcollect reads (scenes, IK classes, robot
parameters, bag mappings): one reader, one check of the keys, the same messages.

Each file's own module says what its keys mean; these only say, in the caller's error
class, which keys are unknown or missing and which are known.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
import types
import typing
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
    """A dataclass of `kind` from a table of its fields (TOML arrays become tuples, integers
    given for a float become floats), each value checked against its field's type: a value
    of another type raises `error` naming the key, what it got and what it needs."""
    check_keys(raw, {f.name for f in dataclasses.fields(kind)}, error, where)  # type: ignore[arg-type]
    hints = typing.get_type_hints(kind)
    return kind(**{k: _checked(k, v, hints.get(k, Any), error, where) for k, v in raw.items()})


def _checked(key: str, value: Any, hint: Any, error: type[FtcollectError], where: str) -> Any:
    ok, out = _conforms(value, hint)
    if not ok:
        raise error(f"{where}: {key} = {value!r} ({_toml_type(value)}) must be {_describe(hint)}")
    return out


def _conforms(value: Any, hint: Any) -> tuple[bool, Any]:
    """(whether value is of type hint, the value as the field holds it)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any or isinstance(hint, TypeVar):
        return True, tuple(value) if isinstance(value, list) else value
    if hint is float:
        return (isinstance(value, (int, float)) and not isinstance(value, bool)), float(value) \
            if isinstance(value, (int, float)) and not isinstance(value, bool) else value
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool), value
    if hint in (str, bool):
        return isinstance(value, hint), value
    if origin is typing.Literal:           # the dataclass's own check says what each choice means
        return True, value
    if origin in (typing.Union, types.UnionType):
        for a in args:
            ok, out = _conforms(value, a)
            if ok:
                return True, out
        return False, value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            return False, value
        items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        if len(items) != len(value):
            return False, value
        checked = [_conforms(v, a) for v, a in zip(value, items)]
        return all(ok for ok, _ in checked), tuple(out for _, out in checked)
    if hint is type(None):
        return value is None, value
    return True, tuple(value) if isinstance(value, list) else value      # a type these tables do not check


def _describe(hint: Any) -> str:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is float:
        return "a number"
    if hint is int:
        return "an integer"
    if hint is str:
        return "a string (in quotes)"
    if hint is bool:
        return "true or false"
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in args if a is not type(None))
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"an array of {_plural(args[0])}"
        if len(set(args)) == 1:
            return f"an array of {len(args)} {_plural(args[0])}"
        return f"an array of {len(args)}: " + ", ".join(_describe(a) for a in args)
    return getattr(hint, "__name__", str(hint))


def _plural(hint: Any) -> str:
    return {float: "numbers", int: "integers", str: "strings", bool: "booleans"}.get(hint, _describe(hint))


def _toml_type(value: Any) -> str:
    for t, name in ((bool, "a boolean"), (int, "an integer"), (float, "a number"), (str, "a string"),
                    ((list, tuple), "an array"), (dict, "a table")):
        if isinstance(value, t):
            return name
    return type(value).__name__
