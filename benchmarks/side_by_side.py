"""Run one benchmark at two commits, alternately, in one run: what a change costs or saves,
on a shared, noisy machine.

    python benchmarks/side_by_side.py --base REV [--runs 3] BENCH.py [BENCH ARGS...]

The base commit is checked out into a temporary git worktree; each round runs the
benchmark there and here (this working tree), in alternating order, each with its own
source tree first on PYTHONPATH and its own copy of the benchmark script (or, with
--same-script, this tree's copy at both: a benchmark newer than the base commit that only
uses an API both have, such as bench_instructions.py). Every output line
with a real-time factor ("123x"), a rate ("12,345 frames/s") or a count
("1,013,103 instructions/frame") is a figure, named by the
text before its first colon; the table gives each figure's median at both commits and
their ratio, and goes to the side_by_side section of RESULTS.md.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

from results import commit, record

ROOT = Path(__file__).resolve().parent.parent
FIGURE = re.compile(r"(\d[\d,]*(?:\.\d+)?)\s*(x\b|frames/s|instructions/frame)")


def figures(output: str) -> dict[str, float]:
    """{label: the line's first figure} for every line that has one."""
    found = {}
    for line in output.splitlines():
        m = FIGURE.search(line)
        if m and ":" in line[:m.start()]:
            label = " ".join(line[:line.index(":")].split())
            found.setdefault(label, float(m.group(1).replace(",", "")))
    return found


def run(tree: Path, bench: list[str], script_tree: Path) -> dict[str, float]:
    # the runs' own sections of RESULTS.md are not written: this script writes the comparison
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "FTCOLLECT_BENCH_NO_RECORD": "1"}
    out = subprocess.run([sys.executable, str(script_tree / "benchmarks" / bench[0]), *bench[1:]], cwd=tree,
                         env=env, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"{bench[0]} failed in {tree}:\n{out.stderr[-3000:]}")
    return figures(out.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="the commit to compare with (e.g. HEAD~3, a hash)")
    ap.add_argument("--runs", type=int, default=3, help="rounds; each runs the benchmark at both commits")
    ap.add_argument("--same-script", action="store_true",
                    help="run this tree's copy of the benchmark at both commits (one that only uses an API both have)")
    ap.add_argument("bench", nargs=argparse.REMAINDER, help="the benchmark script and its arguments")
    args = ap.parse_args()
    if not args.bench:
        ap.error("name the benchmark script, e.g. bench_sim.py --seconds 30")
    base = subprocess.run(["git", "rev-parse", "--short", args.base], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()
    head = commit()
    values: dict[str, dict[str, list[float]]] = {"base": defaultdict(list), "head": defaultdict(list)}
    with tempfile.TemporaryDirectory() as tmp:
        worktree = Path(tmp) / "base"
        subprocess.run(["git", "worktree", "add", "--detach", str(worktree), base], cwd=ROOT, check=True,
                       capture_output=True)
        try:
            for k in range(args.runs):
                order = [("base", worktree), ("head", ROOT)] if k % 2 == 0 else [("head", ROOT), ("base", worktree)]
                for name, tree in order:
                    for label, v in run(tree, args.bench, ROOT if args.same_script else tree).items():
                        values[name][label].append(v)
                    print(f"round {k + 1}/{args.runs}: {name} done", flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(worktree)], cwd=ROOT, capture_output=True)
    labels = [lab for lab in values["head"] if lab in values["base"]]
    lines = [f"{args.runs} round(s), each running the benchmark at {base} (base) and at {head}, in alternating "
             "order: medians, and the range of the runs.", "",
             f"| figure | {base} | {head} | {head} / {base} | {base} runs | {head} runs |", "|---|---:|---:|---:|---:|---:|"]

    def spread(v: list[float]) -> str:
        return f"{min(v):,.1f} – {max(v):,.1f}" if len(v) > 1 else ""

    for label in labels:
        bv, hv = values["base"][label], values["head"][label]
        b, h = statistics.median(bv), statistics.median(hv)
        lines.append(f"| {label} | {b:,.1f} | {h:,.1f} | {h / b:.3f} | {spread(bv)} | {spread(hv)} |")
    print("\n".join(lines))
    same = " --same-script" if args.same_script else ""
    record(f"side_by_side {args.bench[0]}", lines,
           command=f"python benchmarks/side_by_side.py --base {base} --runs {args.runs}{same} {' '.join(args.bench)}")


if __name__ == "__main__":
    main()
