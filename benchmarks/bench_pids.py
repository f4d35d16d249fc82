"""Pin insertion from misaligned starts: how many trials reach 18 mm, over many seeds.

One pids episode of `--minutes` per seed in IK class 1 (the recipe's defaults: up to 2 mm /
5 deg of misalignment, 0.1 mm diametral clearance), two seeds at a time; every finished trial
counted, and an episode ended by the safety monitor counted as one more failed trial.

    python benchmarks/bench_pids.py [--seeds 0-35] [--minutes 4] [--out pids-bench]
"""

from __future__ import annotations

import argparse
import shutil
from collections import Counter
from multiprocessing import Pool
from pathlib import Path

from ftcollect.collect.pids import PidsConfig, collect_pids
from ftcollect.logfile import read_log
from ftcollect.sim.backend import sim_backend

from results import Report


def one(args: tuple[int, float, Path]) -> tuple[int, float, list[dict], str | None]:
    seed, minutes, out = args
    frames = int(minutes * 6000)
    summary = collect_pids(PidsConfig(ik_class=1, frames=frames, episode_frames=frames, seed=seed),
                           out / f"s{seed}", sim_backend)
    trials, start, stop = [], None, None
    for _, e in read_log(summary.episodes[0].path).events:
        if e["event"] == "trial_start":
            start = e
        elif e["event"] in ("success", "failure") and start is not None:
            trials.append({**start, **e})
        elif e["event"] == "pids_end":
            stop = e.get("stop")
    return seed, summary.real_time_factor, trials, stop


def seeds_of(text: str) -> list[int]:
    if "-" in text and "," not in text:
        lo, hi = text.split("-")
        return list(range(int(lo), int(hi) + 1))
    return [int(s) for s in text.split(",")]


def main() -> None:
    report = Report("bench_pids")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-35")
    ap.add_argument("--minutes", type=float, default=4.0)
    ap.add_argument("--out", default="pids-bench")
    args = ap.parse_args()
    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    with Pool(2) as pool:
        results = pool.map(one, [(s, args.minutes, out) for s in seeds_of(args.seeds)])
    finished = inserted = stopped = 0
    failures: Counter[str] = Counter()
    for seed, rtf, trials, stop in results:
        ok = sum(t["outcome"] == "inserted" for t in trials)
        finished, inserted, stopped = finished + len(trials), inserted + ok, stopped + (stop is not None)
        for t in trials:
            if t["outcome"] != "inserted":
                where = "at the bore's mouth" if t["depth_mm"] < 4.0 else "in the bore"
                failures[f"{t['outcome']} {where}"] += 1
        report.print(f"seed {seed}: {rtf:.0f}x, {ok} of {len(trials)} inserted" + (f"; stopped: {stop}" if stop else ""),
              flush=True)
    report.print(f"\n{inserted} of {finished} finished trials reached 18 mm ({100 * inserted / finished:.1f} %); "
                 f"{stopped} episode(s) ended by the safety monitor, counted as failures: "
                 f"{inserted} of {finished + stopped} ({100 * inserted / (finished + stopped):.1f} %)")
    for what, n in failures.most_common():
        report.print(f"  {n:3d} {what}")
    report.save()


if __name__ == "__main__":
    main()
