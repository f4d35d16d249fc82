"""--executor ray: what running on Ray costs against the process pool, side by side in one run.

One local Ray cluster of this machine's cores (`ray start --head`, as a lab's head node
would be started), then, for each size (`--hours` of robot time), interleaved over
`--rounds` rounds, each as the command a user types: `ftcollect fsds` on the process pool
(`--workers CORES`) and on the cluster (`--executor ray:ADDRESS`), and `ftcollect convert`
of those logs in this process and on the cluster. The Ray runs' logs and releases are
compared byte for byte with the local ones. The cluster's own start (what `--executor ray`
without an address pays on every command) is timed once, apart.

Ray's cost is mostly fixed per command (joining the cluster; its workers are fresh
interpreters that import MuJoCo, Pinocchio and OMPL, where the pool's forked workers inherit
them): the two sizes show it against a short and a long run. convert, which is quick, is
also timed on a larger collection (`--convert-hours`, collected once on the pool, untimed).

    python benchmarks/bench_ray.py [--hours 1/6,1] [--convert-hours 6] [--episode-frames 6000] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from results import Report

BIN = Path(sys.executable).parent


def run(*args: str) -> float:
    """A command's wall time (s); it must succeed."""
    t0 = time.perf_counter()
    p = subprocess.run(list(args), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed:\n{p.stdout}\n{p.stderr}")
    return wall


def files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def main() -> None:
    report = Report("bench_ray")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", default="1/6,1", help="robot time of each size, comma-separated (fractions allowed)")
    ap.add_argument("--convert-hours", default="6", help="robot time of the larger collection convert is timed on "
                                                          "(0: none)")
    ap.add_argument("--episode-frames", type=int, default=6000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    from fractions import Fraction

    sizes = [int(round(float(Fraction(h)) * 360000)) for h in args.hours.split(",")]
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    ftcollect = [sys.executable, "-m", "ftcollect"]
    times: dict[tuple[int, str], list[float]] = {}
    same = True
    big = 0
    with tempfile.TemporaryDirectory() as tmp_text:
        tmp = Path(tmp_text)
        t0 = time.perf_counter()
        start = subprocess.run([str(BIN / "ray"), "start", "--head", f"--num-cpus={cores}", "--port=0",
                                "--include-dashboard=false", "--disable-usage-stats"],
                               capture_output=True, text=True)
        started_s = time.perf_counter() - t0
        found = re.search(r"ray start --address='([^']+)'", start.stdout + start.stderr)
        if start.returncode != 0 or found is None:
            raise SystemExit(f"ray start failed:\n{start.stdout}\n{start.stderr}")
        address = found.group(1)
        try:
            for frames in sizes:
                recipe = ["fsds", "--ik-class", "1", "--frames", str(frames), "--episode",
                          f"{args.episode_frames / 100:g}s", "--seed", "0"]
                for r in range(args.rounds):
                    order = ("pool", "ray") if r % 2 == 0 else ("ray", "pool")
                    for kind in order:
                        how = ["--workers", str(cores)] if kind == "pool" else ["--executor", f"ray:{address}"]
                        times.setdefault((frames, f"fsds {kind}"), []).append(
                            run(*ftcollect, *recipe, *how, "--out", str(tmp / kind / "logs")))
                    for kind in order:
                        how = [] if kind == "pool" else ["--executor", f"ray:{address}"]
                        times.setdefault((frames, f"convert {kind}"), []).append(
                            run(*ftcollect, "convert", str(tmp / "pool" / "logs"), "--name", "b", "--version",
                                "1.0.0", "--out", str(tmp / kind / "reg"), *how))
                    same = same and files(tmp / "pool" / "logs") == files(tmp / "ray" / "logs") \
                        and files(tmp / "pool" / "reg") == files(tmp / "ray" / "reg")
                    for kind in ("pool", "ray"):
                        shutil.rmtree(tmp / kind)
            big = int(round(float(Fraction(args.convert_hours)) * 360000))
            if big:
                run(*ftcollect, "fsds", "--ik-class", "1", "--frames", str(big), "--episode",
                    f"{args.episode_frames / 100:g}s", "--seed", "1", "--workers", str(cores), "--out",
                    str(tmp / "big" / "logs"))
                for r in range(args.rounds):
                    for kind in ("pool", "ray") if r % 2 == 0 else ("ray", "pool"):
                        how = [] if kind == "pool" else ["--executor", f"ray:{address}"]
                        times.setdefault((big, f"convert {kind}"), []).append(
                            run(*ftcollect, "convert", str(tmp / "big" / "logs"), "--name", "b", "--version",
                                "1.0.0", "--out", str(tmp / "big" / f"{kind}{r}"), *how))
                    same = same and files(tmp / "big" / f"pool{r}") == files(tmp / "big" / f"ray{r}")
                    shutil.rmtree(tmp / "big" / f"pool{r}")
                    shutil.rmtree(tmp / "big" / f"ray{r}")
        finally:
            subprocess.run([str(BIN / "ray"), "stop", "--force"], capture_output=True)
    med = {k: statistics.median(v) for k, v in times.items()}
    report.print(f"{cores} cores; fsds on IK class 1 in episodes of {args.episode_frames} frames, then convert of its "
                 f"logs; each the ftcollect command as typed; median of {args.rounds} rounds, interleaved")
    for frames in sizes + ([big] if big else []):
        report.print(f"{frames} frames ({frames / 360000:.2g} h of robot time, {-(-frames // args.episode_frames)} "
                     "episodes):")
        for (n, label), values in times.items():
            if n == frames:
                report.print(f"  {label}, s: " + " ".join(f"{v:.2f}" for v in values))
        if (frames, "fsds pool") in med:
            pool, on_ray = med[(frames, "fsds pool")], med[(frames, "fsds ray")]
            report.print(f"  fsds: process pool ({cores} workers) {pool:.2f} s, Ray ({cores} CPUs) {on_ray:.2f} s "
                         f"({100 * (on_ray / pool - 1):+.1f} %)")
        here, there = med[(frames, "convert pool")], med[(frames, "convert ray")]
        report.print(f"  convert: this process {here:.2f} s, Ray {there:.2f} s ({100 * (there / here - 1):+.1f} %)")
    report.print(f"starting the local cluster (ray start --head): {started_s:.1f} s, once; `--executor ray` without an "
                 "address starts and stops one for its command")
    report.print("the Ray runs' logs and releases were " + ("the same bytes as the local ones in every round" if same
                                                              else "NOT the same bytes as the local ones"))
    report.save()
    if not same:
        raise SystemExit("Ray's output differs from the local one")


if __name__ == "__main__":
    main()
