"""The paper's open-loop protocol (section V-B): warm up on ground truth, then forecast blind.

A rollout takes ``warmup`` ground-truth states s_k..s_{k+w-1} with the actions between them, then
forecasts s_{k+w}..s_{k+w+H-1} from the actions u_{k+w-1}..u_{k+w+H-2} alone. With the defaults
(w = 5, H = 50) a rollout spans 55 states; a 100-action trajectory holds rollouts starting at
k = 0 and, with ``stride``, at later offsets (``ROLLOUT_STRIDE``, as ``evaluate`` scores them).
"""

from __future__ import annotations

import numpy as np

from ropedreamer_core.evaluation.metrics import rmse_mm
from ropedreamer_core.models.forecaster import Forecaster

WARMUP, HORIZON = 5, 50
ROLLOUT_STRIDE = 23
"""Offsets of the rollouts inside a 100-action trajectory: 0, 23, 46 (three rollouts each)."""


def rollout_starts(
    n_trajectories: int, n_states: int, warmup: int, horizon: int, stride: int, limit: int = 0
) -> np.ndarray:
    """``(R, 2)`` rows ``[trajectory, first_state]`` of the rollouts, trajectory-major, at most
    ``limit`` (0: all)."""
    span = warmup + horizon
    if span > n_states:
        raise ValueError(f"a rollout spans {span} states but trajectories hold {n_states}")
    rows = np.array(
        [(t, k) for t in range(n_trajectories) for k in range(0, n_states - span + 1, stride)], dtype=np.int64
    )
    return rows[:limit] if limit else rows


def open_loop_forecasts(
    forecaster: Forecaster,
    states: np.ndarray,
    actions: np.ndarray,
    starts: np.ndarray,
    warmup: int = WARMUP,
    horizon: int = HORIZON,
    batch: int = 256,
) -> tuple[np.ndarray, np.ndarray]:
    """Forecasts and ground truth ``(R, horizon, L, 3)`` [m] for rollouts ``starts`` of
    ``states (N, T+1, L, 3)`` and ``actions (N, T, 3)``."""
    predicted, truth = [], []
    for i in range(0, len(starts), batch):
        rows = starts[i : i + batch]
        t, k = rows[:, :1], rows[:, 1:2]
        observed = k + np.arange(warmup)
        future = k + warmup + np.arange(horizon)
        latent = forecaster.observe(states[t, observed], actions[t, observed[:, :-1]])
        predicted.append(forecaster.forecast(latent, actions[t, future - 1]).cpu().numpy())
        truth.append(states[t, future])
    return np.concatenate(predicted), np.concatenate(truth)


def reconstructions(
    forecaster: Forecaster,
    states: np.ndarray,
    actions: np.ndarray,
    starts: np.ndarray,
    warmup: int = WARMUP,
    batch: int = 256,
) -> tuple[np.ndarray, np.ndarray]:
    """The posterior's reconstruction of the last warm-up state and that state, ``(R, L, 3)`` [m]
    each, for the rollouts ``starts`` (models with a reconstruction decoder: the RSSMs)."""
    rebuilt, observed_last = [], []
    for i in range(0, len(starts), batch):
        rows = starts[i : i + batch]
        t, k = rows[:, :1], rows[:, 1:2]
        observed = k + np.arange(warmup)
        rebuilt.append(forecaster.reconstruct(states[t, observed], actions[t, observed[:, :-1]])[:, -1].cpu().numpy())
        observed_last.append(states[t[:, 0], observed[:, -1]])
    return np.concatenate(rebuilt), np.concatenate(observed_last)


def mean_forecast_rmse_mm(forecaster: Forecaster, states: np.ndarray, actions: np.ndarray) -> float:
    """RMSE [mm] of the open-loop forecasts of ``states (N, T+1, L, 3)`` and ``actions (N, T, 3)``,
    averaged over every rollout (``ROLLOUT_STRIDE`` apart) and every step of the horizon: 50
    steps, or as many as trajectories shorter than 55 states hold after the warm-up. What
    ``train --select-on forecast`` picks epochs by."""
    horizon = min(HORIZON, states.shape[1] - WARMUP)
    if horizon < 1:
        raise ValueError(
            f"trajectories of {states.shape[1]} states leave no step to forecast after {WARMUP} warm-up states"
        )
    starts = rollout_starts(len(states), states.shape[1], WARMUP, horizon, ROLLOUT_STRIDE)
    predicted, truth = open_loop_forecasts(forecaster, states, actions, starts, horizon=horizon)
    return float(rmse_mm(predicted, truth).mean())
