"""--live: what the live view costs a recording, side by side in one run.

fsds on the simulator (`--frames` frames in episodes of `--episode-frames`, `--workers`
processes), interleaved over `--rounds` rounds: without the live view, with its server and
tap but no viewer connected, and with a Foxglove protocol client subscribed to every
channel (the server then builds and sends every message: the case that costs). Each run's
logs are compared byte for byte with the first plain run's.

    python benchmarks/bench_live.py [--frames 12000] [--episode-frames 3000] [--workers 2] [--rounds 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.live.server import LiveServer
from ftcollect.logfile import tap
from ftcollect.sim.backend import sim_backend

from results import Report

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from test_live import Client  # noqa: E402   the tests' Foxglove protocol client


def main() -> None:
    report = Report("bench_live")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=12000)
    ap.add_argument("--episode-frames", type=int, default=3000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    config = FsdsConfig(ik_class=1, frames=args.frames, episode_frames=args.episode_frames, seed=0)
    times: dict[str, list[float]] = {"plain": [], "live": [], "viewer": []}
    received: list[int] = []
    with tempfile.TemporaryDirectory() as tmp:
        reference: dict[str, bytes] | None = None
        same = True
        for r in range(args.rounds):
            for kind in ("plain", "live", "viewer") if r % 2 == 0 else ("viewer", "live", "plain"):
                out = Path(tmp) / f"{kind}{r}"
                server = client = None
                if kind != "plain":
                    server = LiveServer("127.0.0.1", 0)
                    tap.install(server.tap())
                    if kind == "viewer":
                        client = Client(server.port)
                try:
                    t0 = time.perf_counter()
                    collect_fsds(config, out, sim_backend, workers=args.workers)
                    times[kind].append(time.perf_counter() - t0)
                finally:
                    tap.install(None)
                    if client is not None:
                        time.sleep(0.3)
                        client.close()
                        received.append(len(client.messages.get("/joint_states", [])))
                    if server is not None:
                        server.close()
                logs = {p.name: p.read_bytes() for p in sorted(out.glob("*.mcap"))}
                if reference is None:
                    reference = logs
                same = same and logs == reference
    med = {k: statistics.median(v) for k, v in times.items()}
    robot_s = args.frames * config.control_period
    report.print(f"fsds, {args.frames} frames ({robot_s:g} s of robot time) in episodes of {args.episode_frames}, "
                 f"{args.workers} worker(s), median of {args.rounds} rounds")
    for kind, label in (("plain", "without --live"), ("live", "--live, no viewer"),
                        ("viewer", "--live, a viewer subscribed to every channel")):
        report.print(f"{label}: {med[kind]:.2f} s = {robot_s / med[kind]:.0f}x real time"
                     + ("" if kind == "plain" else f" ({100 * (med[kind] / med['plain'] - 1):+.1f} %)"))
    report.print(f"the viewer received {statistics.median(received):.0f} joint-state frames per run "
                 f"(~{statistics.median(received) / med['viewer']:.0f} a second); the logs were "
                 + ("the same bytes in every run" if same else "NOT the same bytes"))
    report.save()
    if not same:
        raise SystemExit("the logs differ between runs")


if __name__ == "__main__":
    main()
