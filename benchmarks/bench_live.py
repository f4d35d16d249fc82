"""--live: what the live view costs a recording, side by side in one run.

fsds on the simulator (`--frames` frames in episodes of `--episode-frames`, `--workers`
processes), interleaved over `--rounds` rounds: without the live view, with its server and
tap but no viewer connected, and with a viewer subscribed to every channel (the server
then builds and sends every message: the case that costs); the viewer is a Foxglove
protocol client in a process of its own, as the Foxglove app is. Each run's logs are
compared byte for byte with the first plain run's.

    python benchmarks/bench_live.py [--frames 36000] [--episode-frames 6000] [--workers 1] [--rounds 5]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.live.server import LiveServer
from ftcollect.logfile import tap
from ftcollect.sim.backend import sim_backend

from results import Report

TESTS = Path(__file__).resolve().parent.parent / "tests"
# the tests' Foxglove protocol client, in a process of its own: it says how many joint-state
# messages it received once its stdin closes
VIEWER = f"""
import sys, threading
sys.path.insert(0, {str(TESTS)!r})
from test_live import Client
c = Client(int(sys.argv[1]))
print("ready", flush=True)
sys.stdin.read()
threading.Event().wait(0.3)
c.close()
print(len(c.messages.get("/joint_states", [])), flush=True)
"""


def viewer(port: int) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", VIEWER, str(port)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True)
    assert p.stdout is not None and p.stdout.readline().strip() == "ready"
    return p


def main() -> None:
    report = Report("bench_live")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=36000)
    ap.add_argument("--episode-frames", type=int, default=6000)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=5)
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
                        client = viewer(server.port)
                try:
                    t0 = time.perf_counter()
                    collect_fsds(config, out, sim_backend, workers=args.workers)
                    times[kind].append(time.perf_counter() - t0)
                finally:
                    tap.install(None)
                    if client is not None:
                        out_text, _ = client.communicate("", timeout=30)
                        received.append(int(out_text.split()[-1]))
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
    for kind, values in times.items():
        report.print(f"  {kind} runs, s: " + " ".join(f"{v:.2f}" for v in values))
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
