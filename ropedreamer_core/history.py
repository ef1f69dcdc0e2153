"""Pairing a stream of rope states and executed actions into a warm-up window for a forecaster.

The sim publishes each executed action *before* the state it produced, and republishes the
current state at a fixed rate in between. A state that follows an executed action is a new step
of the trajectory; a state without one is the same rest state again (it refreshes the stamp).
"""

from __future__ import annotations

import collections
import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class Window:
    """The last ``W`` trajectory states ``(W, L, 3)`` [m], the ``W-1`` actions between them and
    the stamp [s] of the last state."""

    states: np.ndarray
    actions: np.ndarray
    stamp_s: float


class ObservationHistory:
    """Keeps the last ``length`` trajectory steps."""

    def __init__(self, length: int):
        if length < 1:
            raise ValueError(f"history length must be positive, got {length}")
        self.length = length
        self._states: collections.deque = collections.deque(maxlen=length)
        self._actions: collections.deque = collections.deque(maxlen=length - 1 if length > 1 else 0)
        self._pending: np.ndarray | None = None
        self._stamp_s = 0.0
        self.steps = 0

    def add_action(self, action: np.ndarray) -> None:
        """An executed action ``[segment, dx_m, dy_m]``; the next state is its result."""
        if self._pending is not None:
            raise ValueError("two executed actions without a state between them; the first is dropped")
        self._pending = np.asarray(action, dtype=np.float64).reshape(3)

    def add_state(self, positions: np.ndarray, stamp_s: float) -> None:
        """A rope state ``(L, 3)`` [m] with its stamp [s]."""
        if self._pending is not None and self._states:
            self._actions.append(self._pending)
            self._states.append(np.asarray(positions, dtype=np.float64))
            self.steps += 1
        elif self._states:
            self._states[-1] = np.asarray(positions, dtype=np.float64)  # the same rest state again
        else:
            self._states.append(np.asarray(positions, dtype=np.float64))
        self._pending = None
        self._stamp_s = stamp_s

    def discard_pending(self) -> None:
        self._pending = None

    @property
    def ready(self) -> bool:
        return len(self._states) > 0

    def window(self) -> Window:
        """The current window (fewer than ``length`` states early in a run)."""
        if not self._states:
            raise ValueError("no rope state received yet")
        actions = np.array(list(self._actions)[len(self._actions) - (len(self._states) - 1):]) if len(self._states) > 1 else np.zeros((0, 3))
        return Window(np.stack(list(self._states)), actions.reshape(-1, 3), self._stamp_s)
