"""Pairing a stream of rope states and executed actions into a warm-up window for a forecaster.

The sim publishes each executed action just before the state it produced, and republishes the
current state (byte-identical) at a fixed rate in between. A *change* of the state is a step of
the trajectory; it is paired with the executed action received just before it, or just after
it (two subscriptions may deliver in either order). A change that no action explains (a lost
message, a reset) restarts the history from that state.
"""

from __future__ import annotations

import collections
import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class Window:
    """The last ``W`` trajectory states ``(W, L, 3)`` [m], the ``W-1`` actions between them and
    the stamp of the last state (whatever the caller gave with it)."""

    states: np.ndarray
    actions: np.ndarray
    stamp: object


class ObservationHistory:
    """Keeps the last ``length`` trajectory steps."""

    def __init__(self, length: int):
        if length < 1:
            raise ValueError(f"history length must be positive, got {length}")
        self.length = length
        self._states: collections.deque = collections.deque(maxlen=length)
        self._stamps: collections.deque = collections.deque(maxlen=length)
        self._actions: collections.deque = collections.deque(maxlen=max(0, length - 1))
        self._pending: np.ndarray | None = None  # an action whose state has not arrived
        self._unpaired: tuple[np.ndarray, object] | None = None  # a changed state whose action has not
        self.steps = 0
        self.restarts = 0
        self.revision = 0
        """Changes whenever the window's states or actions change (not on stamp refreshes)."""

    def _append(self, positions: np.ndarray, stamp: object, action: np.ndarray) -> None:
        self._actions.append(action)
        self._states.append(positions)
        self._stamps.append(stamp)
        self.steps += 1
        self.revision += 1

    def _restart(self, positions: np.ndarray, stamp: object) -> None:
        self._states.clear()
        self._stamps.clear()
        self._actions.clear()
        self._states.append(positions)
        self._stamps.append(stamp)
        self.restarts += 1
        self.revision += 1

    def add_action(self, action: np.ndarray) -> None:
        """An executed action ``[segment, dx_m, dy_m]``."""
        action = np.asarray(action, dtype=np.float64).reshape(3)
        if self._unpaired is not None:
            self._append(*self._unpaired, action)
            self._unpaired = None
            return
        replaced = self._pending is not None
        self._pending = action
        if replaced:
            raise ValueError("two executed actions without a state change between them; kept the second")

    def add_state(self, positions: np.ndarray, stamp: object) -> None:
        """A rope state ``(L, 3)`` [m] with its stamp (any object: seconds, a ROS time...)."""
        positions = np.asarray(positions, dtype=np.float64)
        if not self._states:
            self._restart(positions, stamp)
            self.restarts = 0
            return
        if self._unpaired is not None and np.array_equal(positions, self._unpaired[0]):
            return  # republished while its action is still on the way
        if self._unpaired is None and np.array_equal(positions, self._states[-1]):
            self._stamps[-1] = stamp  # the same rest state again
            return
        if self._pending is not None:
            self._append(positions, stamp, self._pending)
            self._pending = None
        elif self._unpaired is not None:  # the previous change never got its action
            self._restart(*self._unpaired)
            self._unpaired = (positions, stamp)
        else:
            self._unpaired = (positions, stamp)

    @property
    def ready(self) -> bool:
        return len(self._states) > 0

    def window(self) -> Window:
        """The current window (fewer than ``length`` states early in a run)."""
        if not self._states:
            raise ValueError("no rope state received yet")
        n = len(self._states)
        actions = np.array(list(self._actions)[len(self._actions) - (n - 1) :]) if n > 1 else np.zeros((0, 3))
        return Window(np.stack(list(self._states)), actions.reshape(-1, 3), self._stamps[-1])
