"""Which plan the predictor forecasts, from which observed window, and when: free of ROS and of the model.

:class:`ForecastScheduler` is fed with events, each with the time ``now`` [s, any monotonic
clock]: a rope state, an executed action, a plan, the held segment. Each checks its input
(``ValueError``, one line, for what a node ignores) and returns the decisions it settles, in
order: :class:`Forecast` (the plan queued for the worker, and the window it starts from),
:class:`Superseded` (a plan a newer one replaced before its forecast), :class:`NoForecast` and
:class:`Note` (lines for the log). Every decision has a ``level`` and a ``message``.

Start state: a plan that arrives while the sim is idle is forecast from the newest window. One
that arrives while the sim runs a plan (its newest executed action names a plan with rows left,
or plans wait) waits until the sim executes its first row, and is forecast from the window ending
at the state that row started from; plans still waiting before it are superseded. A plan whose
first row was executed before the plan arrived (its start overtook it) is forecast from that
row's start state when that is one of the :data:`RECENT_WINDOWS` newest windows; else it gets no
forecast (:data:`STARTED_UNSEEN`).

The worker: :meth:`ForecastScheduler.next_work` hands out the queued forecast (one at most: a
newer plan supersedes it) or, with none queued, the newest window while it has no belief yet
(filtered ahead of the next plan); :meth:`ForecastScheduler.filtered` records each belief.

Threads: not thread-safe; the caller holds one lock around every call (the predictor node holds
its ``_wake`` condition). The event methods (and changes of the limits, plain attributes) come
from the node's executor thread, :meth:`~ForecastScheduler.next_work` and
:meth:`~ForecastScheduler.filtered` from its worker thread, :meth:`~ForecastScheduler.close`
once the worker has stopped.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
from typing import ClassVar

import numpy as np

from ropedreamer_core.history import ObservationHistory, Window
from ropedreamer_core.messages.codec import ExecutedAction
from ropedreamer_core.perception import RopeInput
from ropedreamer_core.plans import parse_action_plan, plan_id

RECENT_WINDOWS = 8
"""Windows kept (and their beliefs) for plans whose start overtook them."""
PLAN_MEMORY = 100
"""Plan ids remembered (lengths, arrivals, starts) and plans kept waiting for a busy sim."""
BEFORE_START, BEFORE_FORECAST = "before it started", "before its forecast ran"
"""When a plan was superseded (:attr:`Superseded.when`)."""
STARTED_UNSEEN = "it started from a state not received here"
WAITING_AT_SHUTDOWN = "still waiting for the sim to start it at shutdown"
QUEUED_AT_SHUTDOWN = "queued for its forecast at shutdown"


class NewestMap(collections.OrderedDict):
    """A dict of at most ``capacity`` entries: :meth:`put` makes a key the newest and drops the oldest."""

    def __init__(self, capacity: int):
        super().__init__()
        self.capacity = capacity

    def put(self, key: object, value: object) -> list:
        """Set ``key`` to ``value`` as the newest entry; return the keys dropped beyond ``capacity``, oldest first."""
        self.pop(key, None)
        self[key] = value
        return [self.popitem(last=False)[0] for _ in range(len(self) - self.capacity)]

    def count(self, key: object) -> int:
        """Add one to the count held at ``key`` (0 when absent), as the newest entry; the new count."""
        self.put(key, self.get(key, 0) + 1)
        return self[key]


@dataclasses.dataclass(frozen=True)
class Note:
    """A line for the log at ``level`` ("debug", "info" or "warning")."""

    level: str
    message: str


@dataclasses.dataclass(frozen=True, eq=False)
class Forecast:
    """Forecast plan ``identity``'s ``rows (H, 3)`` from ``window``, the observed window of history
    ``revision`` (its belief's key); ``arrived``: the ``now`` at which the plan arrived [s]."""

    identity: str
    rows: np.ndarray
    arrived: float
    revision: int
    window: Window
    level: ClassVar[str] = "debug"

    @property
    def message(self) -> str:
        return f"plan {self.identity}: forecast of {len(self.rows)} steps queued"


@dataclasses.dataclass(frozen=True)
class Filtering:
    """Filter ``window`` (history ``revision``) into a belief ahead of the next plan."""

    revision: int
    window: Window


@dataclasses.dataclass(frozen=True)
class Superseded:
    """Plan ``old`` was replaced by plan ``new`` ``when`` (:data:`BEFORE_START` or
    :data:`BEFORE_FORECAST`) without a forecast; ``total``: plans superseded so far."""

    old: str
    new: str
    when: str
    total: int
    level: ClassVar[str] = "warning"

    @property
    def message(self) -> str:
        return (
            f"plan {self.old} superseded by plan {self.new} {self.when} ({self.total} so far): "
            "plans arrive faster than they start or are forecast"
        )


@dataclasses.dataclass(frozen=True)
class NoForecast:
    """Plan ``identity`` gets no forecast, for ``reason`` (counted by it)."""

    identity: str
    reason: str
    level: ClassVar[str] = "warning"

    @property
    def message(self) -> str:
        return f"plan {self.identity}: no forecast: {self.reason}"


Decision = Note | Forecast | Superseded | NoForecast


class ForecastScheduler:
    """The predictor's plan bookkeeping for a rope of ``n_points`` points ``link_length_m`` [m]
    apart, filtered over the last ``warmup`` steps.

    The limits are plain attributes (a node may change them at run time): ``horizon`` (rows
    forecast per plan), ``max_step_m`` [m], ``max_plan_actions``, ``link_tolerance`` (relative)
    and ``stale_after_s`` [s] (a plan is still forecast from an older newest state, with a warning).
    """

    def __init__(
        self,
        n_points: int,
        link_length_m: float,
        *,
        warmup: int,
        horizon: int,
        max_step_m: float,
        max_plan_actions: int,
        link_tolerance: float,
        stale_after_s: float,
        ropes: RopeInput | None = None,
    ):
        self.n_points, self.link_length_m = n_points, link_length_m
        self.horizon, self.max_step_m, self.max_plan_actions = horizon, max_step_m, max_plan_actions
        self.stale_after_s = stale_after_s
        self.ropes = ropes or RopeInput(n_points, link_length_m)
        """How rope states are taken (exact or perceived); its ``link_tolerance`` is this one's."""
        self.ropes.link_tolerance = link_tolerance
        self.history = ObservationHistory(warmup)
        self.held_segment: int | None = None  # None: not heard yet
        self.superseded = 0  # plans replaced before their forecast ran
        self.not_forecast: collections.Counter[str] = collections.Counter()  # other plans left without, by reason
        self.windows_seen = 0  # windows with new states or actions
        self.filterings = 0  # windows filtered into a belief (ahead of time or for a plan)
        self._state_at: float | None = None  # ``now`` of the newest state
        self._newest: tuple[int, Window] | None = None  # (history revision, window) of the newest window
        self._windows = NewestMap(RECENT_WINDOWS)  # window stamp -> (history revision, window)
        self._beliefs = NewestMap(RECENT_WINDOWS)  # history revision -> belief (None: filtering failed)
        self._lengths = NewestMap(PLAN_MEMORY)  # plan id -> rows
        self._arrivals = NewestMap(PLAN_MEMORY)  # plan id -> times it arrived here
        self._starts = NewestMap(PLAN_MEMORY)  # plan id -> times the sim started it
        self._start_sources = NewestMap(PLAN_MEMORY)  # plan id -> stamp of the state its newest start began from
        self._waiting = NewestMap(PLAN_MEMORY)  # plan id -> (rows, arrived): plans the busy sim has not started
        self._running: tuple[str, int, float] | None = None  # plan, row, ``now`` of the newest executed action
        self._queued: Forecast | None = None  # the next forecast

    @property
    def link_tolerance(self) -> float:
        """Relative link-length error accepted in an exact rope state (a runtime limit)."""
        return self.ropes.link_tolerance

    @link_tolerance.setter
    def link_tolerance(self, value: float) -> None:
        self.ropes.link_tolerance = value

    # ------------------------------------------------------------------ executor thread
    def on_state(self, positions: np.ndarray, stamp: object, now: float) -> list[Decision]:
        """A rope state ``(L, 3)`` [m] stamped ``stamp`` (any hashable); ``ValueError`` when it fails the checks."""
        first = not self.history.ready
        notes, unsettled = self.ropes.into(self.history, positions, stamp)
        if notes is None:  # a frame of a rope that has not settled yet
            return [Note("warning", unsettled)] if unsettled else []
        decisions = [Note("info", "first rope state received: forecasting plans from now on")] if first else []
        self._state_at = now
        decisions += self._observed(notes)
        return decisions

    def on_executed(self, dims: list | None, executed: ExecutedAction, now: float) -> list[Decision]:
        """An executed action with its layout ``dims``; ``ValueError`` when its action fails the checks.

        The first row of a waiting plan queues its forecast from the state that row started from.
        """
        parse_action_plan(executed.action, self.n_points, self.max_step_m, dims)
        self.ropes.front_end.action_executed(executed.action)
        decisions: list[Decision] = []
        if executed.plan is not None:
            if executed.step == 0:
                self._starts.count(executed.plan)
                self._start_sources.put(executed.plan, executed.source)
            if executed.step == 0 and executed.plan in self._waiting:
                decisions += self._supersede_waiting(executed.plan, until=executed.plan)
                rows, arrived = self._waiting.pop(executed.plan)
                decisions += self._forecast_from(executed.plan, rows, arrived, executed.source, now)
            self._running = (executed.plan, executed.step, now)
        return decisions + self._observed(self.history.add_action(executed))  # it may settle a state: a new window

    def on_held_segment(self, segment: int) -> list[Decision]:
        """The segment the gripper holds: from now on, plans must move it."""
        changed = segment != self.held_segment
        self.held_segment = segment
        return [Note("info", f"the sim holds segment {segment}: plans must move it")] if changed else []

    def on_plan(self, dims: list | None, values: np.ndarray, now: float) -> list[Decision]:
        """A plan: flat ``values`` (rows ``[segment, dx_m, dy_m]``) with its layout ``dims``.

        ``ValueError`` when it fails the checks (:func:`~ropedreamer_core.plans.parse_action_plan`,
        the held segment included).
        """
        rows = parse_action_plan(values, self.n_points, self.max_step_m, dims, self.max_plan_actions, self.held_segment)
        identity = plan_id(dims, rows)
        arrivals = self._arrivals.count(identity)  # before any refusal: the sim may run it all the same
        if not self.history.ready:
            return [Note("warning", "got a plan before any rope state: no forecast")]
        self._lengths.put(identity, len(rows))
        rows = rows[: self.horizon]
        if self._starts.get(identity, 0) >= arrivals:  # its start overtook it (the executor served it first)
            self._waiting.pop(identity, None)
            decisions = self._supersede_waiting(identity)
            return decisions + self._forecast_from(identity, rows, now, self._start_sources.get(identity), now)
        if self._sim_busy(now):
            self._waiting.pop(identity, None)  # the same plan again: wait for its newest arrival
            decisions = [
                self._supersede(old, identity, BEFORE_START) for old in self._waiting.put(identity, (rows, now))
            ]
            return decisions + [
                Note("debug", f"plan {identity}: the sim is busy; forecasting when its first row starts")
            ]
        return self._supersede_waiting(identity) + self._forecast(identity, rows, now, now)  # idle: they won't start

    # -------------------------------------------------------------------- worker thread
    def next_work(self) -> tuple[Forecast | Filtering, object] | None:
        """The worker's next job and the belief of its window (None: filter it first, then call
        :meth:`filtered`): the queued forecast, else the newest window while it has no belief; None: nothing to do."""
        if self._queued is not None:
            job, self._queued = self._queued, None
            return job, self._beliefs.get(job.revision)
        if self._newest is not None and self._newest[0] not in self._beliefs:
            return Filtering(*self._newest), None
        return None

    def filtered(self, revision: int, belief: object) -> None:
        """The belief of the window of history ``revision``; None when filtering failed (it is not
        retried ahead of time, only for a plan)."""
        self.filterings += 1
        self._beliefs.put(revision, belief)

    def close(self) -> list[Decision]:
        """At shutdown: count the plans still waiting and queued; the totals to log."""
        self.not_forecast[WAITING_AT_SHUTDOWN] += len(self._waiting)
        self.not_forecast[QUEUED_AT_SHUTDOWN] += self._queued is not None
        self._waiting.clear()
        self._queued = None
        notes = (
            [Note("info", f"{self.superseded} plans were superseded before their forecast")] if self.superseded else []
        )
        notes.append(
            Note(
                "info",
                f"{self.windows_seen} observed windows, {self.filterings} filtered into beliefs "
                "(ahead of a plan when the model was free, or for a plan; newer windows replaced the others first)",
            )
        )
        return notes + [Note("info", f"{n} plans got no forecast: {why}") for why, n in self.not_forecast.items() if n]

    # -------------------------------------------------------------------------- private
    def _sim_busy(self, now: float) -> bool:
        """Whether the sim runs a plan with rows left (as its newest executed action says), or plans wait."""
        if self._running is None:
            return False
        identity, row, at = self._running
        if now - at >= max(1.0, self.stale_after_s):
            return False
        length = self._lengths.get(identity)
        # rows left, or plans still waiting: the sim may have just started one of them
        return bool(self._waiting) or (length is not None and row < length - 1)

    def _observed(self, notes: list[str]) -> list[Decision]:
        """After a state or an action: keep the history's window when it changed; what the history
        could not pair, or where it restarted (a sim reset, a lost message), as warnings."""
        if self.history.ready:
            window, revision = self.history.window(), self.history.revision
            newest = self._newest
            if newest is None or newest[0] != revision or newest[1].stamp != window.stamp:
                self.windows_seen += newest is None or newest[0] != revision  # not for a new stamp only
                self._newest = (revision, window)
                self._windows.put(window.stamp, self._newest)
        return [Note("warning", note) for note in notes]

    def _supersede(self, old: str, new: str, when: str) -> Superseded:
        self.superseded += 1
        return Superseded(old, new, when, self.superseded)

    def _supersede_waiting(self, new: str, until: str | None = None) -> list[Decision]:
        """The plans waiting before ``until`` (all of them when None), superseded by ``new`` unstarted."""
        older = list(itertools.takewhile(lambda identity: identity != until, self._waiting))
        for identity in older:
            del self._waiting[identity]
        return [self._supersede(identity, new, BEFORE_START) for identity in older]

    def _forecast_from(
        self, identity: str, rows: np.ndarray, arrived: float, source: object, now: float
    ) -> list[Decision]:
        """Queue the forecast of a plan the sim started from the state stamped ``source``, when that
        state's window is one of the newest here, whatever the order in which the plan, its first
        executed row and that state arrived."""
        if source not in self._windows:
            self.not_forecast[STARTED_UNSEEN] += 1
            return [NoForecast(identity, STARTED_UNSEEN)]
        return self._forecast(identity, rows, arrived, now, self._windows[source])

    def _forecast(
        self, identity: str, rows: np.ndarray, arrived: float, now: float, start: tuple[int, Window] | None = None
    ) -> list[Decision]:
        """Queue the forecast of ``rows (H, 3)`` from ``start`` (history revision, window; the newest when None)."""
        decisions: list[Decision] = []
        age_s = now - self._state_at
        if age_s > self.stale_after_s:
            decisions.append(
                Note(
                    "warning",
                    f"the newest rope state is {age_s:.1f} s old (stale_after_s {self.stale_after_s:g}): "
                    "forecasting from it, but is the sim still running?",
                )
            )
        if self._queued is not None:
            decisions.append(self._supersede(self._queued.identity, identity, BEFORE_FORECAST))
        self._queued = Forecast(identity, rows, arrived, *(start or self._newest))
        return decisions + [self._queued]
