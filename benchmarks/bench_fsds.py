"""FSDS collection speed, planning and logging included: one worker and two, side by side.

Runs `collect_fsds` (IK class 1, 60 s episodes, random pushes) for the same robot time with
--workers 1 and --workers 2 into temporary directories, and reports the real-time factors,
the log size per frame and how many frames one MCAP chunk holds (what a crash can lose).

    python benchmarks/bench_fsds.py [--minutes 4]
"""

from __future__ import annotations

import argparse
import platform
import tempfile
from pathlib import Path

from mcap.reader import make_reader

from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.sim.backend import sim_backend

from results import Report


def main() -> None:
    report = Report("bench_fsds")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=4.0, help="robot time per run")
    args = ap.parse_args()
    frames = int(args.minutes * 60 / 0.01)
    report.print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}; "
                 f"{args.minutes:g} min of robot time per run")
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            config = FsdsConfig(ik_class=1, frames=frames, episode_frames=6000, seed=workers)
            summary = collect_fsds(config, Path(tmp) / f"w{workers}", sim_backend, workers=workers)
            size = sum(e.path.stat().st_size for e in summary.episodes)
            with open(summary.episodes[0].path, "rb") as f:
                s = make_reader(f).get_summary()
            per_chunk = summary.episodes[0].frames / len(s.chunk_indexes)
            report.print(f"workers {workers}: {summary.frames} frames in {summary.wall_s:.2f} s = "
                         f"{summary.real_time_factor:.0f}x real time; {size / summary.frames:.0f} B/frame; "
                         f"{per_chunk:.0f} frames ({per_chunk * 0.01:.1f} s) per chunk")
    report.save()


if __name__ == "__main__":
    main()
