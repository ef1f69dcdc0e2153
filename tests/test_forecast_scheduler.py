"""The predictor's plan scheduling without ROS: which plan is forecast from which window, what is
superseded or left without a forecast, and the counts at shutdown."""

from __future__ import annotations

import numpy as np
import pytest

from ropedreamer_core.messages.codec import ExecutedAction
from ropedreamer_core.perception import RopeInput
from ropedreamer_core.runtime.forecast_scheduler import (
    BEFORE_FORECAST,
    BEFORE_START,
    PLAN_MEMORY,
    QUEUED_AT_SHUTDOWN,
    RECENT_WINDOWS,
    STARTED_UNSEEN,
    WAITING_AT_SHUTDOWN,
    Filtering,
    Forecast,
    ForecastScheduler,
    NewestMap,
    NoForecast,
    Note,
    Superseded,
)

POINTS = 4
ACTION = [1, 1.0, 0.0]  # segment 1 by 1 m in x: takes rope_at(k - 1) to rope_at(k)
FIRST = Note("info", "first rope state received: forecasting plans from now on")


def rope_at(x: float) -> np.ndarray:
    return np.column_stack([x + 0.01 * np.arange(POINTS), np.zeros(POINTS), np.zeros(POINTS)])


def busy(identity: str) -> Note:
    return Note("debug", f"plan {identity}: the sim is busy; forecasting when its first row starts")


def scheduler(**limits) -> ForecastScheduler:
    settings = dict(warmup=3, horizon=50, max_step_m=2.0, max_plan_actions=1000, link_tolerance=0.1, stale_after_s=5.0)
    return ForecastScheduler(POINTS, 0.01, **{**settings, **limits})


def step(s: ForecastScheduler, k: int, now: float, plan: str | None = None, row: int | None = None) -> list:
    """The sim executes ``ACTION`` from state ``k - 1`` (row ``row`` of ``plan``), then publishes state ``k``."""
    executed = ExecutedAction(np.array(ACTION, dtype=float), k - 1, k, plan=plan, step=row)
    return s.on_executed(None, executed, now) + s.on_state(rope_at(k), k, now)


def plan(s: ForecastScheduler, identity: str, rows: int, now: float, segment: int = 1) -> list:
    """Plan ``identity`` of ``rows`` rows moving ``segment``, as a planner names it."""
    values = np.tile([segment, *ACTION[1:]], rows)
    return s.on_plan([(f"plan {identity}", rows, 3 * rows)], values, now)


def summary(decisions: list) -> list:
    """Decisions comparable with ``==``: a forecast as (plan, rows, stamp of its start state)."""
    return [("forecast", d.identity, len(d.rows), d.window.stamp) if isinstance(d, Forecast) else d for d in decisions]


def take(s: ForecastScheduler) -> tuple:
    """What the worker runs next, as :func:`summary` says it, with the belief it gets."""
    job, belief = s.next_work()
    if isinstance(job, Filtering):
        return ("filtering", job.window.stamp), belief
    return summary([job])[0], belief


def test_a_plan_while_the_sim_is_idle_is_forecast_from_the_newest_window():
    s = scheduler()
    assert s.on_state(rope_at(0), 0, now=0.0) == [FIRST]
    assert step(s, 1, now=0.1) == [] and step(s, 2, now=0.2) == []
    assert take(s) == (("filtering", 2), None)  # ahead of the next plan
    s.filtered(s.history.revision, "belief 2")
    assert s.next_work() is None
    assert s.on_state(rope_at(2), 2.5, now=0.3) == []  # republished with a new stamp: the same window
    assert s.next_work() is None and s.windows_seen == 3
    assert summary(plan(s, "A", 60, now=0.4)) == [("forecast", "A", 50, 2.5)]  # cut to the horizon
    assert take(s) == (("forecast", "A", 50, 2.5), "belief 2")
    job = s.on_plan([("plan B", 1, 3)], np.array(ACTION, dtype=float), now=0.5)[-1]
    assert job.arrived == 0.5 and job.window.states.shape == (3, POINTS, 3) and job.window.actions.shape == (2, 3)
    assert np.array_equal(job.window.states[-1], rope_at(2)) and np.array_equal(job.rows, [ACTION])
    assert s.filterings == 1 and s.superseded == 0


def test_a_failed_filtering_is_retried_only_for_a_plan():
    s = scheduler()
    s.on_state(rope_at(0), 0, now=0.0)
    assert take(s) == (("filtering", 0), None)
    s.filtered(s.history.revision, None)  # the model failed
    assert s.next_work() is None
    plan(s, "A", 1, now=0.1)
    assert take(s) == (("forecast", "A", 1, 0), None)  # filter it again first
    s.filtered(s.history.revision, "belief 0")
    plan(s, "B", 1, now=0.2)
    assert take(s) == (("forecast", "B", 1, 0), "belief 0") and s.filterings == 2


def test_a_plan_while_the_sim_is_busy_waits_for_its_first_row_and_starts_from_that_rows_state():
    s = scheduler()
    s.on_state(rope_at(0), 0, now=0.0)
    assert summary(plan(s, "A", 3, now=0.1)) == [("forecast", "A", 3, 0)]
    step(s, 1, now=0.2, plan="A", row=0)
    assert plan(s, "B", 2, now=0.3) == [busy("B")]
    step(s, 2, now=0.4, plan="A", row=1)  # B is not forecast from the newest state: the sim runs on
    assert take(s) == (("forecast", "A", 3, 0), None)
    assert take(s) == (("filtering", 2), None)
    s.filtered(s.history.revision, "belief 2")
    executed = ExecutedAction(np.array(ACTION, dtype=float), 2, 3, plan="B", step=0)
    forecast = s.on_executed(None, executed, now=0.5)
    assert summary(forecast) == [("forecast", "B", 2, 2)] and forecast[0].arrived == 0.3
    assert take(s) == (("forecast", "B", 2, 2), "belief 2")
    assert s.superseded == 0 and not s.not_forecast


def test_a_newer_plan_supersedes_the_waiting_ones_the_sim_skipped_and_a_queued_one():
    s = scheduler()
    s.on_state(rope_at(0), 0, now=0.0)
    plan(s, "A", 3, now=0.1)
    step(s, 1, now=0.2, plan="A", row=0)
    plan(s, "B", 2, now=0.3)
    assert plan(s, "C", 2, now=0.4) == [busy("C")]
    executed = ExecutedAction(np.array(ACTION, dtype=float), 1, 2, plan="C", step=0)
    # A was never taken by the worker: C's forecast replaces it too
    assert summary(s.on_executed(None, executed, now=0.5)) == [
        Superseded("B", "C", BEFORE_START, 1),
        Superseded("A", "C", BEFORE_FORECAST, 2),
        ("forecast", "C", 2, 1),
    ]
    assert Superseded("B", "C", BEFORE_START, 1).message == (
        "plan B superseded by plan C before it started (1 so far): plans arrive faster than they start or are forecast"
    )
    s.on_state(rope_at(2), 2, now=0.5)
    assert take(s) == (("forecast", "C", 2, 1), None)
    assert s.next_work()[0].window.stamp == 2 and s.next_work()[0].window.stamp == 2  # until filtered
    assert s.superseded == 2 and s.close()[0] == Note("info", "2 plans were superseded before their forecast")


def test_a_plan_on_an_idle_sim_supersedes_plans_still_waiting():
    s = scheduler(stale_after_s=0.5)
    s.on_state(rope_at(0), 0, now=0.0)
    plan(s, "A", 3, now=0.0)
    step(s, 1, now=0.5, plan="A", row=0)
    assert plan(s, "B", 2, now=1.0) == [busy("B")]
    take(s)
    # no executed action for 1 s (at least max(1 s, stale_after_s)): the sim is idle
    assert summary(plan(s, "C", 1, now=1.5)) == [
        Superseded("B", "C", BEFORE_START, 1),
        Note(
            "warning",
            "the newest rope state is 1.0 s old (stale_after_s 0.5): "
            "forecasting from it, but is the sim still running?",
        ),
        ("forecast", "C", 1, 1),
    ]


def test_a_plan_whose_start_overtook_it_is_forecast_from_the_older_window():
    s = scheduler()
    s.on_state(rope_at(0), 0, now=0.0)
    plan(s, "A", 3, now=0.1)
    step(s, 1, now=0.2, plan="A", row=0)
    plan(s, "B", 2, now=0.3)  # waits
    assert take(s)[0] == ("forecast", "A", 3, 0)
    assert step(s, 2, now=0.4, plan="late", row=0) == []  # the executor served the row and its state first
    assert summary(plan(s, "late", 2, now=0.5)) == [
        Superseded("B", "late", BEFORE_START, 1),
        ("forecast", "late", 2, 1),
    ]
    assert s.not_forecast == {}


def test_a_plan_started_from_a_state_not_received_gets_no_forecast():
    s = scheduler()
    s.on_state(rope_at(0), 0, now=0.0)
    executed = ExecutedAction(np.array(ACTION, dtype=float), 99, 100, plan="X", step=0)
    assert s.on_executed(None, executed, now=0.1) == []
    assert plan(s, "X", 1, now=0.2) == [NoForecast("X", STARTED_UNSEEN)]
    assert NoForecast("X", STARTED_UNSEEN).message == "plan X: no forecast: it started from a state not received here"
    assert s.not_forecast == {STARTED_UNSEEN: 1} and take(s) == (("filtering", 0), None)
    assert s.close()[-1] == Note("info", f"1 plans got no forecast: {STARTED_UNSEEN}")


def test_a_start_older_than_the_windows_kept_gets_no_forecast():
    s = scheduler()
    s.on_state(rope_at(0), 0, now=0.0)
    executed = ExecutedAction(np.array(ACTION, dtype=float), 0, 1, plan="old", step=0)
    s.on_executed(None, executed, now=0.0)
    s.on_state(rope_at(1), 1, now=0.0)
    for k in range(2, RECENT_WINDOWS + 1):  # window 0 falls out of the newest RECENT_WINDOWS
        step(s, k, now=0.0)
    assert plan(s, "old", 1, now=0.1) == [NoForecast("old", STARTED_UNSEEN)]
    executed = ExecutedAction(np.array(ACTION, dtype=float), 1, 2, plan="kept", step=0)
    s.on_executed(None, executed, now=0.1)
    assert summary(plan(s, "kept", 1, now=0.2)) == [("forecast", "kept", 1, 1)]  # the oldest still kept


def test_a_plan_before_any_state_is_refused_and_bad_input_raises():
    s = scheduler(ropes=RopeInput(POINTS, 0.01, "exact"))
    assert plan(s, "A", 1, now=0.0) == [Note("warning", "got a plan before any rope state: no forecast")]
    assert s.next_work() is None
    with pytest.raises(ValueError, match="link 0 is 20.0 mm long, not 10 mm"):
        s.on_state(rope_at(0) * [2, 1, 1], 0, now=0.0)
    with pytest.raises(ValueError, match="the rope is 60 mm long, the model's 30 mm"):  # auto: perceived, too long
        scheduler().on_state(rope_at(0) * [2, 1, 1], 0, now=0.0)
    with pytest.raises(ValueError, match="segment 7 is not an integer in \\[0, 3\\]"):
        s.on_executed(None, ExecutedAction(np.array([7, 0.0, 0.0])), now=0.0)
    s.max_plan_actions = 2  # a runtime parameter change
    with pytest.raises(ValueError, match="a plan of 3 actions is longer than the limit of 2"):
        plan(s, "long", 3, now=0.0)
    assert not s.history.ready


def test_a_plan_on_another_segment_than_the_held_one_is_refused():
    s = scheduler()
    s.on_state(rope_at(0), 0, now=0.0)
    assert s.on_held_segment(1) == [Note("info", "the sim holds segment 1: plans must move it")]
    assert s.on_held_segment(1) == []
    with pytest.raises(ValueError, match="action 0 moves segment 2, but the gripper holds segment 1"):
        plan(s, "A", 1, now=0.0, segment=2)
    assert summary(plan(s, "B", 1, now=0.0)) == [("forecast", "B", 1, 0)]


def test_a_stale_state_still_gets_its_forecast_with_a_warning():
    s = scheduler()
    s.on_state(rope_at(0), 0, now=10.0)
    assert plan(s, "fresh", 1, now=15.0)[:-1] == []  # 5 s old: not more than stale_after_s
    assert summary(plan(s, "A", 1, now=16.0)) == [
        Note(
            "warning",
            "the newest rope state is 6.0 s old (stale_after_s 5): forecasting from it, but is the sim still running?",
        ),
        Superseded("fresh", "A", BEFORE_FORECAST, 1),
        ("forecast", "A", 1, 0),
    ]


def test_a_reset_in_the_executed_stream_restarts_the_window():
    s = scheduler()
    s.on_state(rope_at(0), 0, now=0.0)
    step(s, 1, now=0.1)
    reset = ExecutedAction(np.array([1, 1.5, 0.0]), 1, 2, reset=True)
    assert s.on_executed(None, reset, now=0.2) == []
    assert s.on_state(rope_at(-5), 2, now=0.2) == [
        Note("warning", "history restarted: sim reset after the unstable action [1.0, 1.5, 0.0]")
    ]
    (job,) = plan(s, "A", 1, now=0.3)
    assert job.window.stamp == 2 and job.window.states.shape == (1, POINTS, 3) and job.window.actions.shape == (0, 3)
    assert np.array_equal(job.window.states[0], rope_at(-5)) and s.windows_seen == 3


def test_shutdown_counts_the_waiting_and_the_queued_plans_with_their_reasons():
    s = scheduler()
    s.on_state(rope_at(0), 0, now=0.0)
    plan(s, "A", 3, now=0.1)
    step(s, 1, now=0.2, plan="A", row=0)
    plan(s, "B", 2, now=0.3)
    plan(s, "C", 2, now=0.4)  # B and C wait, A is queued
    s.filtered(0, "belief 0")
    assert s.close() == [
        Note(
            "info",
            "2 observed windows, 1 filtered into beliefs "
            "(ahead of a plan when the model was free, or for a plan; newer windows replaced the others first)",
        ),
        Note("info", f"2 plans got no forecast: {WAITING_AT_SHUTDOWN}"),
        Note("info", f"1 plans got no forecast: {QUEUED_AT_SHUTDOWN}"),
    ]
    assert s.not_forecast == {WAITING_AT_SHUTDOWN: 2, QUEUED_AT_SHUTDOWN: 1} and s.superseded == 0


def test_at_most_plan_memory_plans_wait_and_the_oldest_is_superseded():
    s = scheduler()
    s.on_state(rope_at(0), 0, now=0.0)
    plan(s, "A", 3, now=0.0)
    step(s, 1, now=0.0, plan="A", row=0)
    for k in range(PLAN_MEMORY):
        plan(s, f"w{k}", 1, now=0.0)
    assert plan(s, "new", 1, now=0.0) == [
        Superseded("w0", "new", BEFORE_START, 1),
        busy("new"),
    ]
    assert s.close()[-2] == Note("info", f"{PLAN_MEMORY} plans got no forecast: {WAITING_AT_SHUTDOWN}")


def test_a_newest_map_keeps_only_the_newest_entries():
    m = NewestMap(3)
    assert [m.put(k, v) for k, v in zip("abc", (10, 20, 30))] == [[], [], []]
    assert m.put("a", 1) == [] and list(m) == ["b", "c", "a"]  # setting a key makes it the newest
    assert m.put("d", 4) == ["b"] and dict(m) == {"c": 30, "a": 1, "d": 4}
    assert m.count("e") == 1 and m.count("e") == 2 and list(m) == ["a", "d", "e"]
    m.capacity = 1
    assert m.put("f", 0) == ["a", "d", "e"] and dict(m) == {"f": 0}


def test_perceived_ropes_settle_into_one_state_each_and_pair_with_bare_actions():
    s = scheduler()  # rope_input auto: ropes of another point count go through the perception front end
    rng = np.random.default_rng(0)

    def frames(k: int, count: int, reverse: bool = False) -> list:
        """``count`` frames of rope ``k`` as a 3-point tracker with 0.5 mm of noise sends them."""
        decisions = []
        for i in range(count):
            tracker = np.linspace(rope_at(k)[0], rope_at(k)[-1], 3) + rng.normal(0.0, 0.0005, (3, 3))
            decisions += s.on_state(tracker[::-1] if reverse else tracker, (k, i), now=float(k))
        return decisions

    assert frames(0, 1) == [] and not s.history.ready  # one frame: the rope may still be moving
    assert frames(0, 2)[0] == FIRST and s.history.ready  # the second frame settles it
    s.on_executed(None, ExecutedAction(np.array(ACTION, dtype=float)), now=0.5)  # bare: no stamps, no plan
    frames(1, 3, reverse=True)  # numbered from the other end this time
    window = s.history.window()
    assert s.history.steps == 1 and window.actions.tolist() == [ACTION]  # one step per settled rope
    assert s.ropes.front_end.flips == 3 and s.history.held_point_tolerance_m > 0.004
    assert 1e3 * np.abs(window.states[-1] - rope_at(1)).max() < 2.0  # renumbered: point 0 is end 0 again
    assert np.allclose(np.linalg.norm(np.diff(window.states[-1], axis=0), axis=1), 0.01)
    # from the settled state, stamped with its newest frame
    assert summary(plan(s, "P", 2, now=1.5)) == [("forecast", "P", 2, (1, 2))]


def test_frames_of_two_ropes_interleaved_never_make_a_state_and_say_so():
    s = scheduler()
    a = np.linspace(rope_at(0)[0], rope_at(0)[-1], 3)
    b = a + [0.0, 0.05, 0.0]  # another rope 50 mm away
    notes = [d for k in range(40) for d in s.on_state(a if k % 2 else b, k, now=0.1 * k)]
    assert not s.history.ready
    assert len(notes) == 2 and all(n.level == "warning" and "two ropes interleaved" in n.message for n in notes)
    assert notes[0].message.startswith("20 rope frames in a row without 2 that agree")
