"""Forecast uncertainty: the spread of forecasts drawn from the RSSM's prior, and its calibration.

:meth:`~ropedreamer_core.models.forecaster.Forecaster.forecast_samples` draws n forecasts of a
plan; here they become, per step and rope point, the samples' mean and the radius around it
that holds a share q of them (:func:`spread_of`). A radius is *calibrated* when the true point
falls inside it a share q of the time. The raw prior is far from that (its spread at t = 1 is a
fraction of a millimetre, docs/uncertainty.md), so :class:`Calibration` scales each step's and
quantile's radius by a factor fitted on a validation split, and a checkpoint carries it.

Shapes: samples ``(B, n, H, L, 3)`` [m]; mean ``(B, H, L, 3)`` [m]; radius ``(B, Q, H, L)`` [m]
for the ``Q`` quantiles.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

QUANTILES = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
"""The shares of samples the radii hold: the reliability figure's; the reports quote 0.5 and 0.9."""


class Spread(NamedTuple):
    """Per step and point: the samples' ``mean (B, H, L, 3)`` [m] and ``radius (B, Q, H, L)`` [m]."""

    mean: np.ndarray
    radius: np.ndarray


def spread_of(samples: np.ndarray, quantiles: tuple[float, ...] = QUANTILES) -> Spread:
    """The mean of ``samples (B, n, H, L, 3)`` [m] and, per quantile q, the q-quantile of the
    samples' distances from it at each step and point."""
    samples = np.asarray(samples, dtype=np.float64)
    mean = samples.mean(axis=1)
    distance = np.linalg.norm(samples - mean[:, None], axis=-1)  # (B, n, H, L)
    radius = np.quantile(distance, quantiles, axis=1)  # (Q, B, H, L)
    return Spread(mean, np.moveaxis(radius, 0, 1))


def rms_spread_m(samples: np.ndarray) -> np.ndarray:
    """Per rollout and step, the RMS over points and samples of the samples' distance from their
    mean [m]: ``(B, n, H, L, 3)`` -> ``(B, H)``."""
    samples = np.asarray(samples, dtype=np.float64)
    squared = np.square(samples - samples.mean(axis=1, keepdims=True)).sum(-1)  # (B, n, H, L)
    return np.sqrt(squared.mean(axis=(1, 3)))


@dataclasses.dataclass(frozen=True)
class Calibration:
    """Per quantile and step, the factor ``scale (Q, H)`` that makes the radius hold a share q of
    the true points on the split it was fitted on."""

    quantiles: tuple[float, ...]
    scale: np.ndarray

    @classmethod
    def fit(cls, spread: Spread, truth: np.ndarray, quantiles: tuple[float, ...] = QUANTILES) -> "Calibration":
        """The factors from forecasts ``spread`` of ``truth (B, H, L, 3)`` [m] (a validation split):
        per step, the q-quantile of (true distance / radius) over rollouts and points."""
        error = np.linalg.norm(np.asarray(truth, dtype=np.float64) - spread.mean, axis=-1)  # (B, H, L)
        ratio = error[:, None] / np.maximum(spread.radius, 1e-9)  # (B, Q, H, L)
        scale = np.stack([np.quantile(ratio[:, k], q, axis=(0, 2)) for k, q in enumerate(quantiles)])
        return cls(tuple(quantiles), scale)

    def apply(self, spread: Spread) -> Spread:
        """``spread`` with its radii scaled; steps beyond the calibration's take its last step's
        factors. Its quantiles must be the calibration's."""
        steps, fitted = spread.radius.shape[2], self.scale.shape[1]
        if spread.radius.shape[1] != len(self.quantiles):
            raise ValueError(f"the calibration is for {len(self.quantiles)} quantiles, not {spread.radius.shape[1]}")
        scale = self.scale[:, np.minimum(np.arange(steps), fitted - 1)]
        return Spread(spread.mean, spread.radius * scale[None, :, :, None])

    def to_dict(self) -> dict:
        """Plain lists, as a checkpoint stores them (``torch.load(weights_only=True)`` reads them)."""
        return {"quantiles": list(self.quantiles), "scale": self.scale.round(6).tolist()}

    @classmethod
    def from_dict(cls, record: dict) -> "Calibration":
        scale = np.asarray(record["scale"], dtype=np.float64)
        quantiles = tuple(float(q) for q in record["quantiles"])
        if scale.ndim != 2 or scale.shape[0] != len(quantiles):
            raise ValueError(f"a calibration needs one row of scales per quantile, got shape {scale.shape}")
        return cls(quantiles, scale)


def forecast_radius_m(
    forecaster,
    belief,
    plan: np.ndarray,
    n: int,
    calibration: Calibration | None,
    quantile: float = 0.9,
    generator=None,
) -> np.ndarray:
    """Per step and point of the forecast of ``plan (H, 3)`` from ``belief``, the radius [m]
    around the mean of ``n`` sampled forecasts that holds a share ``quantile`` of them (scaled by
    ``calibration`` when given): ``(H, L)``. What the predictor publishes on ``rope/forecast/spread``."""
    quantiles = calibration.quantiles if calibration is not None else QUANTILES
    if quantile not in quantiles:
        raise ValueError(f"quantile {quantile} is not one of {quantiles}")
    samples = forecaster.forecast_samples(belief, np.asarray(plan)[None], n, generator).cpu().numpy()
    spread = spread_of(samples, quantiles)
    if calibration is not None:
        spread = calibration.apply(spread)
    return spread.radius[0, quantiles.index(quantile)]


BAND_EVERY = 10
"""The spread's RViz bands are drawn at every 10th forecast step and the last."""


def spread_bands(positions: np.ndarray, radius: np.ndarray) -> dict[int, np.ndarray]:
    """The bands (:func:`spread_band`) of a forecast ``positions (H, L, 3)`` [m] with its
    ``radius (H, L)`` [m] at every :data:`BAND_EVERY`-th step and the last: step (0-based) ->
    triangles ``(6 (L - 1), 3)`` [m]. What the predictor publishes on ``rope/forecast/spread/markers``."""
    positions, radius = np.asarray(positions, dtype=np.float64), np.asarray(radius, dtype=np.float64)
    if positions.ndim != 3 or radius.shape != positions.shape[:2]:
        raise ValueError(f"a spread needs positions (H, L, 3) and radii (H, L), got {positions.shape}, {radius.shape}")
    horizon = len(positions)
    steps = sorted({*range(BAND_EVERY - 1, horizon, BAND_EVERY), horizon - 1} - {-1})
    return {k: spread_band(positions[k], radius[k]) for k in steps}


def band_edges(points: np.ndarray, radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two edges ``(L, 3)`` [m] of the band ``radius (L,)`` [m] to either side of a rope
    ``points (L, 3)`` [m] in the table's plane: each point moved by its radius perpendicular (in
    XY) to the rope's direction there (central differences; where the rope runs straight up, +x)."""
    points, radius = np.asarray(points, dtype=np.float64), np.asarray(radius, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or radius.shape != points.shape[:1] or len(points) < 2:
        raise ValueError(f"a band needs points (L, 3) with L >= 2 and radii (L,), got {points.shape}, {radius.shape}")
    tangent = np.gradient(points[:, :2], axis=0)
    length = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = np.where(length > 1e-12, tangent / np.maximum(length, 1e-12), [1.0, 0.0])
    side = np.column_stack([-tangent[:, 1], tangent[:, 0], np.zeros(len(points))]) * radius[:, None]
    return points + side, points - side


def spread_band(points: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """The band of :func:`band_edges` as triangles for RViz: ``(6 (L - 1), 3)`` [m], two per link."""
    left, right = band_edges(points, radius)
    triangles = np.stack([left[:-1], right[:-1], left[1:], right[:-1], right[1:], left[1:]], axis=1)
    return triangles.reshape(-1, 3)
