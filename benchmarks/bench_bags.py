"""Other robots' bags: the fixed-layout decoder against rosbags' AnyReader, side by side.

Writes three bags of `--seconds` of a robot (joint states at 500 Hz, F/T at 1 kHz, as an ATI
Net F/T streams; 50 µs of stamp jitter): ROS 1 .bag, rosbag2 with sqlite3 and with mcap
storage. Then, interleaved over `--rounds` rounds on the same bags, the median of:

- decode: from the raw messages (read once, outside the timing) to the stamps and arrays a
  conversion needs: message by message through AnyReader's deserializer, as ftcollect did,
  against datasets/fastdecode.py (the same values bit for bit: tests/test_bags.py);
- read_bag end to end (read, decode, clean, low-pass, resample), `fast=False` against the
  default.

    python benchmarks/bench_bags.py [--seconds 120] [--rounds 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader

from ftcollect.datasets.bags import TopicMapping, read_bag
from ftcollect.datasets.fastdecode import decode
from ftcollect.schemas import typestore

from results import Report

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from test_bags import NAMES, _write_vibrating  # noqa: E402   the tests' bag writer: one way to write them


def per_message(reader: Any, conn: Any, raws: list[bytes]) -> np.ndarray:
    """AnyReader's way: each message deserialized, its fields read."""
    rows = []
    for raw in raws:
        msg = reader.deserialize(raw, conn.msgtype)
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if conn.msgtype.endswith("JointState"):
            rows.append([t, *np.asarray(msg.position, dtype=float), *np.asarray(msg.effort, dtype=float)])
        else:
            w = msg.wrench
            rows.append([t, w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z])
    return np.array(rows)


def fixed_layout(reader: Any, conn: Any, raws: list[bytes]) -> np.ndarray:
    fixed = decode(raws, conn.msgtype, not reader.is2, reader.deserialize(raws[0], conn.msgtype))
    assert fixed is not None and not len(fixed.fallback)
    return np.column_stack([fixed.stamps(), *fixed.arrays.values()])


def main() -> None:
    report = Report("bench_bags")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    mapping = TopicMapping(joint_states="/robot/joints", joint_names=tuple(NAMES), current_scale=0.001,
                           wrench="/ati/wrench", rate=100.0)
    with tempfile.TemporaryDirectory() as tmp:
        bags = {"ROS 1 .bag": Path(tmp) / "robot.bag", "rosbag2 sqlite3": Path(tmp) / "sqlite_bag",
                "rosbag2 mcap": Path(tmp) / "mcap_bag"}
        begin = time.perf_counter()
        for name, path in bags.items():
            _write_vibrating(path, ros1=name.startswith("ROS 1"), js_rate=500.0, ft_rate=1000.0,
                             seconds=args.seconds)
        report.print(f"wrote 3 bags of {args.seconds:g} s (joint states 500 Hz, F/T 1 kHz) in "
                     f"{time.perf_counter() - begin:.0f} s")
        for name, path in bags.items():
            with AnyReader([path], default_typestore=typestore()) as reader:
                topics = {c.topic: (c, [raw for _, _, raw in reader.messages(connections=[c])])
                          for c in reader.connections}
                n = sum(len(raws) for _, raws in topics.values())
                times: dict[str, list[float]] = {"slow": [], "fast": [], "bag slow": [], "bag fast": []}
                for _ in range(args.rounds):
                    for key, run in (("slow", per_message), ("fast", fixed_layout)):
                        t0 = time.perf_counter()
                        out = [run(reader, c, raws) for c, raws in topics.values()]
                        times[key].append(time.perf_counter() - t0)
                        if key == "slow":
                            want = out
                        else:
                            assert all(np.array_equal(a, b) for a, b in zip(out, want)), "not bit for bit"
                    for key, fast in (("bag slow", False), ("bag fast", True)):
                        t0 = time.perf_counter()
                        read_bag(path, mapping, fast=fast)
                        times[key].append(time.perf_counter() - t0)
            med = {k: statistics.median(v) for k, v in times.items()}
            report.print(f"{name}: {n:,} messages; decode: AnyReader {med['slow']:.3f} s "
                         f"({n / med['slow']:,.0f} msg/s), fixed layout {med['fast']:.3f} s "
                         f"({n / med['fast']:,.0f} msg/s): {med['slow'] / med['fast']:.1f}x, the same values; "
                         f"read_bag end to end {med['bag slow']:.2f} s -> {med['bag fast']:.2f} s "
                         f"({med['bag slow'] / med['bag fast']:.1f}x)")
    report.save()


if __name__ == "__main__":
    main()
