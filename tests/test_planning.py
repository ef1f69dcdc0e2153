"""The planning core: plan scores, CEM on a dynamics whose answer is known, the closed-loop
episodes of plan-eval (oracle, greedy, planning with the no-change model)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from ropedreamer_core.planning.cem import CEMPlanner, PlannerConfig
from ropedreamer_core.planning.cost import ShapeCost
from ropedreamer_core.planning.evaluation import make_episode, plan_eval, run_episode
from ropedreamer_core.planning.policies import MPC, Greedy, HoldLastState, Oracle
from ropedreamer_core.sim import RopeSimulator

L = 12
STRAIGHT = np.column_stack([0.01 * np.arange(L), np.zeros(L), np.zeros(L)])


class RigidRope(HoldLastState):
    """A dynamics that moves the whole rope with the held point: the best plan is obvious."""

    def forecast(self, belief, plans, steps=None):
        shift = torch.nn.functional.pad(plans[..., 1:].cumsum(1), (0, 1))  # (N, H, 3)
        return belief.latent.points[:, None] + shift[:, :, None]


def window(rope: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.stack([rope] * 5), np.tile([3.0, 0.0, 0.0], (4, 1))


def test_the_shape_cost_is_the_mean_point_distance_at_the_best_step():
    goal = torch.as_tensor(STRAIGHT, dtype=torch.float32)
    away = goal + torch.tensor([0.0, 0.03, 0.0])
    forecasts = torch.stack([torch.stack([away, goal, away]), torch.stack([away, away, away])])  # (2, 3, L, 3)
    scores, steps = ShapeCost()(forecasts, goal)
    assert scores.tolist() == pytest.approx([0.0, 0.03], abs=1e-6) and steps.tolist() == [1, 0]
    scores, _ = ShapeCost(action_weight=0.01)(forecasts, goal)
    assert scores.tolist() == pytest.approx([0.02, 0.04], abs=1e-6)  # two actions, one action


def test_a_crossing_the_goal_lacks_costs_the_topology_weight():
    goal = torch.as_tensor(STRAIGHT, dtype=torch.float32)
    looped = goal.clone()  # the far end folded back over the rope, 20 mm higher
    looped[8:, 0] = torch.tensor([0.06, 0.05, 0.04, 0.03])
    looped[8:, 1] = torch.tensor([0.01, 0.0, -0.01, -0.02])
    looped[8:, 2] = 0.02
    plain, _ = ShapeCost()(looped[None, None], goal)
    topological, _ = ShapeCost(topology_weight=0.5)(looped[None, None], goal)
    assert float(topological - plain) == pytest.approx(0.5)


def test_cem_finds_the_moves_that_reach_a_goal_and_stops_there():
    goal = STRAIGHT + [0.05 * math.cos(1.0) * 2, 0.05 * math.sin(1.0) * 2, 0.0]  # two 50 mm moves at 1 rad
    planner = CEMPlanner(RigidRope(), PlannerConfig(samples=128, horizon=4, iterations=6, time_budget_s=10.0))
    points, actions = window(STRAIGHT)
    plan = planner.plan(points, actions, goal, held=3)
    assert plan.actions.shape == (4, 3) and (plan.actions[:, 0] == 3).all()
    assert np.allclose(np.hypot(plan.actions[:, 1], plan.actions[:, 2]), 0.05)  # the data's step length
    assert plan.best_step == 1 and plan.cost < 0.005 and not plan.stop
    heading = math.atan2(plan.actions[0, 2], plan.actions[0, 1])
    assert abs(heading - 1.0) < 0.15
    at_goal, _ = window(goal)
    assert planner.plan(at_goal, actions, goal, held=3).stop  # nothing beats staying


def test_cem_warm_starts_from_the_previous_plan_and_keeps_to_its_time_budget():
    goal = STRAIGHT + [0.0, 0.15, 0.0]
    planner = CEMPlanner(RigidRope(), PlannerConfig(samples=64, horizon=4, iterations=50, time_budget_s=1e-6))
    points, actions = window(STRAIGHT)
    first = planner.plan(points, actions, goal, held=3)
    assert first.iterations == 1  # the budget stops it after one round
    headings = np.arctan2(first.actions[:, 2], first.actions[:, 1])
    shifted = planner._initial_mean(4).numpy()  # the next plan starts from this one, one action on
    assert np.allclose(np.exp(1j * shifted), np.exp(1j * np.r_[headings[1:], headings[-1]]), atol=1e-5)
    planner.reset()
    assert not planner._initial_mean(4).any()  # a new goal starts afresh


class NoisyWhenPushedUp(RigidRope):
    """A rigid rope whose prior samples scatter by as much as the plan has moved it in +y so far."""

    samples = True

    def forecast_samples(self, belief, plans, n, generator=None):
        mean = self.forecast(belief, plans)  # (N, H, L, 3)
        up = plans[..., 2].clamp_min(0).cumsum(1)  # (N, H) [m]
        noise = torch.randn(len(mean), n, mean.shape[1], 1, 3, generator=generator)
        return mean[:, None] + noise * up[:, None, :, None, None]


@pytest.mark.parametrize(("weight", "reaches"), [(0.0, True), (0.1, True), (10.0, False)])
def test_a_risk_averse_plan_pays_for_spread_and_stays_when_every_way_is_unsure(weight, reaches):
    goal = STRAIGHT + [0.0, 0.1, 0.0]  # two moves in +y, the noisy direction
    config = PlannerConfig(samples=128, horizon=2, iterations=6, time_budget_s=10.0, spread_weight=weight)
    plan = CEMPlanner(NoisyWhenPushedUp(), config).plan(*window(STRAIGHT), goal, held=3)
    assert plan.stop != reaches
    if reaches:  # straight up, the spread's price on top of a zero distance
        assert abs(math.atan2(plan.actions[0, 2], plan.actions[0, 1]) - math.pi / 2) < 0.15
        assert (plan.cost > 0.005) == (weight > 0) and plan.cost < 0.03
    # a model without a prior plans as if the weight were 0
    assert CEMPlanner(RigidRope(), config).plan(*window(STRAIGHT), goal, held=3).cost < 0.005


class BrokenModel(RigidRope):
    """A model whose forecasts are all NaN."""

    def forecast(self, belief, plans, steps=None):
        return super().forecast(belief, plans, steps) * math.nan


def test_cem_refuses_to_plan_when_no_forecast_is_finite():
    planner = CEMPlanner(BrokenModel(), PlannerConfig(samples=16, horizon=2, iterations=2))
    points, actions = window(STRAIGHT)
    with pytest.raises(ValueError, match="no finite rope for any of 32 candidate plans"):
        planner.plan(points, actions, STRAIGHT + [0.0, 0.1, 0.0], held=3)


@pytest.fixture(scope="module")
def sim():
    return RopeSimulator()


@pytest.mark.slow
def test_episodes_are_reproducible_and_the_oracle_reaches_its_goal(sim):
    episode = make_episode(sim, k=3, seed=11)
    again = make_episode(sim, k=3, seed=11)
    assert np.array_equal(episode.goal, again.goal) and episode.window_points.shape == (5, 70, 3)
    outcome = run_episode(sim, episode, Oracle())
    assert outcome.actions == 3 and outcome.rmse_mm < 1e-6  # the same physics state, the same actions


@pytest.mark.slow
def test_greedy_and_the_no_change_model_in_the_closed_loop(sim, tmp_path):
    controllers = {"greedy": Greedy(), "no-change MPC": MPC(CEMPlanner(HoldLastState(), PlannerConfig(samples=8)))}
    report = plan_eval(controllers, [3], 2, tmp_path, seed=5)
    rows = report["rows"][3]
    start = rows["greedy"]["start_rmse_mm_mean"]
    assert rows["no-change MPC"]["actions_mean"] == 0  # a model that predicts nothing never moves
    assert rows["no-change MPC"]["final_rmse_mm_mean"] == pytest.approx(start)
    assert rows["greedy"]["final_rmse_mm_mean"] < start  # moving the held point towards its goal helps
    assert (tmp_path / "plan_eval.md").read_text().count("| 3 |") == 3  # start row + two controllers
    assert (tmp_path / "plan_eval.png").stat().st_size > 10_000


def test_plan_eval_plans_with_each_risk_weight_beside_the_plain_cost(tmp_path):
    from ropedreamer_core.cli import main
    from ropedreamer_core.models.checkpoint import save_checkpoint
    from ropedreamer_core.models.io import ModelIO
    from ropedreamer_core.models.normalization import Normalizer
    from ropedreamer_core.models.registry import build_model, model_config

    torch.manual_seed(0)
    model = build_model(model_config("rssm-res-tiny"))  # untrained, the paper's 70 segments
    io = ModelIO(model.config, Normalizer.isotropic(model.config.state_dim, 0.05))
    save_checkpoint(tmp_path / "tiny.pt", "rssm-res-tiny", model, io, {"manifest_hash": "0" * 16}, {"epoch": 0})
    args = ["plan-eval", "--checkpoints", str(tmp_path / "tiny.pt"), "--ks", "2", "--episodes", "1"]
    args += ["--samples", "16", "--horizon", "2", "--spread-weights", "3", "--out", str(tmp_path / "eval")]
    assert main(args) == 0
    rows = json.loads((tmp_path / "eval" / "plan_eval.json").read_text())["rows"]["2"]
    assert {"MPC, rssm-res-tiny", "MPC, rssm-res-tiny, spread weight 3"} <= set(rows)
    assert rows["MPC, rssm-res-tiny, spread weight 3"]["episodes"] == 1
