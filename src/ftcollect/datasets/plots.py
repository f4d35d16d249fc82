"""Coverage plots of a release, as PNG beside the data: what the paper shows in its Fig. 6
(per-joint velocity histograms per config) and Fig. 5 (tool positions per IK class)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")            # files only: no display needed, none opened
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def velocity_histograms(qd: np.ndarray, title: str, path: Path) -> None:
    """qd (n, 6) rad/s -> one histogram per joint."""
    fig, axes = plt.subplots(2, 3, figsize=(10, 5.5), sharey=False)
    for j, ax in enumerate(axes.flat):
        ax.hist(qd[:, j], bins=60, color="#3b6ea8")
        ax.set_title(f"joint {j + 1}")
        ax.set_xlabel("velocity [rad/s]")
        if j % 3 == 0:
            ax.set_ylabel("frames")
    fig.suptitle(f"{title}: joint velocities")
    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)


def tool_positions(positions: dict[str, np.ndarray], path: Path) -> None:
    """Positions (k, 3) m of the tool's F/T frame per config, seen from above and from the side."""
    fig, (top, side) = plt.subplots(1, 2, figsize=(11, 5))
    for name, p in sorted(positions.items()):
        top.scatter(p[:, 0], p[:, 1], s=1, label=name)
        side.scatter(p[:, 0], p[:, 2], s=1, label=name)
    top.set(xlabel="x [m]", ylabel="y [m]", title="from above", aspect="equal")
    side.set(xlabel="x [m]", ylabel="z [m]", title="from the side", aspect="equal")
    top.scatter([0], [0], marker="+", color="k")
    side.scatter([0], [0], marker="+", color="k")
    top.legend(markerscale=8, fontsize=8)
    fig.suptitle("F/T sensor positions per config (base frame; + = robot base)")
    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)
