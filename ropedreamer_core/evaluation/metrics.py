"""The forecast metrics, in one place: used by ``evaluate``, ``score-bag`` and the demos.

Rope states are ``(..., L, 3)`` arrays of points [m]; errors are reported in millimetres.
"""

from __future__ import annotations

import numpy as np
import torch

from ropedreamer_core.topology import gauss_code


def rmse_mm(predicted: np.ndarray | torch.Tensor, truth: np.ndarray) -> np.ndarray:
    """Root mean square point error over the rope [mm]: ``(..., L, 3)`` pairs -> ``(...)``."""
    error = np.asarray(predicted, dtype=np.float64) - np.asarray(truth, dtype=np.float64)
    return 1e3 * np.sqrt(np.square(error).sum(-1).mean(-1))


def link_error_mm(predicted: np.ndarray | torch.Tensor, link_length_m: float) -> np.ndarray:
    """Mean absolute deviation of the forecast links from their true length [mm]:
    ``(..., L, 3)`` -> ``(...)``. Zero for the kinematic chain; the points models can stretch."""
    links = np.linalg.norm(np.diff(np.asarray(predicted, dtype=np.float64), axis=-2), axis=-1)
    return 1e3 * np.abs(links - link_length_m).mean(-1)


def topology_matches(predicted: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """``(R, H)`` booleans: the Gauss codes of forecast and true rope are equal
    (inputs ``(R, H, L, 3)``)."""
    flat_p = predicted.reshape(-1, *predicted.shape[-2:])
    flat_t = truth.reshape(-1, *truth.shape[-2:])
    same = np.fromiter((gauss_code(p) == gauss_code(t) for p, t in zip(flat_p, flat_t)), dtype=bool, count=len(flat_p))
    return same.reshape(predicted.shape[:2])


def has_crossing(states: np.ndarray) -> np.ndarray:
    """``(R, H)`` booleans: the rope ``(R, H, L, 3)`` crosses itself in the XY projection."""
    flat = states.reshape(-1, *states.shape[-2:])
    return np.fromiter((gauss_code(s) != () for s in flat), dtype=bool, count=len(flat)).reshape(states.shape[:2])


def accuracy_on_crossing_states(matches: np.ndarray, crossing: np.ndarray) -> list[float | None]:
    """Per step, the share of ``matches (R, H)`` among the rollouts whose true state has a
    crossing (``crossing (R, H)``); None at steps without any."""
    hits, counts = (matches & crossing).sum(0), crossing.sum(0)
    return [round(float(h / c), 4) if c else None for h, c in zip(hits, counts)]


def coverage(mean: np.ndarray, radius: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Share of true points within each radius around the forecast mean: ``mean (B, H, L, 3)``
    [m], ``radius (B, Q, H, L)`` [m] (:func:`ropedreamer_core.uncertainty.spread_of`), ``truth
    (B, H, L, 3)`` [m] -> ``(Q, H)``."""
    error = np.linalg.norm(np.asarray(truth, dtype=np.float64) - mean, axis=-1)  # (B, H, L)
    return (error[:, None] <= radius).mean(axis=(0, 3))


def paired_difference_mm(rmse: np.ndarray, reference: np.ndarray, groups: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error [mm] of ``rmse - reference`` (both ``(R, H)``, per rollout and
    step, on the same rollouts), per step. Rollouts of one group (``groups (R,)``: their
    trajectory) share a trajectory and are not independent, so both are over the G group means:
    their mean, and their standard deviation over sqrt(G) (NaN for one group)."""
    difference = np.asarray(rmse, dtype=np.float64) - np.asarray(reference, dtype=np.float64)
    labels, index = np.unique(groups, return_inverse=True)
    sums = np.zeros((len(labels), difference.shape[1]))
    np.add.at(sums, index, difference)
    means = sums / np.bincount(index)[:, None]
    spread = means.std(0, ddof=1) / np.sqrt(len(labels)) if len(labels) > 1 else np.full(means.shape[1], np.nan)
    return means.mean(0), spread


def spearman(a: np.ndarray, b: np.ndarray) -> float | None:
    """Spearman's rank correlation of two 1-D arrays (ties broken by order); None for fewer than
    3 values."""
    if len(a) < 3:
        return None
    rank = lambda x: np.argsort(np.argsort(np.asarray(x)))  # noqa: E731
    return float(np.corrcoef(rank(a), rank(b))[0, 1])
