"""Sampling-based model-predictive control over a :class:`~ropedreamer_core.models.forecaster.Forecaster`.

The cross-entropy method (CEM) over the headings of the next ``horizon`` actions: every action
moves the held segment ``step_m`` (the training data's step, 50 mm) in the XY direction
``theta``; ``samples`` heading sequences are drawn from a Gaussian per step, forecast in one
batch, scored (:mod:`ropedreamer_core.planning.cost`), and the Gaussian refitted to the best
``elite_fraction`` of them, for up to ``iterations`` rounds or until ``time_budget_s`` is spent.
The next call starts from the previous best sequence shifted by one step (warm start).

A plan that the model does not expect to bring the rope closer to the goal than it is now is
returned with ``stop=True``: the controller then stops instead of wandering.

Risk (``spread_weight`` λ ≠ 0, models with a prior to sample): each round, the ``2 × elites``
best-scoring candidates are forecast ``spread_samples`` more times from the model's prior and
re-ranked by score + λ · spread (the plan and the elites come from them), the spread being the
RMS distance [m] of those samples from their mean at the candidate's scored step
(:func:`~ropedreamer_core.uncertainty.rms_spread_m`): λ > 0 prefers plans the model is sure of
(and stops when no sure plan beats staying), λ < 0 explores. The samples run through the eager
path, so a round costs more and fewer rounds fit the time budget (docs/planning.md).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import torch

from ropedreamer_core.planning.cost import ShapeCost
from ropedreamer_core.settings import setting
from ropedreamer_core.uncertainty import rms_spread_m


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """CEM settings; ``time_budget_s`` bounds one replanning step (at least one round runs).

    The settings' ranges are what the planner node and ``plan-eval`` accept; the planner itself
    takes any positive counts and budget (tests use a 1 us budget)."""

    samples: int = setting(256, "CEM samples per round", low=2, high=65_536)
    horizon: int = setting(10, "planned actions", low=1, high=1000)
    iterations: int = setting(3, "CEM rounds at most", low=1, high=100)
    elite_fraction: float = 0.1
    step_m: float = 0.05
    """Length of every action's XY move [m] (the data's; the models saw no other)."""
    time_budget_s: float = setting(0.2, "wall time per replanning step [s]", low=0.001, high=60.0, flag="time-budget")
    initial_std_rad: float = math.pi / 2
    min_std_rad: float = 0.05
    seed: int = setting(0, "sampling seed", low=0)
    spread_weight: float = setting(
        0.0, "risk: cost per metre of forecast spread (> 0 averse, < 0 exploring, 0 off)", low=-100.0, high=100.0
    )
    spread_samples: int = setting(4, "prior samples per re-ranked candidate (spread_weight not 0)", low=2, high=256)

    def __post_init__(self) -> None:
        for name in ("samples", "horizon", "iterations"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if not 0 < self.elite_fraction <= 1:
            raise ValueError(f"elite_fraction must be in (0, 1], got {self.elite_fraction}")
        if not self.step_m > 0:
            raise ValueError(f"step_m must be positive, got {self.step_m}")
        if not self.time_budget_s > 0:
            raise ValueError(f"time_budget_s must be positive, got {self.time_budget_s}")

    @property
    def elites(self) -> int:
        return max(1, round(self.elite_fraction * self.samples))


@dataclasses.dataclass(frozen=True)
class Plan:
    """A planning result: ``actions (H, 3)`` rows ``[segment, dx_m, dy_m]``, the forecast
    ``predicted (H, L, 3)`` [m] of them, their ``cost`` (:class:`ShapeCost`), ``best_step`` (the
    forecast step that scored it), the current rope's cost ``current_cost``, ``stop`` (no plan is
    expected to improve on the current rope), ``iterations`` run and wall ``seconds``."""

    actions: np.ndarray
    predicted: np.ndarray
    cost: float
    best_step: int
    current_cost: float
    stop: bool
    iterations: int
    seconds: float


def _wrap(angle: torch.Tensor) -> torch.Tensor:
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


class CEMPlanner:
    """CEM over a forecaster's batched rollouts (module docstring). ``forecaster`` needs
    ``observe`` and ``forecast`` (:class:`~ropedreamer_core.models.forecaster.Forecaster`, or a
    reference such as :class:`~ropedreamer_core.planning.policies.HoldLastState`)."""

    def __init__(self, forecaster, config: PlannerConfig | None = None, cost: ShapeCost | None = None):
        self.forecaster = forecaster
        self.config = config or PlannerConfig()
        self.cost = cost or ShapeCost()
        self.generator = torch.Generator().manual_seed(self.config.seed)
        self._previous: torch.Tensor | None = None  # best headings of the last plan, (H,)
        self.risk = bool(self.config.spread_weight) and bool(getattr(forecaster, "samples", False))
        warm_up = getattr(forecaster, "warm_up", None)
        if warm_up is not None:
            warm_up(self.config.samples)  # compile the batched fast path now, not at the first plan

    def reset(self) -> None:
        """Forget the warm start (a new goal or a new rope)."""
        self._previous = None

    def _actions(self, headings: torch.Tensor, held: int) -> torch.Tensor:
        """``headings (N, H)`` [rad] -> actions ``(N, H, 3)``."""
        step = self.config.step_m
        segment = torch.full_like(headings, float(held))
        return torch.stack([segment, step * torch.cos(headings), step * torch.sin(headings)], dim=-1)

    def _initial_mean(self, horizon: int) -> torch.Tensor:
        if self._previous is None:
            return torch.zeros(horizon)
        shifted = torch.cat([self._previous[1:], self._previous[-1:]])  # one action was executed
        return torch.cat([shifted, shifted[-1:].expand(max(0, horizon - len(shifted)))])[:horizon]

    def _with_spread(self, scores: torch.Tensor, steps: torch.Tensor, belief, plans: torch.Tensor) -> torch.Tensor:
        """``scores (N,)`` of the best ``2 × elites`` candidates plus λ · their spread (module
        docstring); the other candidates, whose spread is unknown, score +inf (they can be
        neither the plan nor an elite)."""
        c = self.config
        top = torch.topk(scores, min(len(scores), 2 * c.elites), largest=False).indices
        many = belief.expand(len(top))
        samples = self.forecaster.forecast_samples(many, plans[top], c.spread_samples, self.generator)
        spread = rms_spread_m(samples.numpy())[np.arange(len(top)), steps[top].numpy()]  # (len(top),) [m]
        ranked = torch.full_like(scores, math.inf)
        ranked[top] = scores[top] + c.spread_weight * torch.as_tensor(spread, dtype=scores.dtype)
        return ranked

    @torch.no_grad()
    def plan(
        self,
        points: np.ndarray,
        actions: np.ndarray,
        goal: np.ndarray,
        held: int,
        max_actions: int | None = None,
    ) -> Plan:
        """Plan from the observed window ``points (W, L, 3)`` [m], the ``actions (W-1, 3)`` between
        them, towards ``goal (L, 3)`` [m], moving segment ``held``; at most ``max_actions`` ahead."""
        begin = time.perf_counter()
        c = self.config
        horizon = c.horizon if max_actions is None else max(1, min(c.horizon, max_actions))
        belief = self.forecaster.observe(
            torch.as_tensor(points, dtype=torch.float32)[None], torch.as_tensor(actions, dtype=torch.float32)[None]
        )
        many = belief.expand(c.samples)
        goal_t = torch.as_tensor(goal, dtype=torch.float32)
        current_cost = self.cost.of_rope(torch.as_tensor(points[-1], dtype=torch.float32), goal_t)
        mean, std = self._initial_mean(horizon), torch.full((horizon,), c.initial_std_rad)
        if self._previous is not None:
            std = std / 2
        best = (math.inf, None, None, 0)
        rounds = 0
        while rounds < c.iterations:
            headings = mean + std * torch.randn(c.samples, horizon, generator=self.generator)
            headings[0] = mean  # the mean itself (the warm start in the first round) always competes
            plans = self._actions(headings, held)
            predicted = self.forecaster.forecast(many, plans)
            scores, steps = self.cost(predicted, goal_t)
            if self.risk:
                scores = self._with_spread(scores, steps, belief, plans)
            rounds += 1
            k = int(torch.argmin(scores))
            if float(scores[k]) < best[0]:
                best = (float(scores[k]), headings[k].clone(), predicted[k].clone(), int(steps[k]))
            elite = headings[torch.topk(scores, c.elites, largest=False).indices]
            unwrapped = mean + _wrap(elite - mean)
            mean = unwrapped.mean(0)
            std = unwrapped.std(0, unbiased=False).clamp_min(c.min_std_rad) if len(elite) > 1 else std
            if time.perf_counter() - begin >= c.time_budget_s:
                break
        score, headings, predicted, step = best
        if headings is None:
            tried = rounds * c.samples
            raise ValueError(f"no plan: the model forecast no finite rope for any of {tried} candidate plans")
        self._previous = headings
        return Plan(
            actions=self._actions(headings[None], held)[0].numpy().astype(np.float64),
            predicted=predicted.numpy(),
            cost=score,
            best_step=step,
            current_cost=current_cost,
            stop=score >= current_cost,
            iterations=rounds,
            seconds=time.perf_counter() - begin,
        )
