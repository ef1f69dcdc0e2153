"""Dataset statistics: how crossing-rich the simulated trajectories are."""

from __future__ import annotations

import numpy as np

from ropedreamer_core.topology import count_crossings


def crossing_statistics(states: np.ndarray, after_step: int = 20) -> dict:
    """Crossing figures of ``states (N, T+1, L, 3)`` over the states with step index > ``after_step``.

    Returns the share of those states with at least one crossing, its min/median/max over
    trajectories and the histogram of crossing counts (``{count: number of states}``).
    """
    if states.ndim != 4:
        raise ValueError(f"states must have shape (N, T+1, L, 3), got {states.shape}")
    counts = count_crossings(states[:, after_step + 1 :])
    if counts.size == 0:
        raise ValueError(f"no states after step {after_step} (trajectories have {states.shape[1] - 1} actions)")
    per_trajectory = (counts > 0).mean(axis=1)
    values, freq = np.unique(counts, return_counts=True)
    return {
        "after_step": after_step,
        "states": int(counts.size),
        "share_with_crossing": float((counts > 0).mean()),
        "per_trajectory_share_min": float(per_trajectory.min()),
        "per_trajectory_share_median": float(np.median(per_trajectory)),
        "per_trajectory_share_max": float(per_trajectory.max()),
        "mean_crossings": float(counts.mean()),
        "count_histogram": {int(v): int(f) for v, f in zip(values, freq)},
    }
