"""A warm-up window for a forecaster from a stream of rope states and executed actions.

States and actions are paired by :class:`ropedreamer_core.pairing.Pairing`, the rule bag2data
uses too; the window keeps the last steps of the current run and starts again where the run is
cut (a sim reset, a lost message, a pairing without evidence).
"""

from __future__ import annotations

import collections
import dataclasses

import numpy as np

from ropedreamer_core.messages.codec import ExecutedAction
from ropedreamer_core.pairing import HELD_POINT_TOLERANCE_M, Dropped, Event, Pairing, Refresh, Start, Step


@dataclasses.dataclass(frozen=True)
class Window:
    """The last ``W`` trajectory states ``(W, L, 3)`` [m], the ``W-1`` actions between them and
    the stamp of the last state (whatever the caller gave with it)."""

    states: np.ndarray
    actions: np.ndarray
    stamp: object


class ObservationHistory:
    """Keeps the last ``length`` trajectory steps of the current run."""

    def __init__(self, length: int, held_point_tolerance_m: float = HELD_POINT_TOLERANCE_M):
        if length < 1:
            raise ValueError(f"history length must be positive, got {length}")
        self.length = length
        self._pairing = Pairing(held_point_tolerance_m)
        self._states: collections.deque = collections.deque(maxlen=length)
        self._actions: collections.deque = collections.deque(maxlen=max(0, length - 1))
        self._stamp: object = None
        self.steps = 0
        self.restarts = 0
        """Runs started after the first (resets, cuts)."""
        self.revision = 0
        """Changes whenever the window's states or actions change (not on stamp refreshes)."""

    def add_state(self, positions: np.ndarray, stamp: object) -> list[str]:
        """A rope state ``(L, 3)`` [m] with its stamp (any object: seconds, a ROS time...).
        Returns what could not be paired or cut the run, one line each."""
        return self._apply(self._pairing.add_state(positions, stamp))

    def add_action(self, executed: ExecutedAction) -> list[str]:
        """An executed action (see :class:`ExecutedAction`); returns as :meth:`add_state`."""
        return self._apply(self._pairing.add_action(executed))

    def _apply(self, events: list[Event]) -> list[str]:
        notes = []
        for event in events:
            if isinstance(event, Step):
                self._states.append(event.positions)
                self._actions.append(event.action)
                self._stamp = event.stamp
                self.steps += 1
                self.revision += 1
            elif isinstance(event, Start):
                if self._states:
                    self.restarts += 1
                    notes.append(f"history restarted: {event.reason}")
                self._states.clear()
                self._actions.clear()
                self._states.append(event.positions)
                self._stamp = event.stamp
                self.revision += 1
            elif isinstance(event, Refresh):
                self._stamp = event.stamp
            elif isinstance(event, Dropped):
                notes.append(f"dropped: {event.reason}")
        return notes

    @property
    def held_point_tolerance_m(self) -> float:
        """The pairing's held-point tolerance [m] (:attr:`Pairing.held_point_tolerance_m`)."""
        return self._pairing.held_point_tolerance_m

    @held_point_tolerance_m.setter
    def held_point_tolerance_m(self, value: float) -> None:
        self._pairing.held_point_tolerance_m = value

    @property
    def ready(self) -> bool:
        return len(self._states) > 0

    def window(self) -> Window:
        """The current window (fewer than ``length`` states early in a run)."""
        if not self._states:
            raise ValueError("no rope state received yet")
        n = len(self._states)
        actions = np.array(list(self._actions)[len(self._actions) - (n - 1) :]) if n > 1 else np.zeros((0, 3))
        return Window(np.stack(list(self._states)), actions.reshape(-1, 3), self._stamp)
