"""How well the sampled forecasts' spread says their error (``evaluate --samples``,
``ropedreamer calibrate``).

Per rollout of the open-loop protocol, n forecasts are drawn from the model's prior
(:meth:`~ropedreamer_core.models.forecaster.Forecaster.forecast_samples`). Measured:

- coverage per step: the share of true points within the q-radius around the samples' mean
  (:func:`ropedreamer_core.uncertainty.spread_of`), for every q of
  :data:`~ropedreamer_core.uncertainty.QUANTILES`; calibrated when it is q;
- the sample mean's RMSE per step, beside the plain (prior-mean) forecast's;
- spread against error: Spearman's rank correlation across rollouts, at each reported step, of
  the samples' RMS spread and the sample mean's RMSE.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from ropedreamer_core.evaluation.metrics import coverage, rmse_mm, spearman
from ropedreamer_core.evaluation.open_loop import HORIZON, WARMUP
from ropedreamer_core.models.forecaster import Forecaster
from ropedreamer_core.uncertainty import QUANTILES, Calibration, Spread, rms_spread_m, spread_of

REPORTED_QUANTILES = (0.5, 0.9)
REPORTED_STEPS = (1, 10, 50)
SAMPLE_SEED = 0


def sampled_spreads(
    forecaster: Forecaster,
    states: np.ndarray,
    actions: np.ndarray,
    starts: np.ndarray,
    n: int,
    seed: int = SAMPLE_SEED,
    batch: int = 8,
) -> tuple[Spread, np.ndarray, float]:
    """The spread of ``n`` sampled forecasts per rollout ``starts`` of ``states (N, T+1, L, 3)``:
    :class:`Spread` over all rollouts, their RMS spread ``(R, H)`` [m], and the seconds per
    rollout's ``n`` samples."""
    generator = torch.Generator(device=forecaster.device).manual_seed(seed)
    means, radii, rms, seconds = [], [], [], 0.0
    for i in range(0, len(starts), batch):
        rows = starts[i : i + batch]
        t, k = rows[:, :1], rows[:, 1:2]
        observed = k + np.arange(WARMUP)
        future = k + WARMUP + np.arange(HORIZON)
        start = time.perf_counter()
        belief = forecaster.observe(states[t, observed], actions[t, observed[:, :-1]])
        samples = forecaster.forecast_samples(belief, actions[t, future - 1], n, generator).cpu().numpy()
        seconds += time.perf_counter() - start
        spread = spread_of(samples)
        means.append(spread.mean)
        radii.append(spread.radius)
        rms.append(rms_spread_m(samples))
    return Spread(np.concatenate(means), np.concatenate(radii)), np.concatenate(rms), seconds / len(starts)


def uncertainty_metrics(
    spread: Spread,
    rms: np.ndarray,
    truth: np.ndarray,
    plain_rmse_mm: list[float],
    calibration: Calibration | None,
) -> dict:
    """The report's ``uncertainty`` record of sampled forecasts ``spread``/``rms``
    (:func:`sampled_spreads`) of ``truth (R, H, L, 3)``, beside the plain forecast's RMSE."""
    mean_rmse = rmse_mm(spread.mean, truth)  # (R, H)
    per_step = mean_rmse.mean(0)
    record = {
        "quantiles": list(QUANTILES),
        "coverage": coverage(spread.mean, spread.radius, truth).round(4).tolist(),
        "sample_mean_rmse_mm": per_step.round(3).tolist(),
        "steps": list(REPORTED_STEPS),
        "sample_mean_over_plain": [round(float(per_step[s - 1] / plain_rmse_mm[s - 1]), 3) for s in REPORTED_STEPS],
        "spread_error_spearman": [_rounded(spearman(rms[:, s - 1], mean_rmse[:, s - 1])) for s in REPORTED_STEPS],
        "rms_spread_mm": (1e3 * rms.mean(0)).round(3).tolist(),
    }
    if calibration is not None:
        calibrated = calibration.apply(spread)
        record["coverage_calibrated"] = coverage(calibrated.mean, calibrated.radius, truth).round(4).tolist()
    return record


def _rounded(value: float | None) -> float | None:
    return None if value is None else round(value, 3)


def fit_calibration(forecaster: Forecaster, states, actions, starts, n: int) -> tuple[Calibration, dict]:
    """A :class:`Calibration` fitted on rollouts ``starts`` (of a validation split), and the raw
    and fitted coverage there."""
    spread, _, _ = sampled_spreads(forecaster, states, actions, starts, n)
    truth = states[starts[:, :1], starts[:, 1:2] + WARMUP + np.arange(HORIZON)]
    calibration = Calibration.fit(spread, truth)
    fitted = calibration.apply(spread)
    return calibration, {
        "raw": coverage(spread.mean, spread.radius, truth).round(4).tolist(),
        "calibrated": coverage(fitted.mean, fitted.radius, truth).round(4).tolist(),
    }
