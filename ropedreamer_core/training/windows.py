"""Training windows: sub-sequences of trajectories, as (start, trajectory) index pairs."""

from __future__ import annotations

import numpy as np
import torch


def epoch_windows(n_trajectories: int, n_states: int, window: int, rng: np.random.Generator) -> np.ndarray:
    """Non-overlapping windows of ``window`` states covering each trajectory from a random offset,
    shuffled: ``(n, 2)`` rows ``[trajectory, first_state]``."""
    if window > n_states:
        raise ValueError(f"windows of {window} states do not fit trajectories of {n_states} states")
    rows = []
    for trajectory in range(n_trajectories):
        offset = int(rng.integers(0, n_states - window + 1)) % window
        rows += [(trajectory, start) for start in range(offset, n_states - window + 1, window)]
    rows = np.array(rows, dtype=np.int64)
    return rows[rng.permutation(len(rows))]


def fixed_windows(n_trajectories: int, n_states: int, window: int) -> np.ndarray:
    """Deterministic non-overlapping windows from state 0 (validation): ``(n, 2)``."""
    if window > n_states:
        raise ValueError(f"windows of {window} states do not fit trajectories of {n_states} states")
    return np.array(
        [(t, s) for t in range(n_trajectories) for s in range(0, n_states - window + 1, window)], dtype=np.int64
    )


def gather(
    states: torch.Tensor, actions: torch.Tensor, rows: np.ndarray, window: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """From ``states (N, T+1, D)`` and ``actions (N, T, 3)``, the windows of index ``rows``:
    ``states (n, window, D)`` and ``actions (n, window - 1, 3)``."""
    rows = torch.from_numpy(rows).to(states.device)
    t = rows[:, 0:1]
    s = rows[:, 1:2] + torch.arange(window, device=states.device)
    return states[t, s], actions[t, s[:, :-1]]
