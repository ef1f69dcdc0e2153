"""The window-local frame: rope physics on a table does not depend on where the rope lies, so
states enter the model with the XY of their base point taken relative to an origin, the base
point of the first state of the window (``RSSMConfig.local_frame``).

In the state vector ``[p0, q1 ...]`` a shift of every point is a shift of ``p0`` alone.
"""

from __future__ import annotations

import torch


def window_origin(states: torch.Tensor) -> torch.Tensor:
    """Origins ``(B, 2)`` [m]: base-point XY of the first state of raw ``states (B, T, D)``."""
    return states[:, 0, :2]


def shift_xy(states: torch.Tensor, offset_xy: torch.Tensor) -> torch.Tensor:
    """Raw state vectors ``(B, T, D)`` with ``offset_xy (B, 2)`` [m] added to the base point."""
    return torch.cat([states[..., :2] + offset_xy[:, None, :], states[..., 2:]], dim=-1)
