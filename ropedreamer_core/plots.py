"""Matplotlib figures (PNG, headless Agg backend). Axes in millimetres."""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from ropedreamer_core.topology import find_crossings


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_rope_states(states: Sequence[np.ndarray], titles: Sequence[str], path: str | os.PathLike) -> None:
    """One XY panel per rope state ``(L, 3)`` [m]: the rope coloured by height, segment 0 marked,
    crossings circled."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(states), figsize=(5.2 * len(states), 4.6), squeeze=False)
    for ax, state, title in zip(axes[0], states, titles):
        mm = 1e3 * np.asarray(state)
        points = ax.scatter(mm[:, 0], mm[:, 1], c=mm[:, 2], cmap="viridis", s=12, vmin=0, vmax=60, zorder=3)
        ax.plot(mm[:, 0], mm[:, 1], color="0.6", lw=1, zorder=2)
        ax.plot(mm[0, 0], mm[0, 1], "k^", ms=8, zorder=4, label="segment 0")
        crossings = find_crossings(state)
        for arc in crossings.arc_a:
            k, t = int(arc), arc - int(arc)
            xy = mm[k, :2] + t * (mm[k + 1, :2] - mm[k, :2])
            ax.plot(*xy, "o", mfc="none", mec="red", ms=14, mew=2, zorder=5)
        ax.set_title(f"{title}\n{len(crossings)} crossing(s)", fontsize=10)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    fig.colorbar(points, ax=axes[0].tolist(), label="height z [mm]", shrink=0.8)
    axes[0][0].legend(loc="best", fontsize=8)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
