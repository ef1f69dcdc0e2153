"""Which plan row runs next: the sim's plan policy (preempt / queue) and reset, without ROS or MuJoCo.

Events in: :meth:`PlanExecutor.submit` (a checked plan and its identity, from the thread that
receives plans), :meth:`PlanExecutor.reset` (the rope was reset) and :meth:`PlanExecutor.next_row`
(the executing thread asks what to do next, once it has applied the row it got before).
Decisions out: a :class:`Row` to execute, or what happened to a plan: :class:`Replaced`,
:class:`Preempted`, :class:`Refused`, :class:`Finished`, :class:`Dropped`. Each decision's
``message`` is the line a node logs for it.

Policies. ``preempt`` (what model-predictive control wants): the newest plan wins; it replaces a
plan still waiting (:class:`Replaced`), and a running plan stops after its current row
(:class:`Preempted`, reported by the next :meth:`~PlanExecutor.next_row`). ``queue``: plans run in
arrival order, at most ``queue_depth`` wait, more are refused (:class:`Refused`). A reset, under
either policy, drops every waiting plan (:class:`Dropped`) and stops the running one after its
current row (:class:`Preempted` with ``by_reset``). A plan whose rows have all been handed out
finishes (:class:`Finished`) even when a newer plan or a reset comes during its last row.

Threads: every method may be called from any thread; one lock guards the state and a condition
variable wakes a :meth:`~PlanExecutor.next_row` that waits for a plan. :meth:`~PlanExecutor.close`
wakes it for good: from then on it returns ``None`` at once, so the executing thread ends.
"""

from __future__ import annotations

import collections
import dataclasses
import threading

import numpy as np

POLICIES = ("preempt", "queue")


@dataclasses.dataclass(frozen=True)
class Row:
    """Execute action ``[segment, dx, dy]`` ([m]): row ``step`` (from 0) of plan ``plan``."""

    plan: str
    step: int
    segment: int
    dx: float
    dy: float


@dataclasses.dataclass(frozen=True)
class Replaced:
    """Plan ``old`` was still waiting when plan ``new`` arrived (``preempt``): it never runs."""

    old: str
    new: str

    @property
    def message(self) -> str:
        return f"plan {self.old} replaced before it started by plan {self.new}"


@dataclasses.dataclass(frozen=True)
class Preempted:
    """Plan ``plan`` stopped after ``done`` of its ``total`` rows: a newer plan came, or a reset."""

    plan: str
    done: int
    total: int
    by_reset: bool = False

    @property
    def message(self) -> str:
        cause = "stopped by the reset" if self.by_reset else "preempted"
        return f"plan {self.plan} {cause} after {self.done} of {self.total} actions"


@dataclasses.dataclass(frozen=True)
class Refused:
    """Plan ``plan`` of ``actions`` rows was refused: ``waiting`` plans wait already (``queue``)."""

    plan: str
    actions: int
    waiting: int

    @property
    def message(self) -> str:
        return f"plan queue full ({self.waiting} waiting): refused plan {self.plan} of {self.actions} actions"


@dataclasses.dataclass(frozen=True)
class Finished:
    """Every one of the ``actions`` rows of plan ``plan`` ran; ``in_all`` rows have run since start."""

    plan: str
    actions: int
    in_all: int

    @property
    def message(self) -> str:
        return f"executed plan {self.plan} of {self.actions} actions ({self.in_all} in all)"


@dataclasses.dataclass(frozen=True)
class Dropped:
    """Plan ``plan`` was waiting when the rope was reset: it never runs."""

    plan: str

    @property
    def message(self) -> str:
        return f"plan {self.plan} dropped by the reset before it started"


Report = Replaced | Preempted | Refused | Finished | Dropped
"""What became of a plan (each with the ``message`` a node logs)."""


@dataclasses.dataclass
class _Plan:
    identity: str
    rows: np.ndarray  # (N, 3): [segment, dx_m, dy_m]
    handed_out: int = 0  # rows given to the executing thread
    stopped: bool = False  # a newer plan or a reset stops it after its current row
    by_reset: bool = False  # the first of those was a reset


class PlanExecutor:
    """The plans waiting and the one running, under ``policy`` (one of :data:`POLICIES`).

    ``queue_depth`` (>= 1): plans that may wait under ``queue``; ``preempt`` keeps at most one.
    ``ValueError`` for a policy or depth that is not one of those.
    """

    def __init__(self, policy: str = "preempt", queue_depth: int = 4) -> None:
        if policy not in POLICIES:
            raise ValueError(f"plan_policy must be {' or '.join(POLICIES)}, got {policy!r}")
        if queue_depth < 1:
            raise ValueError(f"queue_depth must be at least 1, got {queue_depth}")
        self.preempt = policy == "preempt"
        self.queue_depth = 1 if self.preempt else queue_depth
        self._waiting: collections.deque[_Plan] = collections.deque()
        self._running: _Plan | None = None
        self._in_all = 0  # rows handed out since start
        self._closed = False
        self._changed = threading.Condition()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    def submit(self, identity: str, rows: np.ndarray) -> list[Replaced | Refused]:
        """Take the checked plan ``rows`` ``(N, 3)`` named ``identity``.

        Returns what became of an earlier plan or of this one: ``[Replaced]`` (``preempt``, a plan
        was waiting), ``[Refused]`` (``queue``, full), else ``[]`` (it waits; under ``preempt`` a
        running plan is then stopped after its current row). ``ValueError`` for an empty plan.
        """
        plan = _Plan(identity, np.asarray(rows, dtype=np.float64).reshape(-1, 3))
        if not len(plan.rows):
            raise ValueError(f"plan {identity} has no rows")
        with self._changed:
            reports: list[Replaced | Refused] = []
            if self.preempt:
                reports = [Replaced(waiting.identity, identity) for waiting in self._waiting]
                self._waiting.clear()
                self._stop_running(by_reset=False)
            elif len(self._waiting) >= self.queue_depth:
                return [Refused(identity, len(plan.rows), len(self._waiting))]
            self._waiting.append(plan)
            self._changed.notify_all()
            return reports

    def reset(self) -> list[Dropped]:
        """The rope is reset: drop the waiting plans (returned, oldest first), stop the running one
        after its current row."""
        with self._changed:
            dropped = [Dropped(plan.identity) for plan in self._waiting]
            self._waiting.clear()
            self._stop_running(by_reset=True)
            return dropped

    def next_row(self, timeout_s: float | None = None) -> Row | Preempted | Finished | None:
        """What the executing thread does next, once it has applied the row it got before.

        A :class:`Row` to execute; or the end of the running plan (:class:`Finished` when all its
        rows were handed out, else :class:`Preempted`), to report before asking again. Blocks
        until a plan waits; ``None`` after ``timeout_s`` [s] (``None``: no limit) or once
        :meth:`close` was called.
        """
        with self._changed:
            if self._closed:
                return None
            plan = self._running
            if plan is not None and plan.handed_out == len(plan.rows):
                self._running = None
                return Finished(plan.identity, len(plan.rows), self._in_all)
            if plan is not None and plan.stopped:
                self._running = None
                return Preempted(plan.identity, plan.handed_out, len(plan.rows), plan.by_reset)
            if plan is None:
                if not self._changed.wait_for(lambda: self._waiting or self._closed, timeout_s) or self._closed:
                    return None
                plan = self._running = self._waiting.popleft()
            segment, dx, dy = plan.rows[plan.handed_out]
            row = Row(plan.identity, plan.handed_out, int(segment), float(dx), float(dy))
            plan.handed_out += 1
            self._in_all += 1
            return row

    def close(self) -> None:
        """Shut down: :meth:`next_row` returns ``None`` from now on, a waiting one at once."""
        with self._changed:
            self._closed = True
            self._changed.notify_all()

    def _stop_running(self, by_reset: bool) -> None:
        """Stop the running plan after its current row (the lock is held)."""
        plan = self._running
        if plan is not None and not plan.stopped:
            plan.stopped, plan.by_reset = True, by_reset
