"""The plots a training run writes beside its checkpoint (curve.png)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np


def plot_curve(train_loss: Sequence[float], val_loss: Sequence[float], path: Path, title: str) -> None:
    """Training and validation loss per epoch (epochs from 1)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    epochs = range(1, len(train_loss) + 1)
    ax.semilogy(epochs, train_loss, label="train")
    ax.semilogy(epochs, val_loss, label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (normalized)")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_ridge(sweep: dict, path: Path, title: str) -> None:
    """The linear model's 'training curve': validation MSE per axis over the ridge strengths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    val = np.asarray(sweep["val_mse"])
    for j, name in enumerate(("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")):
        line, = ax.loglog(sweep["lambda"], val[:, j], label=name)
        k = sweep["lambda"].index(sweep["chosen"][j])
        ax.plot(sweep["lambda"][k], val[k, j], "o", color=line.get_color())
    ax.set_xlabel("ridge strength")
    ax.set_ylabel("validation MSE (normalized)")
    ax.set_title(f"{title}: ridge sweep, chosen per axis")
    ax.legend(ncol=3, fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
