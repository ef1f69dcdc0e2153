"""The one rule that pairs rope states with the executed actions that produced them: online in
:class:`ropedreamer_core.history.ObservationHistory` (the predictor) and offline in
:func:`ropedreamer_core.bags.reader.pair_transitions` (bag2data, score-bag).

Messages are fed in arrival order. Only the order *within* each topic is relied on (ROS keeps
it); the order across the two topics and receive times are no evidence: the sim publishes an
action's state a few milliseconds before the next action, and two subscriptions deliver them in
either order.

A state is a *change* when its points differ from the last state of the run (the sim
republishes its current state, byte-identical, at a fixed rate). Evidence for a pairing:

- the action names the states (actions of this version's sim, see
  :func:`ropedreamer_core.messages.codec.encode_executed_action`): a change is paired with the
  action naming its stamp as ``result``; the action must start (``source``) from the last state
  of the run, else messages were lost in between and the run restarts at the action's start
  state when that was received, at its result otherwise;
- an action marked ``reset`` (the sim became unstable and reset the rope) is no transition: the
  run restarts at the reset state;
- the held point moved by the action (actions that name no states: bags recorded before the sim
  named them, hand-published messages): a change is paired with a waiting action only if the
  held point ``action[0]`` moved by ``(dx, dy)`` to within :data:`HELD_POINT_TOLERANCE_M`.

Whatever that evidence cannot pair is dropped and reported, never mis-paired: once a later
message of a topic is paired, an earlier one of that topic still waiting never will be.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ropedreamer_core.messages.codec import ExecutedAction

HELD_POINT_TOLERANCE_M = 0.004
"""How far the held point may end from where the action took the gripper [m]: the weld lets it
lag by up to 0.25 mm on the sample bag and 1.7 mm on 10-segment ropes; two 50 mm actions of
random headings end further apart than this 98 % of the time."""
MAX_WAITING = 16
"""Changes (or actions) kept waiting for their partner; older ones are dropped."""


@dataclasses.dataclass(frozen=True)
class Step:
    """The run goes on: ``action [segment, dx_m, dy_m]`` led to ``positions (L, 3)`` [m]."""

    positions: np.ndarray
    stamp: object
    action: np.ndarray


@dataclasses.dataclass(frozen=True)
class Start:
    """A run starts at ``positions (L, 3)`` [m]: the first state, a sim reset (``reset``) or a
    cut after something could not be paired; ``reason`` says which."""

    positions: np.ndarray
    stamp: object
    reason: str
    reset: bool = False


@dataclasses.dataclass(frozen=True)
class Refresh:
    """The run's last state was received again with another stamp."""

    stamp: object


@dataclasses.dataclass(frozen=True)
class Dropped:
    """One transition that could not be paired; ``reason`` says which and why."""

    reason: str


Event = Step | Start | Refresh | Dropped


def _stamp_text(stamp: object) -> str:
    return f"{stamp.sec}.{stamp.nanosec:09d}" if hasattr(stamp, "nanosec") else str(stamp)


def held_point_miss_m(before: np.ndarray, after: np.ndarray, action: np.ndarray) -> float:
    """How far [m] the held point ``action[0]`` of ``before (L, 3)`` ended in ``after`` from
    where the action's ``(dx, dy)`` [m] took it, in XY."""
    segment = int(action[0])
    return float(np.hypot(*(after[segment, :2] - before[segment, :2] - action[1:3])))


class Pairing:
    """Feed :meth:`add_state` and :meth:`add_action` in arrival order; each returns the events
    it settles, in order. :meth:`flush` drops what still waits (the end of a bag)."""

    def __init__(self, held_point_tolerance_m: float = HELD_POINT_TOLERANCE_M) -> None:
        self.held_point_tolerance_m = held_point_tolerance_m
        """The held-point check's tolerance [m]: :data:`HELD_POINT_TOLERANCE_M` for simulated
        ropes, more for a perception system's noisy ones (``ropedreamer pairing-eval`` measures it)."""
        self._last: np.ndarray | None = None  # the run's last state (L, 3) [m]
        self._stamps: tuple = ()  # (the stamp it entered the run with, its latest stamp)
        self._changes: list[tuple[np.ndarray, object]] = []  # changes waiting for their action
        self._actions: list[ExecutedAction] = []  # actions waiting for their change

    # --------------------------------------------------------------------------- input
    def add_state(self, positions: np.ndarray, stamp: object) -> list[Event]:
        """A rope state ``(L, 3)`` [m] with its stamp."""
        positions = np.asarray(positions, dtype=np.float64)
        if self._last is None or positions.shape != self._last.shape:
            reason = (
                "first state"
                if self._last is None
                else f"the rope changed from {len(self._last)} to {len(positions)} points"
            )
            events = self._drop_waiting(f"{reason}: ") if self._last is not None else []
            self._actions = [
                a for a in self._actions if a.result is None or a.result != stamp
            ]  # the run starts at their state
            return events + [self._start(positions, stamp, reason)]
        if np.array_equal(positions, self._last):
            self._stamps = (self._stamps[0], stamp)
            return [Refresh(stamp)]
        if any(np.array_equal(positions, waiting) for waiting, _ in self._changes):
            return []  # republished while its action is on the way
        named = next((a for a in self._actions if a.result is not None and a.result == stamp), None)
        if named is not None:
            return self._pair_named(named, (positions, stamp))
        self._changes.append((positions, stamp))
        return self._pair_by_motion(arrived_action=None) + self._trim()

    def add_action(self, executed: ExecutedAction) -> list[Event]:
        """An executed action (see :class:`ExecutedAction`)."""
        executed = dataclasses.replace(executed, action=np.asarray(executed.action, dtype=np.float64).reshape(3))
        if executed.result is not None:
            if executed.result in self._stamps:
                return []  # the run already starts at the state it produced
            change = next((c for c in self._changes if c[1] == executed.result), None)
            if change is not None:
                return self._pair_named(executed, change)
            self._actions.append(executed)
            return self._trim()
        self._actions.append(executed)
        return self._pair_by_motion(arrived_action=executed) + self._trim()

    def flush(self) -> list[Event]:
        """Drop every change and action still waiting (nothing more will arrive)."""
        return self._drop_waiting("")

    # ------------------------------------------------------------------------ pairing
    def _start(self, positions: np.ndarray, stamp: object, reason: str, reset: bool = False) -> Start:
        self._last, self._stamps = positions, (stamp, stamp)
        return Start(positions, stamp, reason, reset)

    def _step(self, positions: np.ndarray, stamp: object, action: np.ndarray) -> Step:
        self._last, self._stamps = positions, (stamp, stamp)
        return Step(positions, stamp, action)

    def _take(
        self, change: tuple[np.ndarray, object], executed: ExecutedAction
    ) -> tuple[list[Event], list[tuple[np.ndarray, object]]]:
        """Remove ``change`` and ``executed`` from the waiting lists, with whatever waited longer
        on their topics (it can no longer be paired); returns its drops and the older changes."""
        i = next((k for k, c in enumerate(self._changes) if c is change), len(self._changes))
        older_changes, self._changes = self._changes[:i], self._changes[i + 1 :]
        j = next((k for k, a in enumerate(self._actions) if a is executed), len(self._actions))
        older_actions, self._actions = self._actions[:j], self._actions[j + 1 :]
        drops: list[Event] = [
            Dropped(f"state {_stamp_text(s)}: no executed action explains this change") for _, s in older_changes
        ]
        drops += [
            Dropped(f"executed action {a.action.tolist()}: the state it produced was never received")
            for a in older_actions
        ]
        return drops, older_changes

    def _pair_named(self, executed: ExecutedAction, change: tuple[np.ndarray, object]) -> list[Event]:
        events, older_changes = self._take(change, executed)
        positions, stamp = change
        if executed.reset:
            return events + [
                self._start(
                    positions, stamp, f"sim reset after the unstable action {executed.action.tolist()}", reset=True
                )
            ]
        if executed.source in self._stamps:
            return events + [self._step(positions, stamp, executed.action)]
        source = next((c for c in older_changes if c[1] == executed.source), None)
        if source is not None:
            events.append(self._start(*source, f"messages lost before state {_stamp_text(source[1])}"))
            return events + [self._step(positions, stamp, executed.action)]
        events.append(
            Dropped(
                f"executed action {executed.action.tolist()}: "
                f"its start state {_stamp_text(executed.source)} was never received"
            )
        )
        return events + [self._start(positions, stamp, f"messages lost before state {_stamp_text(stamp)}")]

    def _pair_by_motion(self, arrived_action: ExecutedAction | None) -> list[Event]:
        """Pair waiting changes with waiting actions that name no states, oldest first, where the
        held point followed the action. An action that arrives and does not explain the oldest
        change cuts the run there: that change's own action came before it and was lost."""
        events: list[Event] = []
        while self._changes:
            positions, stamp = self._changes[0]
            unnamed = [a for a in self._actions if a.result is None]
            tolerance = self.held_point_tolerance_m
            fits = next(
                (a for a in unnamed if held_point_miss_m(self._last, positions, a.action) <= tolerance),
                None,
            )
            if fits is not None:
                dropped, _ = self._take(self._changes[0], fits)
                events += dropped + [self._step(positions, stamp, fits.action)]
            elif any(a is arrived_action for a in self._actions):
                miss = held_point_miss_m(self._last, positions, arrived_action.action)
                self._changes.pop(0)
                events.append(
                    Dropped(
                        f"state {_stamp_text(stamp)}: no executed action explains this change "
                        f"(the next one misses it by {1e3 * miss:.1f} mm)"
                    )
                )
                events.append(self._start(positions, stamp, f"unexplained change at state {_stamp_text(stamp)}"))
            else:
                break
        return events

    def _trim(self) -> list[Event]:
        events: list[Event] = []
        while len(self._changes) > MAX_WAITING:
            events.append(
                Dropped(f"state {_stamp_text(self._changes.pop(0)[1])}: no executed action came for this change")
            )
        while len(self._actions) > MAX_WAITING:
            events.append(
                Dropped(f"executed action {self._actions.pop(0).action.tolist()}: the state it produced never came")
            )
        return events

    def _drop_waiting(self, prefix: str) -> list[Event]:
        events: list[Event] = [
            Dropped(f"{prefix}state {_stamp_text(s)}: no executed action explains this change")
            for _, s in self._changes
        ]
        events += [
            Dropped(f"{prefix}executed action {a.action.tolist()}: the state it produced was not received")
            for a in self._actions
        ]
        self._changes, self._actions = [], []
        return events
