"""Conversion speed: ftcollect logs -> release, against message-by-message decoding.

Collects `--frames` frames of fsds logs (two workers) into a temporary directory, then, side
by side in one process: `convert` end to end (read, derive, compensate, split, write
Parquet), and decoding the same logs' four topics message by message with rosbags'
AnyReader (what a converter without the fixed-layout path would do before any work).

    python benchmarks/bench_convert.py [--frames 300000]
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

from rosbags.highlevel import AnyReader

from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.datasets.release import convert
from ftcollect.schemas import typestore
from ftcollect.sim.backend import sim_backend

from results import Report


def main() -> None:
    report = Report("bench_convert")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(tmp) / "logs"
        begin = time.perf_counter()
        collect_fsds(FsdsConfig(ik_class=1, frames=args.frames, episode_frames=6000, seed=0), logs,
                     sim_backend, workers=2)
        report.print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}; "
                     f"collected {args.frames} frames in {time.perf_counter() - begin:.1f} s")
        convert(sorted(logs.glob("*.mcap"))[:1], "warmup", "0.0.1", Path(tmp) / "reg")   # imports, models
        begin = time.perf_counter()
        r = convert([logs], "bench", "1.0.0", Path(tmp) / "reg")
        fast = time.perf_counter() - begin
        n = sum(v for s in r.frames.values() for v in s.values())
        begin = time.perf_counter()
        store = typestore()
        with AnyReader(sorted(logs.glob("*.mcap")), default_typestore=store) as reader:
            conns = [c for c in reader.connections if c.topic in
                     ("/joint_states", "/ft_sensor/wrench", "/sim/external_wrench", "/joint_command")]
            count = sum(1 for c, _, raw in reader.messages(connections=conns) if reader.deserialize(raw, c.msgtype))
        slow = time.perf_counter() - begin
        report.print(f"convert end to end: {n} frames in {fast:.2f} s = {n / fast:,.0f} frames/s")
        report.print(f"rosbags AnyReader, decode only ({count} messages): {slow:.2f} s = {n / slow:,.0f} frames/s")
        report.print(f"ratio: {slow / fast:.1f}x")
    report.save()


if __name__ == "__main__":
    main()
