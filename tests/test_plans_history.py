"""Input checks for plans and states, and the pairing of states with executed actions."""

from __future__ import annotations

import numpy as np
import pytest

from ropedreamer_core.history import ObservationHistory
from ropedreamer_core.messages.codec import ExecutedAction
from ropedreamer_core.plans import check_rope_state, parse_action_plan


def test_a_good_plan_is_returned_as_rows():
    plan = parse_action_plan([3, 0.05, 0.0, 69, 0.0, -0.05], n_segments=70, max_step_m=0.1)
    assert plan.shape == (2, 3) and plan[1, 0] == 69


@pytest.mark.parametrize(
    ("values", "dims", "message"),
    [
        ([], None, "empty action plan"),
        ([3, 0.05], None, "2 values, not a multiple of 3"),
        ([3, 0.05, 0.0], [("actions", 2, 6), ("xyz", 3, 3)], "layout says 2 x 3"),
        ([3, np.inf, 0.0], None, "action 0 holds NaN or inf"),
        ([3, 0.0, 0.0, -1, 0.0, 0.0], None, "action 1: segment -1 is not an integer in \\[0, 69\\]"),
        ([1.5, 0.0, 0.0], None, "segment 1.5 is not an integer"),
        ([3, 0.3, 0.4], None, "displacement 500 mm exceeds the limit of 100 mm"),
    ],
)
def test_bad_plans_are_refused_with_the_reason(values, dims, message):
    with pytest.raises(ValueError, match=message):
        parse_action_plan(values, n_segments=70, max_step_m=0.1, dims=dims)


def test_rope_state_checks():
    rope = np.column_stack([0.01 * np.arange(10), np.zeros(10), np.full(10, 0.005)])
    assert np.array_equal(check_rope_state(rope, 10, 0.01), rope)
    with pytest.raises(ValueError, match="needs 10 points, got 9"):
        check_rope_state(rope[:9], 10, 0.01)
    stretched = rope.copy()
    stretched[5:, 0] += 0.005
    with pytest.raises(ValueError, match="link 4 is 15.0 mm long, not 10 mm"):
        check_rope_state(stretched, 10, 0.01)
    rope[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        check_rope_state(rope, 10, 0.01)


def rope_at(x: float) -> np.ndarray:
    return np.column_stack([x + 0.01 * np.arange(4), np.zeros(4), np.zeros(4)])


def moved(k: int) -> ExecutedAction:
    """The unnamed action that takes ``rope_at(k - 1)`` to ``rope_at(k)``: segment 1 by 1 m in x."""
    return ExecutedAction(np.array([1, 1.0, 0.0]))


def named(k: int, reset: bool = False) -> ExecutedAction:
    """The action from the state stamped ``k - 1`` to the one stamped ``k``."""
    return ExecutedAction(np.array([1, 1.0, 0.0]), float(k - 1), float(k), reset)


def test_history_pairs_each_executed_action_with_the_state_after_it():
    history = ObservationHistory(3)
    history.add_state(rope_at(0.0), 0.0)
    revision = history.revision
    history.add_state(rope_at(0.0), 0.5)  # republished rest state: not a new step
    assert history.revision == revision
    assert history.window().states.shape == (1, 4, 3) and history.window().stamp == 0.5
    for k in range(1, 5):
        history.add_action(moved(k))
        history.add_state(rope_at(float(k)), float(k))
    window = history.window()
    assert window.states[:, 0, 0].tolist() == [2.0, 3.0, 4.0]  # the last three steps
    assert window.actions.tolist() == [[1, 1.0, 0.0]] * 2  # the actions between them
    assert window.stamp == 4.0 and history.steps == 4


def test_history_pairs_named_states_and_actions_delivered_out_of_step():
    history = ObservationHistory(5)
    history.add_state(rope_at(0.0), 0.0)
    history.add_state(rope_at(1.0), 1.0)  # the actions of these changes are still on the way
    history.add_state(rope_at(1.0), 1.0)  # republished meanwhile
    history.add_state(rope_at(2.0), 2.0)
    assert history.window().states.shape == (1, 4, 3)
    assert history.add_action(named(1)) == [] and history.add_action(named(2)) == []
    history.add_action(named(3))  # before its state this time
    history.add_state(rope_at(3.0), 3.0)
    window = history.window()
    assert (
        window.states[:, 0, 0].tolist() == [0.0, 1.0, 2.0, 3.0] and len(window.actions) == 3 and history.restarts == 0
    )


def test_an_action_received_before_the_first_state_it_produced_is_no_loss():
    history = ObservationHistory(3)
    assert history.add_action(named(1)) == []  # the predictor started between the two messages
    assert history.add_state(rope_at(1.0), 1.0) == []
    assert history.add_action(named(2)) == [] and history.add_state(rope_at(2.0), 2.0) == []
    assert history.window().states[:, 0, 0].tolist() == [1.0, 2.0]


def test_a_sim_reset_restarts_the_history_at_the_reset_rope():
    history = ObservationHistory(5)
    history.add_state(rope_at(0.0), 0.0)
    history.add_action(named(1))
    history.add_state(rope_at(1.0), 1.0)
    history.add_action(named(2, reset=True))
    notes = history.add_state(rope_at(-7.0), 2.0)  # the straight rope after the reset
    assert notes == ["history restarted: sim reset after the unstable action [1.0, 1.0, 0.0]"]
    assert history.window().states[:, 0, 0].tolist() == [-7.0] and history.restarts == 1
    history.add_action(named(3))
    history.add_state(rope_at(-6.0), 3.0)
    assert history.window().states[:, 0, 0].tolist() == [-7.0, -6.0]


def test_an_action_the_held_point_did_not_follow_is_never_paired():
    history = ObservationHistory(4)
    x = [0.0, 0.01, 0.03, 0.06]  # action k moves the rope by 10 k mm in x

    def action(k):
        return ExecutedAction(np.array([1, 0.01 * k, 0.0]))

    history.add_state(rope_at(x[0]), 0.0)
    history.add_action(action(1))
    history.add_state(rope_at(x[1]), 1.0)
    history.add_state(rope_at(x[2]), 2.0)  # its action was lost: unexplained for now
    notes = history.add_action(action(3))  # the next action does not explain it: cut there
    assert notes == [
        "dropped: state 2.0: no executed action explains this change (the next one misses it by 10.0 mm)",
        "history restarted: unexplained change at state 2.0",
    ]
    assert history.window().states[:, 0, 0].tolist() == [x[2]] and history.restarts == 1
    history.add_state(rope_at(x[3]), 3.0)  # the action that came explains this one
    assert history.window().states[:, 0, 0].tolist() == [x[2], x[3]]
    history.add_action(ExecutedAction(np.array([1, 0.0, 0.04])))  # the held point went +x, not +y
    history.add_state(rope_at(0.1), 4.0)
    assert history.window().states[:, 0, 0].tolist() == [x[2], x[3]]


def test_a_plan_is_named_by_its_label_or_its_contents():
    from ropedreamer_core.plans import plan_id

    plan = np.array([[3.0, 0.01, 0.0], [3.0, 0.0, 0.02]])
    assert plan_id([("plan mpc-17", 2, 6), ("", 3, 3)], plan) == "mpc-17"
    unnamed = plan_id([("actions", 2, 6)], plan)
    assert unnamed == plan_id(None, plan.copy()) and unnamed.startswith("h") and len(unnamed) == 13
    assert plan_id(None, plan + [0.0, 1e-9, 0.0]) != unnamed
