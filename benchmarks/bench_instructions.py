"""Instructions per recorded frame of each recipe's loop, counted by callgrind: the same count
for the same code on the same machine whatever else it is doing, so two commits can be
compared to a fraction of a percent where wall-clock time moves by ±10 % between runs.

    python benchmarks/bench_instructions.py [--recipes fsds,csds,hgds,pids] [--frames 1000]

Per recipe, two processes under `valgrind --tool=callgrind` run the recipe (IK class 1,
seed 0) for 300 frames and for 300 + FRAMES, each after a warm-up episode, with
instrumentation switched on only around the measured episode (callgrind_control); the
difference of their instruction counts over FRAMES is the cost of one frame of the
recipe's steady loop (simulation, control, monitor, log), the episode's setup cancelled
out. Needs valgrind (Debian: valgrind). Uses only the recipes' public API, so
`side_by_side.py --same-script` can run it at an older commit.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from results import Report

RUNNER = """
import os, subprocess, sys, tempfile, time
from pathlib import Path
from ftcollect.sim.backend import sim_backend
recipe, frames = sys.argv[1], int(sys.argv[2])
module = __import__(f"ftcollect.collect.{recipe}", fromlist=["x"])
config_type = getattr(module, recipe.capitalize() + "Config")
collect = getattr(module, f"collect_{recipe}")
def episode(n):
    with tempfile.TemporaryDirectory() as tmp:
        collect(config_type(ik_class=1, frames=n, episode_frames=n, seed=0), Path(tmp), sim_backend)
episode(200)                                   # imports, model loads, first calls
subprocess.run(["callgrind_control", "-i", "on", str(os.getpid())], capture_output=True)
time.sleep(0.5)
episode(frames)
subprocess.run(["callgrind_control", "-i", "off", str(os.getpid())], capture_output=True)
"""


def instructions(recipe: str, frames: int, tmp: Path) -> int:
    script = tmp / "runner.py"
    script.write_text(RUNNER)
    out = subprocess.run(["valgrind", "--tool=callgrind", "--instr-atstart=no",
                          f"--callgrind-out-file={tmp / 'callgrind.out'}", sys.executable, str(script), recipe,
                          str(frames)], capture_output=True, text=True, env=os.environ)
    m = re.search(r"Collected : (\d+)", out.stderr)
    if out.returncode != 0 or m is None:
        raise SystemExit(f"callgrind run of {recipe} failed:\n{out.stderr[-2000:]}")
    return int(m.group(1))


def main() -> None:
    report = Report("bench_instructions")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipes", default="fsds,csds,hgds,pids")
    ap.add_argument("--frames", type=int, default=1000, help="frames measured per recipe")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for recipe in args.recipes.split(","):
            short = instructions(recipe, 300, Path(tmp))
            long = instructions(recipe, 300 + args.frames, Path(tmp))
            report.print(f"{recipe}: {(long - short) / args.frames:,.0f} instructions/frame "
                         f"({args.frames} frames of IK class 1, seed 0)")
    report.save()


if __name__ == "__main__":
    main()
