"""What the planner decides, one goal at a time, free of ROS and of the model.

:class:`GoalKeeper` is fed with events, each with the time ``now`` [s, any monotonic clock]: a
goal, a rope state, an executed action, the held segment, a clock tick and the outcome of a CEM
decision it asked for. Each returns the decisions it settles, in order: :class:`PlanRequest`
(run CEM on this window, then hand the outcome to :meth:`GoalKeeper.planned`),
:class:`PublishPlan`, :class:`Status` (a line for the status topic and the log) and
:class:`Note` (a warning for the log only).

Plans are labelled ``G<goal>-<k>``: the first row only (``publish="first"``: the next decision
comes from the rope that row produced) or up to ``max_actions`` rows (``"whole"``: the next one
from the rope its last row produced, the warm start forgotten as more than one row ran). The
keeper plans from the state the executed action of the plan's last row names as its result. A
plan with no row executed within ``plan_timeout_s`` of its publication or of its previous row is
reported and planned again from the newest rope (on any event, a tick included), as is a plan a
reset of the rope dropped (on the next state). One decision runs at a time; a goal that arrives
while one runs makes its outcome stale: it is discarded and the new goal planned for.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from ropedreamer_core.evaluation.metrics import rmse_mm
from ropedreamer_core.history import ObservationHistory
from ropedreamer_core.messages.codec import ExecutedAction
from ropedreamer_core.perception import RopeInput

if TYPE_CHECKING:
    from ropedreamer_core.planning.cem import Plan


@dataclasses.dataclass(frozen=True)
class Status:
    """A line for the plan status topic and the log."""

    text: str


@dataclasses.dataclass(frozen=True)
class Note:
    """A warning for the log only (what the observation history could not pair)."""

    text: str


@dataclasses.dataclass(frozen=True, eq=False)
class PlanRequest:
    """Plan now from the window ``states (W, L, 3)`` [m] and the ``actions (W-1, 3)`` between
    them towards ``goal (L, 3)`` [m], moving ``held_segment``, at most ``max_actions`` ahead;
    forget the warm start first when ``reset``."""

    states: np.ndarray
    actions: np.ndarray
    goal: np.ndarray
    held_segment: int
    max_actions: int
    reset: bool


@dataclasses.dataclass(frozen=True, eq=False)
class PublishPlan:
    """Publish the plan ``plan_id`` of ``rows (N, 3)`` ``[segment, dx_m, dy_m]`` with its markers:
    the ``goal (L, 3)`` and the rope ``expected (L, 3)`` [m] the plan should reach."""

    plan_id: str
    rows: np.ndarray
    goal: np.ndarray
    expected: np.ndarray


Decision = Status | Note | PlanRequest | PublishPlan


@dataclasses.dataclass(frozen=True)
class Awaited:
    """The published plan the next decision waits for: its id, its last row, when it was
    published or its newest row executed [s], and the stamp of the state its last row produced
    once that row executed (None before)."""

    plan_id: str
    last_row: int
    since: float
    result: object = None
    bare_rows: int = 0
    """Bare executed actions (a robot's controller: no plan, no stamps) taken as its rows so far."""
    steps_after: int | None = None
    """Once its last row came bare: the history's step count that the state it produced makes."""


@dataclasses.dataclass(frozen=True)
class _Running:
    """The decision on the worker: for goal number ``goal``, from a rope ``error_mm`` from it,
    ``budget`` actions left, in ``publish`` mode."""

    goal: int
    error_mm: float
    budget: int
    publish: str


class GoalKeeper:
    """The planner's decisions (module docstring); its settings may change between events."""

    def __init__(
        self,
        warmup: int,
        goal_tolerance_m: float = 0.02,
        max_actions: int = 100,
        publish: str = "first",
        plan_timeout_s: float = 5.0,
        ropes: RopeInput | None = None,
    ):
        self.history = ObservationHistory(warmup)
        self.ropes = ropes
        """How states and goals are taken (exact or perceived); None: they come checked."""
        self.goal_tolerance_m = goal_tolerance_m
        """RMSE to the goal that counts as reached [m]."""
        self.max_actions = max_actions
        """Actions per goal before giving up."""
        self.publish = publish
        """``"first"`` or ``"whole"``: what each decision publishes."""
        self.plan_timeout_s = plan_timeout_s
        """Plan again when no row of the awaited plan executed for this long [s]."""
        self.held_segment: int | None = None
        """The segment plans move: from ``rope/held_segment``, else from the newest executed action."""
        self._held_published = False  # heard on rope/held_segment: the actions no longer say
        self.goal: np.ndarray | None = None
        """The current goal ``(L, 3)`` [m]; None when there is none or it ended."""
        self.goals = 0
        """Goals received (the G of plan ids)."""
        self.used = 0
        """Actions of the current goal's plans that were executed."""
        self.sent = 0
        """Plans published for the current goal (the k of plan ids)."""
        self.awaiting: Awaited | None = None
        self._running: _Running | None = None
        self._fresh = False  # the next decision forgets the warm start (a new goal)

    # ------------------------------------------------------------------------------ events
    def on_goal(self, goal: np.ndarray, now: float) -> list[Decision]:
        """A goal rope: it replaces the current one. ``(L, 3)`` [m], or any rope :attr:`ropes`
        takes (``ValueError`` for one it refuses)."""
        goal = self.ropes.goal(goal) if self.ropes is not None else goal
        self.goal, self.used, self.sent, self.awaiting, self._fresh = goal, 0, 0, None, True
        self.goals += 1
        return [Status(f"goal {self.goals} received")] + self._decide(now)

    def on_held_segment(self, segment: int, now: float) -> list[Decision]:
        """The segment the gripper holds, from ``rope/held_segment``: it wins over the actions'."""
        self.held_segment, self._held_published = segment, True
        return self._decide(now)

    def on_state(self, positions: np.ndarray, stamp: object, now: float) -> list[Decision]:
        """A rope state with its stamp: ``(L, 3)`` [m], or any rope :attr:`ropes` takes
        (``ValueError`` for one it refuses; a perceived rope makes a state once it settled)."""
        if self.ropes is None:
            texts = self.history.add_state(positions, stamp)
        else:
            texts, unsettled = self.ropes.into(self.history, positions, stamp)
            if texts is None:  # a frame of a rope that has not settled yet
                return [Note(unsettled)] if unsettled else []
        return [Note(text) for text in texts] + self._arrived(stamp, now)

    def on_executed(self, executed: ExecutedAction, now: float) -> list[Decision]:
        """An executed action; until ``rope/held_segment`` is heard, its segment is the held one."""
        if not self._held_published:
            self.held_segment = int(executed.action[0])
        if self.ropes is not None:
            self.ropes.front_end.action_executed(executed.action)
        decisions: list[Decision] = [Note(text) for text in self.history.add_action(executed)]
        awaited = self.awaiting
        if awaited is None:
            return decisions
        if executed.plan == awaited.plan_id:
            self.used += 1
            if executed.step != awaited.last_row:  # the timeout counts from its newest row
                self.awaiting = dataclasses.replace(awaited, since=now)
                return decisions
            # plan from the state this row produced (any, if it names none)
            self.awaiting = None if executed.result is None else dataclasses.replace(awaited, result=executed.result)
            return decisions + self._arrived(self.history.window().stamp if self.history.ready else None, now)
        if executed.reset:
            self.awaiting = None
            decisions.append(Status(f"plan {awaited.plan_id} dropped by a reset of the rope: planning again"))
        elif executed.plan is None and awaited.steps_after is None:  # a robot's bare action: the plan's next row
            self.used += 1
            rows = awaited.bare_rows + 1
            last = rows > awaited.last_row
            steps_after = self.history.steps + 1 if last else None  # plan from the state it produces, once paired
            self.awaiting = dataclasses.replace(awaited, since=now, bare_rows=rows, steps_after=steps_after)
            return decisions + self._arrived(None, now)
        return decisions

    def tick(self, now: float) -> list[Decision]:
        """The clock: a plan that stalled is planned again even when no message arrives."""
        return self._decide(now)

    def planned(self, outcome: Plan | Exception, now: float) -> list[Decision]:
        """The outcome of the running :class:`PlanRequest`: a ``Plan`` (see
        :class:`ropedreamer_core.planning.cem.Plan`) or the error the planner raised."""
        running, self._running = self._running, None
        if running is None:
            raise ValueError("no decision is running")
        if running.goal != self.goals:  # a newer goal arrived while it ran
            return self._decide(now)
        if isinstance(outcome, Exception):  # the model failed on this rope
            return self._finish(f"goal {self.goals} stopped: {outcome}")
        if outcome.stop:
            return self._finish(
                f"goal {self.goals} stopped: no plan is expected to bring the rope closer "
                f"(RMSE {running.error_mm:.1f} mm after {self.used} actions)"
            )
        plan_id = f"G{self.goals}-{self.sent}"
        self.sent += 1
        rows = outcome.actions[:1] if running.publish == "first" else outcome.actions[: running.budget]
        self.awaiting = Awaited(plan_id, len(rows) - 1, now)
        return [
            PublishPlan(plan_id, rows, self.goal, outcome.predicted[outcome.best_step]),
            Status(
                f"planning: plan {plan_id}, RMSE now {running.error_mm:.1f} mm, expected {1e3 * outcome.cost:.1f} mm "
                f"mean point distance after {outcome.best_step + 1} actions ({outcome.iterations} rounds, "
                f"{1e3 * outcome.seconds:.0f} ms)"
            ),
        ]

    # ----------------------------------------------------------------------------- decide
    def _arrived(self, stamp: object, now: float) -> list[Decision]:
        """Decide, now that the state with ``stamp`` is the window's newest (it may be the awaited one)."""
        awaited = self.awaiting
        if awaited is not None and awaited.result is not None and awaited.result == stamp:
            self.awaiting = None
        elif awaited is not None and awaited.steps_after is not None and self.history.steps >= awaited.steps_after:
            self.awaiting = None
        return self._decide(now)

    def _decide(self, now: float) -> list[Decision]:
        """Ask for the next plan, or end the goal, unless there is nothing to do yet."""
        if self.goal is None or not self.history.ready or self.held_segment is None or self._running is not None:
            return []
        decisions: list[Decision] = []
        if self.awaiting is not None:
            if now - self.awaiting.since < self.plan_timeout_s:
                return []
            decisions.append(
                Status(f"plan {self.awaiting.plan_id}: no row executed for {self.plan_timeout_s:g} s: planning again")
            )
            self.awaiting = None
        window = self.history.window()
        error_mm = float(rmse_mm(window.states[-1], self.goal))
        if error_mm <= 1e3 * self.goal_tolerance_m:
            return decisions + self._finish(
                f"goal {self.goals} reached: RMSE {error_mm:.1f} mm after {self.used} actions"
            )
        if self.used >= self.max_actions:
            return decisions + self._finish(
                f"goal {self.goals} given up after {self.used} actions (max_actions), RMSE {error_mm:.1f} mm"
            )
        budget = self.max_actions - self.used
        self._running = _Running(self.goals, error_mm, budget, self.publish)
        # "whole": the warm start assumes one executed action since the last plan
        reset, self._fresh = self._fresh or self.publish == "whole", False
        return decisions + [PlanRequest(window.states, window.actions, self.goal, self.held_segment, budget, reset)]

    def _finish(self, text: str) -> list[Decision]:
        self.goal = None
        return [Status(text)]
