"""Figures in the layout of the paper: Fig. 2 (voltage and the three stages against time)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .analysis import DISPLAY_UNITS
from .model import STAGES


def plot_fig2(time: np.ndarray, voltage: np.ndarray, positions: np.ndarray, path: str | Path,
              title: str = "") -> Path:
    """Write a PNG of four stacked panels: voltage (V), PSA (um), APA (um), PHA (mm) against time (s)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(7.5, 8.5), constrained_layout=True)
    axes[0].plot(time, voltage, color="black", lw=1.2)
    axes[0].set_ylabel("voltage (V)")
    for ax, name, column in zip(axes[1:], STAGES, np.asarray(positions).T):
        label, unit, scale = DISPLAY_UNITS[name]
        ax.plot(time, column / scale, lw=1.2)
        ax.set_ylabel(f"{label} ({unit.replace('um', 'µm')})")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    if title:
        axes[0].set_title(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
