"""The planner's decisions (ropedreamer_core.runtime.goal_keeper) on hand-made events, with a fake
CEM outcome: requests, plan ids and rows, the end of a goal, the stall timeout on the clock alone,
resets and a goal that arrives while a decision runs."""

from __future__ import annotations

import dataclasses

import numpy as np

from ropedreamer_core.messages.codec import ExecutedAction
from ropedreamer_core.runtime.goal_keeper import GoalKeeper, Note, PlanRequest, PublishPlan, Status

HELD = 1
GOAL_Y = 0.05


def rope(y: float) -> np.ndarray:
    """A straight 4-point rope (10 mm links) along x at height ``y`` [m]."""
    return np.column_stack([0.01 * np.arange(4), np.full(4, y), np.zeros(4)])


GOAL = rope(GOAL_Y)


@dataclasses.dataclass(frozen=True)
class FakePlan:
    """What the keeper reads of a ``cem.Plan``: three rows of +10 mm in y, expected 12 mm away."""

    actions: np.ndarray = dataclasses.field(
        default_factory=lambda: np.array([[HELD, 0.0, 0.01 * k] for k in (1, 2, 3)])
    )
    predicted: np.ndarray = dataclasses.field(default_factory=lambda: np.stack([rope(0.01 * k) for k in (1, 2, 3)]))
    cost: float = 0.012
    best_step: int = 2
    stop: bool = False
    iterations: int = 2
    seconds: float = 0.123


def step(plan: str | None, row: int | None, source: float, result: float, reset: bool = False) -> ExecutedAction:
    """The sim's executed action from the state stamped ``source`` to the one stamped ``result``."""
    return ExecutedAction(np.array([HELD, 0.0, 0.01]), source, result, reset, plan, row)


def planning(plan_id: str, rmse_now_mm: float) -> Status:
    return Status(
        f"planning: plan {plan_id}, RMSE now {rmse_now_mm:.1f} mm, expected 12.0 mm mean point distance "
        "after 3 actions (2 rounds, 123 ms)"
    )


def assert_request(decision, states: list[np.ndarray], goal: np.ndarray, max_actions: int, reset: bool) -> None:
    assert isinstance(decision, PlanRequest)
    np.testing.assert_array_equal(decision.states, np.stack(states))
    assert decision.actions.shape == (len(states) - 1, 3)
    np.testing.assert_array_equal(decision.goal, goal)
    assert (decision.held_segment, decision.max_actions, decision.reset) == (HELD, max_actions, reset)


def assert_publish(decision, plan_id: str, rows: int) -> None:
    assert isinstance(decision, PublishPlan) and decision.plan_id == plan_id
    np.testing.assert_array_equal(decision.rows, FakePlan().actions[:rows])
    np.testing.assert_array_equal(decision.goal, GOAL)
    np.testing.assert_array_equal(decision.expected, rope(0.03))  # predicted[best_step]


def ready_keeper(**settings) -> GoalKeeper:
    """A keeper that knows the held segment and the rope ``rope(0)`` stamped 0.0, and no goal."""
    keeper = GoalKeeper(warmup=5, **settings)
    assert keeper.on_held_segment(HELD, now=0.0) == []
    assert keeper.on_state(rope(0.0), 0.0, now=0.0) == []
    return keeper


def published_keeper(**settings) -> GoalKeeper:
    """A ready keeper that received ``GOAL`` and published plan G1-0 at t = 10 s."""
    keeper = ready_keeper(**settings)
    received, request = keeper.on_goal(GOAL, now=10.0)
    assert received == Status("goal 1 received")
    assert_request(request, [rope(0.0)], GOAL, max_actions=settings.get("max_actions", 100), reset=True)
    keeper.planned(FakePlan(), now=10.0)
    return keeper


def test_a_goal_is_planned_for_and_the_first_row_published():
    keeper = ready_keeper()
    received, request = keeper.on_goal(GOAL, now=1.0)
    assert received == Status("goal 1 received")
    assert_request(request, [rope(0.0)], GOAL, max_actions=100, reset=True)
    publish, status = keeper.planned(FakePlan(), now=1.2)
    assert_publish(publish, "G1-0", rows=1)
    assert status == planning("G1-0", 50.0)
    assert keeper.sent == 1 and keeper.awaiting.since == 1.2


def test_the_state_the_last_row_produced_brings_the_next_request_in_either_order():
    keeper = published_keeper()
    assert keeper.on_state(rope(0.0), 0.5, now=10.1) == []  # the rest state republished: still waiting
    assert keeper.on_executed(step("G1-0", 0, source=0.5, result=1.0), now=10.2) == []  # its state not here yet
    (request,) = keeper.on_state(rope(0.01), 1.0, now=10.3)
    assert_request(request, [rope(0.0), rope(0.01)], GOAL, max_actions=99, reset=False)  # warm start kept
    publish, status = keeper.planned(FakePlan(), now=10.4)
    assert_publish(publish, "G1-1", rows=1)
    assert status == planning("G1-1", 40.0)

    assert keeper.on_state(rope(0.02), 2.0, now=10.5) == []  # the state before its action: no pairing yet
    (request,) = keeper.on_executed(step("G1-1", 0, source=1.0, result=2.0), now=10.6)
    assert_request(request, [rope(0.0), rope(0.01), rope(0.02)], GOAL, max_actions=98, reset=False)
    assert keeper.used == 2


def test_whole_plans_wait_for_their_last_row_and_time_out_from_their_newest_row():
    keeper = ready_keeper(publish="whole", max_actions=2, plan_timeout_s=0.5)
    keeper.on_goal(GOAL, now=10.0)
    publish, _ = keeper.planned(FakePlan(), now=10.0)
    assert_publish(publish, "G1-0", rows=2)  # two of the three rows: max_actions
    assert keeper.on_executed(step("G1-0", 0, source=0.0, result=1.0), now=10.3) == []
    assert keeper.on_state(rope(0.01), 1.0, now=10.3) == []  # not the last row's state
    assert keeper.tick(now=10.7) == []  # 0.4 s after its newest row
    assert keeper.on_executed(step("G1-0", 1, source=1.0, result=2.0), now=10.75) == []
    assert keeper.on_state(rope(0.02), 2.0, now=10.75) == [
        Status("goal 1 given up after 2 actions (max_actions), RMSE 30.0 mm")
    ]


def test_whole_mode_asks_for_a_fresh_warm_start_every_time():
    keeper = published_keeper(publish="whole")
    keeper.on_executed(step("G1-0", 0, source=0.0, result=1.0), now=10.1)
    keeper.on_state(rope(0.01), 1.0, now=10.1)
    keeper.on_executed(step("G1-0", 1, source=1.0, result=2.0), now=10.2)
    keeper.on_state(rope(0.02), 2.0, now=10.2)
    assert keeper.on_executed(step("G1-0", 2, source=2.0, result=3.0), now=10.3) == []
    (request,) = keeper.on_state(rope(0.03), 3.0, now=10.3)
    assert_request(request, [rope(y) for y in (0.0, 0.01, 0.02, 0.03)], GOAL, max_actions=97, reset=True)


def test_a_rope_within_the_tolerance_reaches_the_goal():
    keeper = published_keeper(goal_tolerance_m=0.04)
    keeper.on_executed(step("G1-0", 0, source=0.0, result=1.0), now=10.1)
    assert keeper.on_state(rope(0.015), 1.0, now=10.1) == [Status("goal 1 reached: RMSE 35.0 mm after 1 actions")]
    assert keeper.goal is None
    assert keeper.on_state(rope(0.0), 2.0, now=10.2) == [] and keeper.tick(now=100.0) == []


def test_max_actions_gives_up():
    keeper = published_keeper(max_actions=1)
    keeper.on_executed(step("G1-0", 0, source=0.0, result=1.0), now=10.1)
    assert keeper.on_state(rope(0.01), 1.0, now=10.1) == [
        Status("goal 1 given up after 1 actions (max_actions), RMSE 40.0 mm")
    ]


def test_cem_saying_stop_or_failing_stops_the_goal():
    keeper = ready_keeper()
    keeper.on_goal(GOAL, now=1.0)
    assert keeper.planned(FakePlan(stop=True), now=1.1) == [
        Status("goal 1 stopped: no plan is expected to bring the rope closer (RMSE 50.0 mm after 0 actions)")
    ]
    assert keeper.tick(now=100.0) == [] and keeper.sent == 0
    keeper.on_goal(GOAL, now=101.0)
    assert keeper.planned(ValueError("no plan: no finite rope"), now=101.1) == [
        Status("goal 2 stopped: no plan: no finite rope")
    ]
    assert keeper.on_state(rope(0.0), 1.0, now=102.0) == []


def test_a_stalled_plan_is_planned_again_on_a_tick_alone():
    keeper = published_keeper(plan_timeout_s=0.5)
    assert keeper.tick(now=10.4) == []
    stalled, request = keeper.tick(now=10.5)
    assert stalled == Status("plan G1-0: no row executed for 0.5 s: planning again")
    assert_request(request, [rope(0.0)], GOAL, max_actions=100, reset=False)
    assert keeper.tick(now=20.0) == []  # the decision is running: never asked twice
    publish, _ = keeper.planned(FakePlan(), now=20.1)
    assert_publish(publish, "G1-1", rows=1)  # a new id, not the lost one again


def test_a_reset_drops_the_awaited_plan_and_the_reset_rope_is_planned_from():
    keeper = published_keeper()
    reset = step(None, None, source=0.0, result=1.0, reset=True)
    assert keeper.on_executed(reset, now=10.1) == [Status("plan G1-0 dropped by a reset of the rope: planning again")]
    assert keeper.awaiting is None
    note, request = keeper.on_state(rope(0.01), 1.0, now=10.2)
    assert note == Note("history restarted: sim reset after the unstable action [1.0, 0.0, 0.01]")
    assert_request(request, [rope(0.01)], GOAL, max_actions=100, reset=False)


def test_a_goal_that_arrives_while_a_decision_runs_makes_it_stale():
    keeper = ready_keeper()
    keeper.on_goal(GOAL, now=1.0)
    other = rope(-0.05)
    assert keeper.on_goal(other, now=1.05) == [Status("goal 2 received")]  # CEM runs: no second request
    assert keeper.on_state(rope(0.0), 0.5, now=1.08) == [] and keeper.tick(now=1.09) == []
    (request,) = keeper.planned(FakePlan(), now=1.1)  # for goal 1: discarded
    assert_request(request, [rope(0.0)], other, max_actions=100, reset=True)
    publish, status = keeper.planned(FakePlan(), now=1.3)
    assert isinstance(publish, PublishPlan) and publish.plan_id == "G2-0"
    np.testing.assert_array_equal(publish.goal, other)
    assert status == planning("G2-0", 50.0)


def test_nothing_is_requested_before_the_held_segment_and_a_rope():
    keeper = GoalKeeper(warmup=5)
    assert keeper.on_goal(GOAL, now=0.0) == [Status("goal 1 received")]
    assert keeper.on_state(rope(0.0), 0.0, now=0.1) == [] and keeper.tick(now=0.2) == []  # no held segment
    (request,) = keeper.on_held_segment(HELD, now=0.3)
    assert_request(request, [rope(0.0)], GOAL, max_actions=100, reset=True)

    keeper = GoalKeeper(warmup=5)
    assert keeper.on_held_segment(HELD, now=0.0) == []
    assert keeper.on_goal(GOAL, now=0.1) == [Status("goal 1 received")] and keeper.tick(now=0.2) == []  # no rope
    (request,) = keeper.on_state(rope(0.0), 0.0, now=0.3)
    assert_request(request, [rope(0.0)], GOAL, max_actions=100, reset=True)


def test_without_a_published_held_segment_the_executed_actions_say_which_one_is_held():
    keeper = GoalKeeper(warmup=5)
    keeper.on_state(rope(0.0), 0.0, now=0.0)
    assert keeper.on_goal(GOAL, now=0.1) == [Status("goal 1 received")]  # no held segment yet: no request
    bare = ExecutedAction(np.array([2, 0.0, 0.01]))  # a robot's controller: [segment, dx, dy], no labels
    keeper.on_executed(bare, now=0.2)
    (request,) = keeper.on_state(rope(0.01), 1.0, now=0.3)
    assert request.held_segment == 2
    keeper.on_held_segment(HELD, now=0.4)  # rope/held_segment wins from now on
    keeper.on_executed(ExecutedAction(np.array([2, 0.0, 0.01])), now=0.5)
    assert keeper.held_segment == HELD


def test_bare_executed_actions_count_as_the_plans_rows_and_its_last_waits_for_its_state():
    keeper = GoalKeeper(warmup=5, publish="whole")
    keeper.on_held_segment(HELD, now=0.0)
    keeper.on_state(rope(0.0), 0.0, now=0.0)
    (_, request) = keeper.on_goal(GOAL, now=0.1)
    keeper.planned(FakePlan(), now=0.2)  # publishes G1-0, three rows
    bare = [ExecutedAction(np.array([HELD, 0.0, 0.01])) for _ in range(3)]  # a robot's controller: no labels
    assert keeper.on_executed(bare[0], now=0.3) == [] and keeper.used == 1
    keeper.on_state(rope(0.01), 1.0, now=0.4)
    keeper.on_executed(bare[1], now=0.5)
    keeper.on_state(rope(0.02), 2.0, now=0.6)
    assert keeper.on_executed(bare[2], now=0.7) == [] and keeper.used == 3  # the last row: wait for its state
    (next_request,) = keeper.on_state(rope(0.03), 3.0, now=0.8)
    assert isinstance(next_request, PlanRequest)
    np.testing.assert_array_equal(next_request.states[-1], rope(0.03))  # from the state the last row made
    assert keeper.tick(now=10.0) == []  # nothing stalled: the decision runs
