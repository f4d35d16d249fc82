"""The contact recipes on one core: real-time factor of csds, hgds and pids, and what each
achieved (normal-force tracking, contact kept, insertion successes).

    python benchmarks/bench_contact.py [--minutes 2] [--seeds 0,1] [--recipes csds,hgds,pids] [--out contact-bench]

Targets: csds and hgds >= 60x real time per core, pids >= 20x.
"""

from __future__ import annotations

import argparse
import platform
import shutil
from pathlib import Path

import numpy as np

from ftcollect.collect.csds import CsdsConfig, Plane, collect_csds
from ftcollect.collect.hgds import HgdsConfig, collect_hgds
from ftcollect.collect.pids import PidsConfig, collect_pids
from ftcollect.logfile import read_log
from ftcollect.planners import get_class, load_ik_classes
from ftcollect.robots.model import RobotModel
from ftcollect.sim.backend import sim_backend

from results import Report


def csds_quality(path: Path) -> tuple[float, float]:
    """(RMS normal-force tracking error N, share of hold + slide frames in contact)."""
    log = read_log(path)
    c = get_class(load_ik_classes(None), int(log.metadata["ik_class"]))
    model = RobotModel.load(c.scene("pin20"))
    into = Plane.of(c, 0.03).rotation[:, 2]
    js, ft = log.topics["/joint_states"], log.topics["/ft_sensor/wrench"]
    t = js.time
    rot = np.array([model.sensor_rotation(q) for q in js.values[:, :6]])
    still = (t >= log.event_times("still_start")[0]) & (t <= log.event_times("still_end")[0])
    w = model.tool.compensate(ft.values, rot)
    w -= w[still].mean(axis=0)
    measured = -np.einsum("kij,kj->ki", rot, w[:, :3]) @ into
    true = -np.einsum("kij,kj->ki", rot, log.topics["/sim/external_wrench"].values[:, :3]) @ into
    ref = log.topics["/reference/wrench"].values[:, 2]
    pressed = np.zeros(len(t), bool)
    ends = log.event_times("slide_end")
    for a in log.event_times("hold_start"):
        b = min([x for x in ends if x > a], default=t[-1] + 1)
        pressed |= (t > a) & (t < b)
    return float(np.sqrt(np.mean((measured[pressed] - ref[pressed]) ** 2))), float(np.mean(true[pressed] > 0.1))


def main() -> None:
    report = Report("bench_contact")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=2.0, help="robot time per recipe and seed")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--recipes", default="csds,hgds,pids", help="which of csds, hgds, pids")
    ap.add_argument("--out", default="contact-bench")
    args = ap.parse_args()
    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    frames = int(args.minutes * 6000)
    recipes = set(args.recipes.split(","))
    report.print(f"machine: {platform.machine()}, python {platform.python_version()}; {args.minutes:g} min of robot "
                 "time per recipe and seed, one core")
    for seed in (int(s) for s in args.seeds.split(",")):
        if "csds" in recipes:
            s = collect_csds(CsdsConfig(ik_class=1, frames=frames, episode_frames=frames, seed=seed),
                             out / f"csds{seed}", sim_backend)
            rms, kept = csds_quality(s.episodes[0].path)
            report.print(f"csds seed {seed}: {s.real_time_factor:.0f}x real time; {s.count('contacts')} contacts, normal "
                         f"force RMS tracking error {rms:.2f} N, in contact {100 * kept:.2f} % of hold + slide", flush=True)
        if "hgds" in recipes:
            s = collect_hgds(HgdsConfig(ik_class=1, frames=frames, episode_frames=frames, seed=seed),
                             out / f"hgds{seed}", sim_backend)
            report.print(f"hgds seed {seed}: {s.real_time_factor:.0f}x real time", flush=True)
        if "pids" in recipes:
            s = collect_pids(PidsConfig(ik_class=1, frames=frames, episode_frames=frames, seed=seed),
                             out / f"pids{seed}", sim_backend)
            outcomes = [e["outcome"] for _, e in read_log(s.episodes[0].path).events
                        if e["event"] in ("success", "failure")]
            report.print(f"pids seed {seed}: {s.real_time_factor:.0f}x real time; {outcomes.count('inserted')} of "
                         f"{len(outcomes)} finished trials reached 18 mm (from up to 2 mm / 5 deg); failures: "
                         f"{sorted(set(o for o in outcomes if o != 'inserted'))}", flush=True)
    report.save()


if __name__ == "__main__":
    main()
