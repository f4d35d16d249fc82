"""Collect two minutes of free-space data in IK class 1 on the simulated VS060.

    python examples/collect_fsds.py [OUT_DIR]

The same recipe runs on a real robot: pass a backend that builds your driver and operator
instead of `sim_backend`.
"""

import sys

from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.sim.backend import sim_backend

out = sys.argv[1] if len(sys.argv) > 1 else "logs/example"
config = FsdsConfig(ik_class=1, frames=12_000, episode_frames=6_000, seed=0)   # 2 x 60 s at 100 Hz
summary = collect_fsds(config, out, sim_backend, workers=1,
                       progress=lambda e: print(f"episode {e.index}: {e.frames} frames -> {e.path}"))
print(f"{summary.frames} frames at {summary.real_time_factor:.0f}x real time")
