"""The open-loop protocol: which states warm up, which actions drive the forecast, the RMSE."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropedreamer_core.evaluation.metrics import link_error_mm, rmse_mm
from ropedreamer_core.evaluation.open_loop import open_loop_forecasts, rollout_starts


class IndexEcho:
    """Stands in for a Forecaster on data whose values are their own time index: ``observe``
    returns the index of the last observed state, ``forecast`` echoes each action's index."""

    def observe(self, points, actions):
        assert points.shape[1] == actions.shape[1] + 1
        assert np.all(actions[:, :, 1] == points[:, :-1, 0, 0])  # action j sits between states j, j+1
        return points[:, -1, 0, 0]

    def forecast(self, latent, plan):
        assert np.all(plan[:, 0, 1] == latent)  # the first planned action acts on the last seen state
        return torch.from_numpy(np.broadcast_to(plan[:, :, 1, None, None], (*plan.shape[:2], 4, 3)).copy())


def test_warmup_states_and_plan_actions_are_aligned():
    n, steps = 3, 101
    index = np.arange(steps, dtype=np.float64)
    states = np.broadcast_to(index[None, :, None, None], (n, steps, 4, 3)).copy()
    actions = np.zeros((n, steps - 1, 3))
    actions[:, :, 1] = index[:-1]
    starts = rollout_starts(n, steps, warmup=5, horizon=50, stride=23)
    assert starts.tolist() == [[t, k] for t in range(3) for k in (0, 23, 46)]
    predicted, truth = open_loop_forecasts(IndexEcho(), states, actions, starts, batch=4)
    assert predicted.shape == truth.shape == (9, 50, 4, 3)
    # action u_{j} produces state s_{j+1}: the echo of the actions is the truth shifted by one
    assert np.array_equal(predicted + 1, truth)
    assert truth[0, 0, 0, 0] == 5 and truth[-1, -1, 0, 0] == 100


def test_rollout_starts_refuse_trajectories_that_are_too_short_and_honour_the_limit():
    with pytest.raises(ValueError, match="spans 55 states but trajectories hold 21"):
        rollout_starts(2, 21, 5, 50, 10)
    assert len(rollout_starts(10, 101, 5, 50, 10, limit=7)) == 7


def test_rmse_is_the_root_mean_square_point_distance_in_mm():
    truth = np.zeros((2, 3, 10, 3))
    predicted = truth.copy()
    predicted[0, :, :, 0] = 0.003  # every point 3 mm off
    predicted[1, :, :5, 2] = 0.004  # half the points 4 mm off: sqrt(0.5 * 16) mm
    rmse = rmse_mm(predicted, truth)
    assert rmse.shape == (2, 3)
    assert np.allclose(rmse[0], 3.0) and np.allclose(rmse[1], np.sqrt(8.0))


def test_link_error_is_the_mean_deviation_from_the_link_length_in_mm():
    straight = np.column_stack([0.01 * np.arange(4), np.zeros(4), np.zeros(4)])  # 3 links of 10 mm
    stretched = straight.copy()
    stretched[3, 0] += 0.003  # the last link is 13 mm
    squeezed = straight.copy()
    squeezed[1:, 0] -= 0.002  # the first link is 8 mm
    np.testing.assert_allclose(
        link_error_mm(np.stack([straight, stretched, squeezed]), 0.01), [0.0, 1.0, 2.0 / 3.0], atol=1e-9
    )


class LaggingEcho(IndexEcho):
    """The echo, falling one more unit behind the truth (index) with every forecast step."""

    def forecast(self, latent, plan):
        echo = super().forecast(latent, plan)
        return echo - torch.arange(plan.shape[1], dtype=echo.dtype)[None, :, None, None]


def _index_data(n: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    index = np.arange(steps, dtype=np.float64)
    states = np.broadcast_to(index[None, :, None, None], (n, steps, 4, 3)).copy()
    actions = np.zeros((n, steps - 1, 3))
    actions[:, :, 1] = index[:-1]
    return states, actions


def test_mean_forecast_rmse_averages_every_rollout_and_step_and_shortens_the_horizon_to_the_data():
    from ropedreamer_core.evaluation.open_loop import mean_forecast_rmse_mm

    # step h (1-based) is h units behind on each axis: RMSE sqrt(3) h m, so the mean says which steps count
    states, actions = _index_data(2, 101)  # 3 rollouts each, 50 steps
    assert mean_forecast_rmse_mm(LaggingEcho(), states, actions) == pytest.approx(1e3 * np.sqrt(3) * 25.5)
    states, actions = _index_data(2, 21)  # 20 actions: 16 steps after the warm-up, one rollout each
    assert mean_forecast_rmse_mm(LaggingEcho(), states, actions) == pytest.approx(1e3 * np.sqrt(3) * 8.5)
    with pytest.raises(ValueError, match="leave no step to forecast after 5 warm-up states"):
        mean_forecast_rmse_mm(LaggingEcho(), states[:, :5], actions[:, :4])
