"""Crossings of a rope's XY projection and its Gauss code (paper section V-C).

The rope is the open polyline through its L points (no closure segment); polyline segment k joins
points k and k+1. Two segments cross when their XY projections intersect and they are not
adjacent (|k - m| >= 2). At a crossing the heights of both strands are interpolated linearly along
their segments; the higher strand passes *over*.

Gauss code convention: walk the rope from point 0 to point L-1. Every crossing is met twice. The
crossings are numbered 1, 2, ... in the order they are first met; each meeting appends +n if the
strand being walked passes over there and -n if it passes under. One simple loop gives ``[1, -1]``
or ``[-1, 1]``; two crossings met as over, over, under, under give ``[1, 2, -1, -2]``.

Numerical conventions: segment k owns the half-open parameter range [0, 1) (the last segment also
owns its end point), so a crossing exactly through a vertex is counted once. Parallel segments are
detected with a tolerance relative to the segments' lengths, so the result does not depend on the
unit (metres or millimetres) and near-parallel crossings are kept.
"""

from __future__ import annotations

import dataclasses

import numpy as np

PARALLEL_TOLERANCE = 1e-9
"""|sin(angle)| between two segments below which they count as parallel (never crossing)."""


@dataclasses.dataclass(frozen=True)
class Crossings:
    """Crossings of one rope state; arrays of length ``n`` (number of crossings).

    ``arc_a < arc_b`` are the positions along the rope in segments (k + t) of the two strands,
    ``a_over`` says whether the strand at ``arc_a`` passes over, ``height_gap`` is |z_a - z_b| in
    the input's length unit.
    """

    arc_a: np.ndarray
    arc_b: np.ndarray
    a_over: np.ndarray
    height_gap: np.ndarray

    def __len__(self) -> int:
        return int(self.arc_a.size)


def find_crossings(points: np.ndarray) -> Crossings:
    """All crossings of the XY projection of ``points (L, 3)`` between non-adjacent segments."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 2:
        raise ValueError(f"points must have shape (L, 3) with L >= 2, got {points.shape}")
    n_seg = points.shape[0] - 1
    a, b = np.triu_indices(n_seg, k=2)
    start, delta = points[:-1], np.diff(points, axis=0)
    p, r = start[a, :2], delta[a, :2]
    q, s = start[b, :2], delta[b, :2]
    denom = r[:, 0] * s[:, 1] - r[:, 1] * s[:, 0]
    scale = np.linalg.norm(r, axis=1) * np.linalg.norm(s, axis=1)
    ok = np.abs(denom) > PARALLEL_TOLERANCE * scale
    qp = q - p
    safe = np.where(ok, denom, 1.0)
    t = (qp[:, 0] * s[:, 1] - qp[:, 1] * s[:, 0]) / safe
    u = (qp[:, 0] * r[:, 1] - qp[:, 1] * r[:, 0]) / safe
    last = n_seg - 1
    t_ok = (t >= 0.0) & ((t < 1.0) | ((a == last) & (t <= 1.0)))
    u_ok = (u >= 0.0) & ((u < 1.0) | ((b == last) & (u <= 1.0)))
    hit = ok & t_ok & u_ok
    a, b, t, u = a[hit], b[hit], t[hit], u[hit]
    z_a = start[a, 2] + t * delta[a, 2]
    z_b = start[b, 2] + u * delta[b, 2]
    return Crossings(arc_a=a + t, arc_b=b + u, a_over=z_a > z_b, height_gap=np.abs(z_a - z_b))


def gauss_code(points: np.ndarray) -> tuple[int, ...]:
    """Gauss code of ``points (L, 3)`` as a tuple of signed crossing numbers (see module doc)."""
    crossings = find_crossings(points)
    n = len(crossings)
    if n == 0:
        return ()
    arcs = np.concatenate([crossings.arc_a, crossings.arc_b])
    over = np.concatenate([crossings.a_over, ~crossings.a_over])
    ids = np.concatenate([np.arange(n), np.arange(n)])
    order = np.argsort(arcs, kind="stable")
    numbers: dict[int, int] = {}
    code = []
    for k in order:
        number = numbers.setdefault(int(ids[k]), len(numbers) + 1)
        code.append(number if over[k] else -number)
    return tuple(code)


def count_crossings(states: np.ndarray) -> np.ndarray:
    """Number of crossings of every state in ``states (..., L, 3)``; returns shape ``(...)``."""
    states = np.asarray(states)
    flat = states.reshape(-1, *states.shape[-2:])
    counts = np.fromiter((len(find_crossings(s)) for s in flat), dtype=np.int64, count=flat.shape[0])
    return counts.reshape(states.shape[:-2])
