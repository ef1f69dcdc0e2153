"""Controllers that pick the next action from the observed rope and a goal, for ``plan-eval``.

Each has ``act(points, actions, goal, held, remaining) -> (action (3,) or None to stop, seconds)``
with the observed window ``points (W, L, 3)`` [m] and ``actions (W-1, 3)``, ``goal (L, 3)`` [m],
the held segment and the number of actions still allowed. ``reset(goal_actions)`` starts an
episode (``goal_actions``: the sequence that made the goal, which only the oracle may read).

- :class:`MPC`: the CEM planner over a forecaster, first action of each plan (replans every step);
- :class:`Oracle`: the sequence that generated the goal;
- :class:`Greedy`: model-free, moves the held point straight towards its place in the goal;
- :class:`RandomActions`: as many random actions as the goal took (the data's distribution).

:class:`HoldLastState` is the "no change" reference model for :class:`MPC`: it forecasts the
current rope at every step, so planning with it shows what a model is worth.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np
import torch

from ropedreamer_core.models.forecaster import Belief
from ropedreamer_core.models.frames import WindowFrame
from ropedreamer_core.planning.cem import CEMPlanner
from ropedreamer_core.sim.protocol import ACTION_STEP_M


class _LastRope(NamedTuple):
    points: torch.Tensor  # (B, L, 3) [m]


class HoldLastState:
    """A forecaster that predicts no change: every step is the last observed rope."""

    def observe(self, points: torch.Tensor, actions: torch.Tensor) -> Belief:
        last = points[:, -1]
        return Belief(_LastRope(last), WindowFrame(last.new_zeros(len(last), 2), last.new_zeros(len(last))))

    def forecast(self, belief: Belief, plans: torch.Tensor, steps: list[int] | None = None) -> torch.Tensor:
        horizon = plans.shape[1] if steps is None else len(steps)
        return belief.latent.points[:, None].expand(-1, horizon, -1, -1)


class MPC:
    """Replans with ``planner`` before every action and executes the plan's first one."""

    def __init__(self, planner: CEMPlanner):
        self.planner = planner
        self.last_plan = None

    def reset(self, goal_actions: np.ndarray) -> None:
        self.planner.reset()

    def act(self, points, actions, goal, held: int, remaining: int):
        plan = self.planner.plan(points, actions, goal, held, max_actions=remaining)
        self.last_plan = plan
        return (None if plan.stop else plan.actions[0]), plan.seconds


class Oracle:
    """Executes the actions that generated the goal."""

    def reset(self, goal_actions: np.ndarray) -> None:
        self.queue = list(goal_actions)

    def act(self, points, actions, goal, held: int, remaining: int):
        return (self.queue.pop(0) if self.queue else None), 0.0


class Greedy:
    """Moves the held point ``step_m`` straight towards its goal position; stops within half a step."""

    def __init__(self, step_m: float = ACTION_STEP_M):
        self.step_m = step_m

    def reset(self, goal_actions: np.ndarray) -> None:
        pass

    def act(self, points, actions, goal, held: int, remaining: int):
        begin = time.perf_counter()
        gap = goal[held, :2] - points[-1][held, :2]
        distance = float(np.hypot(*gap))
        if distance < self.step_m / 2:
            return None, time.perf_counter() - begin
        heading = math.atan2(gap[1], gap[0])
        action = np.array([held, self.step_m * math.cos(heading), self.step_m * math.sin(heading)])
        return action, time.perf_counter() - begin


class RandomActions:
    """As many random actions as the goal's sequence had, headings uniform (the data's)."""

    def __init__(self, seed: int = 0, step_m: float = ACTION_STEP_M):
        self.rng = np.random.default_rng(seed)
        self.step_m = step_m

    def reset(self, goal_actions: np.ndarray) -> None:
        self.left = len(goal_actions)

    def act(self, points, actions, goal, held: int, remaining: int):
        if self.left == 0:
            return None, 0.0
        self.left -= 1
        heading = self.rng.uniform(0.0, 2.0 * math.pi)
        return np.array([held, self.step_m * math.cos(heading), self.step_m * math.sin(heading)]), 0.0
