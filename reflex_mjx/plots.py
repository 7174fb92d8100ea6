"""GRF output files: CSV table and a plot (matplotlib, headless)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from reflex_mjx import constants

GRF_COLUMNS = ("t",) + tuple(
    f"{side}_{c}" for side in constants.SIDE_NAMES for c in ("fx", "fy", "fz", "mz"))


def write_grf_csv(path, record) -> None:
    """Write t and per-foot fx, fy, fz [N], mz [N m] (world frame; force of the
    ground on the foot; mz about the vertical) to CSV."""
    t = np.asarray(record.t)
    g = np.asarray(record.grf)  # (n, 2, 4)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(GRF_COLUMNS)
        for k in range(len(t)):
            w.writerow([f"{t[k]:.6f}"] + [f"{x:.6g}" for x in g[k].reshape(-1)])


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_grf(path, record, body_weight: float = 80 * constants.GRAVITY) -> None:
    """Per-foot GRF components (in body weights) and vertical moment over time."""
    plt = _plt()
    t = np.asarray(record.t)
    g = np.asarray(record.grf)
    fig, axes = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    labels = ("GRF x (forward) [BW]", "GRF y (left) [BW]", "GRF z [BW]", "GRM z [N m]")
    for j, ax in enumerate(axes):
        for s, (name, color) in enumerate(zip(constants.SIDE_NAMES, ("tab:blue", "tab:red"),
                                              strict=True)):
            y = g[:, s, j] / (body_weight if j < 3 else 1.0)
            ax.plot(t, y, color=color, lw=1, label=name)
        ax.set_ylabel(labels[j])
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Ground reaction forces and moment (force of the ground on each foot)")
    fig.tight_layout()
    fig.savefig(Path(path), dpi=110)
    plt.close(fig)
