"""Coverage plots of a release, as PNG beside the data: what the paper shows in its Fig. 6
(per-joint velocity histograms per config) and Fig. 5 (tool positions per IK class).

Matplotlib's object API (no pyplot state): the figures are drawn straight to files on the
Agg canvas, so they can render while the Parquet files are written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def velocity_histograms(qd: np.ndarray, title: str, path: Path) -> None:
    """qd (n, 6) rad/s -> one histogram per joint."""
    fig = Figure(figsize=(10, 5.5))
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3)
    for j, ax in enumerate(axes.flat):
        counts, edges = np.histogram(qd[:, j], bins=60)
        ax.stairs(counts, edges, fill=True, color="#3b6ea8")
        ax.set_title(f"joint {j + 1}", fontsize=9)
        ax.set_xlabel("velocity [rad/s]", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"{title}: joint velocities ({len(qd)} frames sampled)")
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.1, top=0.88, hspace=0.45, wspace=0.25)
    fig.savefig(path, dpi=80, metadata={"Software": None})


def tool_positions(positions: dict[str, np.ndarray], path: Path) -> None:
    """Positions (k, 3) m of the tool's F/T frame per config, from above and from the side."""
    fig = Figure(figsize=(11, 5))
    FigureCanvasAgg(fig)
    top, side = fig.subplots(1, 2)
    for name, p in sorted(positions.items()):
        top.scatter(p[:, 0], p[:, 1], s=1, label=name, rasterized=True)
        side.scatter(p[:, 0], p[:, 2], s=1, label=name, rasterized=True)
    top.set(xlabel="x [m]", ylabel="y [m]", title="from above", aspect="equal")
    side.set(xlabel="x [m]", ylabel="z [m]", title="from the side", aspect="equal")
    top.scatter([0], [0], marker="+", color="k")
    side.scatter([0], [0], marker="+", color="k")
    top.legend(markerscale=8, fontsize=8)
    fig.suptitle("F/T sensor positions per config (base frame; + = robot base)")
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.1, top=0.88, wspace=0.2)
    fig.savefig(path, dpi=80, metadata={"Software": None})
