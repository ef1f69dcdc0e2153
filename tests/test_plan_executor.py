"""The sim's plan executor: preempt / queue policies, reset, shutdown (no ROS, no MuJoCo)."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from ropedreamer_core.runtime.plan_executor import (
    Dropped,
    Finished,
    PlanExecutor,
    Preempted,
    Refused,
    Replaced,
    Row,
)


def rows(n: int, segment: int = 3) -> np.ndarray:
    """``n`` actions on ``segment``, row k moving ``k`` mm along x."""
    return np.array([[segment, 1e-3 * k, 0.0] for k in range(n)])


def drain(executor: PlanExecutor) -> list:
    """Every decision ``next_row`` gives until nothing waits."""
    decisions = []
    while (decision := executor.next_row(timeout_s=0.0)) is not None:
        decisions.append(decision)
    return decisions


def test_rows_carry_plan_id_step_and_the_action():
    executor = PlanExecutor("preempt")
    assert executor.submit("mpc-1", np.array([[3, 0.01, -0.02], [4, 0.0, 0.03]])) == []
    assert drain(executor) == [
        Row("mpc-1", 0, 3, 0.01, -0.02),
        Row("mpc-1", 1, 4, 0.0, 0.03),
        Finished("mpc-1", 2, 2),
    ]
    row = Row("mpc-1", 0, 3, 0.01, -0.02)
    assert type(row.segment) is int and type(row.dx) is float


def test_preempt_replaces_a_waiting_plan():
    executor = PlanExecutor("preempt")
    assert executor.submit("a", rows(2)) == []
    [replaced] = executor.submit("b", rows(1))
    assert replaced == Replaced("a", "b")
    assert replaced.message == "plan a replaced before it started by plan b"
    assert drain(executor) == [Row("b", 0, 3, 0.0, 0.0), Finished("b", 1, 1)]


def test_preempt_stops_a_running_plan_after_its_current_row():
    executor = PlanExecutor("preempt")
    executor.submit("a", rows(5))
    assert [executor.next_row(0.0) for _ in range(3)] == [Row("a", k, 3, 1e-3 * k, 0.0) for k in range(3)]
    assert executor.submit("b", rows(2)) == []  # "a" is running: nothing waits, nothing replaced
    preempted = executor.next_row(0.0)
    assert preempted == Preempted("a", 3, 5)  # row 2 was under way: it counts, row 3 never runs
    assert preempted.message == "plan a preempted after 3 of 5 actions"
    assert drain(executor) == [Row("b", 0, 3, 0.0, 0.0), Row("b", 1, 3, 1e-3, 0.0), Finished("b", 2, 5)]


def test_a_plan_whose_last_row_is_under_way_finishes_when_a_newer_one_comes():
    executor = PlanExecutor("preempt")
    executor.submit("a", rows(2))
    executor.next_row(0.0), executor.next_row(0.0)
    executor.submit("b", rows(1))
    assert executor.next_row(0.0) == Finished("a", 2, 2)
    assert drain(executor) == [Row("b", 0, 3, 0.0, 0.0), Finished("b", 1, 3)]


def test_queue_runs_plans_in_arrival_order_without_preempting():
    executor = PlanExecutor("queue", queue_depth=2)
    executor.submit("a", rows(2))
    assert executor.next_row(0.0) == Row("a", 0, 3, 0.0, 0.0)
    assert executor.submit("b", rows(1, segment=5)) == []
    assert executor.submit("c", rows(1, segment=6)) == []
    assert drain(executor) == [
        Row("a", 1, 3, 1e-3, 0.0),
        Finished("a", 2, 2),
        Row("b", 0, 5, 0.0, 0.0),
        Finished("b", 1, 3),
        Row("c", 0, 6, 0.0, 0.0),
        Finished("c", 1, 4),
    ]


def test_a_full_queue_refuses_with_the_reason():
    executor = PlanExecutor("queue", queue_depth=2)
    executor.submit("a", rows(1))
    executor.submit("b", rows(1))
    [refused] = executor.submit("c", rows(7))
    assert refused == Refused("c", 7, 2)
    assert refused.message == "plan queue full (2 waiting): refused plan c of 7 actions"
    assert [d.plan for d in drain(executor) if isinstance(d, Row)] == ["a", "b"]  # "c" never runs


def test_reset_drops_the_waiting_plan_and_stops_the_running_one_after_its_current_row():
    executor = PlanExecutor("preempt")
    executor.submit("a", rows(4))
    assert executor.next_row(0.0) == Row("a", 0, 3, 0.0, 0.0)
    executor.submit("b", rows(2))  # waits; "a" is told to stop
    dropped = executor.reset()
    assert dropped == [Dropped("b")]
    assert dropped[0].message == "plan b dropped by the reset before it started"
    assert drain(executor) == [Preempted("a", 1, 4, by_reset=False)]  # the newer plan came first


def test_reset_stops_the_running_plan_under_either_policy():
    for policy in ("preempt", "queue"):
        executor = PlanExecutor(policy, queue_depth=3)
        executor.submit("a", rows(4))
        executor.next_row(0.0), executor.next_row(0.0)
        if policy == "queue":
            executor.submit("b", rows(1))
            executor.submit("c", rows(1))
        assert executor.reset() == ([Dropped("b"), Dropped("c")] if policy == "queue" else [])
        stopped = executor.next_row(0.0)
        assert stopped == Preempted("a", 2, 4, by_reset=True)
        assert stopped.message == "plan a stopped by the reset after 2 of 4 actions"
        assert executor.next_row(0.0) is None  # nothing waits: the reset dropped it all
        executor.submit("d", rows(1))  # a plan after the reset runs
        assert drain(executor) == [Row("d", 0, 3, 0.0, 0.0), Finished("d", 1, 3)]


def test_next_row_waits_for_a_plan_from_another_thread():
    executor = PlanExecutor("preempt")
    got = []
    worker = threading.Thread(target=lambda: got.append(executor.next_row(timeout_s=10.0)))
    worker.start()
    executor.submit("a", rows(1))
    worker.join(timeout=10.0)
    assert got == [Row("a", 0, 3, 0.0, 0.0)]


def test_close_unblocks_the_worker_and_ends_execution():
    executor = PlanExecutor("queue")
    executor.submit("a", rows(3))
    assert executor.next_row(0.0) == Row("a", 0, 3, 0.0, 0.0)
    idle = PlanExecutor("preempt")
    got = []
    worker = threading.Thread(target=lambda: got.append(idle.next_row(timeout_s=None)))  # waits with no limit
    worker.start()
    idle.close()
    executor.close()
    worker.join(timeout=10.0)
    assert not worker.is_alive() and got == [None] and idle.closed
    assert executor.next_row(0.0) is None  # rows left, but it is shutting down


def test_bad_policy_or_depth_is_refused():
    with pytest.raises(ValueError, match="plan_policy must be preempt or queue, got 'fifo'"):
        PlanExecutor("fifo")
    with pytest.raises(ValueError, match="queue_depth must be at least 1, got 0"):
        PlanExecutor("queue", queue_depth=0)
    with pytest.raises(ValueError, match="plan e has no rows"):
        PlanExecutor("preempt").submit("e", np.zeros((0, 3)))
