"""The harness of the table-driven bad-input tests (test_bad_input_*.py): a command run on a
prepared directory must exit with the expected status, say what is wrong and what to do,
print no traceback, and leave every file that was there as it was (nothing lost, nothing
overwritten), creating only what the case allows.

A case's arguments are formatted with {d}, the case's directory."""

from __future__ import annotations

import fnmatch
import hashlib
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from click.testing import CliRunner

from ftcollect.cli import main


@dataclass(frozen=True)
class Case:
    id: str
    args: tuple[str, ...]
    says: str                                   # a regex the output must match (case-insensitive)
    code: int = 1
    setup: Callable[[Path], None] | None = None
    creates: tuple[str, ...] = ()               # globs (relative to {d}) the command may create
    removes: tuple[str, ...] = ()               # globs of files it may remove (e.g. a recovered .active)
    changes: tuple[str, ...] = ()               # globs of files it may change
    check: Callable[[Path, str], None] | None = None   # more assertions on (dir, output)
    env: dict[str, str] = field(default_factory=dict)


def snapshot(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _matches(name: str, globs: tuple[str, ...]) -> bool:
    return any(fnmatch.fnmatch(name, g) for g in globs)


def run_case(case: Case, d: Path) -> str:
    """Run `case` in directory `d`; returns the output (stdout and stderr together)."""
    d.mkdir(parents=True, exist_ok=True)
    if case.setup:
        case.setup(d)
    before = snapshot(d)
    args = [a.format(d=d) for a in case.args]
    result = CliRunner().invoke(main, args, env=case.env or None)
    out = result.output
    where = f"ftcollect {' '.join(args)} ->\n{out}"
    assert "Traceback" not in out, where
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise AssertionError(f"{where}\nraised {type(result.exception).__name__}: {result.exception}") \
            from result.exception
    assert result.exit_code == case.code, f"exit {result.exit_code}, wanted {case.code}: {where}"
    assert re.search(case.says, out, re.IGNORECASE | re.DOTALL), f"wanted /{case.says}/ in: {where}"
    after = snapshot(d)
    for name, digest in before.items():
        if name not in after:
            assert _matches(name, case.removes), f"{name} was removed: {where}"
        elif after[name] != digest:
            assert _matches(name, case.changes), f"{name} was changed: {where}"
    for name in after.keys() - before.keys():
        assert _matches(name, case.creates), f"{name} was created: {where}"
    if case.check:
        case.check(d, out)
    return out
