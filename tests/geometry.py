"""Test helpers: closest distance between 3D line segments (capsule axes)."""

from __future__ import annotations

import numpy as np


def segment_distances(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Closest distance between segments p0-p1 and q0-q1, all ``(n, 3)``; returns ``(n,)``.

    Samples both segments densely (41 points each): exact to ~1e-3 of a link, plenty for a 1 mm
    tolerance on 10 mm links.
    """
    s = np.linspace(0.0, 1.0, 41)
    a = p0[:, None, :] + s[None, :, None] * (p1 - p0)[:, None, :]
    b = q0[:, None, :] + s[None, :, None] * (q1 - q0)[:, None, :]
    return np.linalg.norm(a[:, :, None, :] - b[:, None, :, :], axis=-1).min(axis=(1, 2))
