"""The layering DESIGN.md draws, held by the imports themselves; and the types."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import ftcollect

SRC = Path(ftcollect.__file__).parent

# package -> packages it must never import
FORBIDDEN = {
    "robots": {"sim", "planners", "collect", "datasets", "train", "cli", "click", "torch"},
    "planners": {"sim", "collect", "datasets", "train", "cli", "click", "torch"},
    "sim": {"planners", "collect", "datasets", "train", "cli", "click", "torch"},
    "robot": {"sim", "click", "torch"},
    "collect": {"sim", "datasets", "train", "cli", "click", "torch"},
    "control": {"sim", "collect", "datasets", "train", "cli", "click", "torch"},
    "schemas": {"sim", "collect", "planners", "control", "cli", "click", "torch"},
    "datasets": {"sim", "collect", "control", "train", "cli", "click", "torch"},
    "logfile": {"sim", "collect", "datasets", "planners", "control", "train", "cli", "click", "torch"},
    "train": {"sim", "collect", "control", "planners", "cli", "click"},
    "estimators": {"sim", "collect", "control", "planners", "train", "cli", "click"},
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    out = set()
    for name in names:
        parts = name.split(".")
        out.add(parts[1] if parts[0] == "ftcollect" and len(parts) > 1 else parts[0])
    return out


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_dependencies_run_one_way(package):
    files = [SRC / f"{package}.py"] if (SRC / f"{package}.py").exists() else sorted((SRC / package).rglob("*.py"))
    assert files
    for f in files:
        bad = _imports(f) & FORBIDDEN[package]
        assert not bad, f"{f.relative_to(SRC)} imports {sorted(bad)}"


def test_package_is_type_clean():
    root = SRC.parent.parent
    if not (root / "pyproject.toml").exists():
        pytest.skip("ftcollect is not installed from a source checkout")
    result = subprocess.run([sys.executable, "-m", "mypy", "--no-error-summary"], cwd=root,
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
