"""Where every benchmark writes what it measured: its own section of benchmarks/RESULTS.md,
replaced on each run, with the machine, the date, the commit and the command beside the
figures. README's headline table points there.

    from results import record
    record("bench_sim", ["| episode | ... |", ...])
"""

from __future__ import annotations

import datetime
import importlib.metadata
import os
import platform
import re
import shlex
import subprocess
import sys
from pathlib import Path

RESULTS = Path(__file__).with_name("RESULTS.md")
HEAD = """# Benchmark results

Each section is written by the benchmark it names (`benchmarks/results.py`), the last time
it ran: the machine, the date, the commit and the command, then what it measured. Figures
from different sections may come from different days and machines; compare figures only
within one section, or with `benchmarks/side_by_side.py`, which runs two commits
alternately in one run.
"""


def machine() -> str:
    """CPU model, cores, Python and the libraries whose speed the figures depend on."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    libs = []
    for name in ("mujoco", "numpy", "pin", "torch", "onnxruntime"):
        try:
            libs.append(f"{name} {importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.machine()}; Python {platform.python_version()}, {', '.join(libs)}"


def commit() -> str:
    """The commit measured: HEAD, "-dirty" when the code (src/, the benchmark scripts)
    differs from it; documents, RESULTS.md included, do not count."""
    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              check=True).stdout.strip()
        changed = subprocess.run(["git", "status", "--porcelain", "--", "src", "benchmarks/*.py"], cwd=root,
                                 capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("-dirty" if changed else "")


def record(name: str, lines: list[str], command: str | None = None) -> None:
    """Replace the section `name` of RESULTS.md with `lines` (markdown) under a header that
    says where, when and how they were measured."""
    if os.environ.get("FTCOLLECT_BENCH_NO_RECORD"):
        return
    command = command or "python " + " ".join(shlex.quote(a) for a in [f"benchmarks/{Path(sys.argv[0]).name}",
                                                                         *sys.argv[1:]])
    when = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    body = "\n".join([f"## {name}", "", f"`{command}`", "",
                      f"Measured {when} at commit {commit()} on {machine()}.", "", *lines, ""])
    text = RESULTS.read_text() if RESULTS.exists() else HEAD
    sections = re.split(r"(?m)^(?=## )", text)
    head, rest = sections[0], sections[1:]
    kept = [s for s in rest if not s.startswith(f"## {name}\n")]
    merged = sorted(kept + [body + "\n"], key=lambda s: s.split("\n", 1)[0])
    RESULTS.write_text(head.rstrip() + "\n\n" + "".join(s.rstrip() + "\n\n" for s in merged).rstrip() + "\n")
    print(f"wrote the {name} section of {RESULTS}")


class Report:
    """Print a benchmark's lines as it goes and keep them: save() records them, as printed,
    in the benchmark's section of RESULTS.md."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.lines: list[str] = []

    def print(self, text: str = "", **kwargs: object) -> None:
        print(text, flush=True)
        self.lines.extend(text.split("\n"))

    def save(self, notes: list[str] | None = None) -> None:
        body = ["```", *self.lines, "```"]
        record(self.name, body + ([""] + notes if notes else []))
