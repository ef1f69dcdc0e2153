"""``ros2 run ropedreamer_ros predictor``: 50-step rope forecasts for every action plan.

Topics (relative names, :mod:`ropedreamer_core.interfaces`): subscribes ``rope/state`` and
``rope/executed_action`` (the observed trajectory, filtered into the model's latent state over
the last ``warmup`` steps, as in the paper's protocol), ``rope/held_segment`` (latched) and
``rope/action`` (plans). For each plan it publishes ``rope/forecast/plan`` (the plan's id, see
:func:`ropedreamer_core.plans.plan_id`, its rows as forecast and the state the forecast starts
from), then ``rope/forecast``
(trajectory_msgs/MultiDOFJointTrajectory: one point per planned action up to ``horizon``, one
transform per rope point, stamped with the stamp of the state the forecast starts from), written
as CDR bytes straight from the arrays, and, only while someone subscribes, RViz line strips on
``rope/forecast/markers`` (a DELETEALL first, so a shorter forecast leaves no old strips; CDR
bytes written straight from the arrays as well: ``tools/bench_markers.py``).

Start state: a plan that arrives while the sim is idle starts from the newest state, and is
forecast from it at once. One that arrives while the sim runs a plan (its executed actions name
their plan and row, and that plan has rows left) starts later, from a state not reached yet: its
forecast waits until the sim executes the plan's first row, and starts from the state that row
started from (plans the sim replaced before they started get no forecast, and are counted as
superseded). A plan whose first row the sim executed before the plan reached the predictor, one
that started from a state the predictor never received, and the plans still waiting at shutdown
get no forecast either; each is logged, and the totals by reason at shutdown.

Load: the message callbacks only decode and pair messages; the model runs on a worker thread.
It forecasts plans newest first and, when no plan waits, filters the newest observed window
into its belief ahead of the next plan (windows that a newer one replaced before the worker got
to them are filtered only if a plan needs them; the counts at shutdown). A plan that arrives while a forecast is
running waits; a newer one replaces it, as it replaces a plan waiting for a busy sim; every plan
replaced so is counted and logged (``superseded``, at most one warning per second; the total at
shutdown), never dropped in silence: when plans arrive faster than forecasts, the latency stays
about two forecasts, not a growing queue.

A plan that moves another segment than the held one is refused with a warning (the models were
trained on held-segment actions only). When the newest state is older than ``stale_after_s`` a
plan still gets its forecast, with a warning that the sim may have stopped. Plan-to-publish
latency is logged at debug level.
"""

from __future__ import annotations

import collections
import threading
import time

import numpy as np
import torch
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, Int32
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from ropedreamer_core import interfaces
from ropedreamer_core.history import ObservationHistory
from ropedreamer_core.messages.codec import (
    decode_executed_action,
    decode_float64_multiarray,
    decode_pose_array,
    encode_forecast,
    encode_forecast_markers,
    encode_plan_record,
)
from ropedreamer_core.plans import check_rope_state, parse_action_plan, plan_id
from ropedreamer_ros.parameters import Param, declare
from ropedreamer_ros.runner import load_node_checkpoint, run
from ropedreamer_ros.topics import qos_of

PARAMS = [
    Param("checkpoint", "", "a best.pt from `ropedreamer train`; empty: the shipped checkpoint"),
    Param("horizon", 50, "forecast steps per plan (a longer plan is cut)", low=1, high=10_000, runtime=True),
    Param("warmup", 5, "observed steps filtered into the latent state", low=1, high=1000),
    Param("max_step_m", 0.1, "longest accepted action displacement [m]", low=0.0, high=10.0, runtime=True),
    Param("max_plan_actions", 1000, "longest accepted plan [actions]", low=1, high=1_000_000, runtime=True),
    Param("link_tolerance", 0.1, "relative link-length error accepted in rope/state", low=0.0, high=1.0, runtime=True),
    Param("stale_after_s", 5.0, "warn when the newest state is older than this at a plan [s]", low=0.0, runtime=True),
    Param(
        "inference",
        "fast",
        "forecast path: fast (native kernel, fp16 weights, within 0.5 mm) or eager (fp32 PyTorch reference)",
        choices=("fast", "eager"),
    ),
    Param("threads", 2, "inference threads (the fast kernel runs RopeDreamer-Res's two chains on 2)", low=1, high=256),
    Param("frame_id", "world", "frame of the forecast markers"),
]


RECENT_WINDOWS = 8  # windows kept (and their beliefs) for plans whose start overtook them


class PredictorNode(Node):
    def __init__(self) -> None:
        super().__init__("rope_predictor")
        p = declare(self, PARAMS, lambda name, value: setattr(self, name, value))
        path, warmup = p["checkpoint"], p["warmup"]
        self.horizon, self.max_step_m, self.max_plan_actions = p["horizon"], p["max_step_m"], p["max_plan_actions"]
        self.link_tolerance, self.stale_after_s, self.frame_id = p["link_tolerance"], p["stale_after_s"], p["frame_id"]
        torch.set_num_threads(p["threads"])
        checkpoint, path = load_node_checkpoint(path)
        self.forecaster = checkpoint.forecaster(p["inference"])  # the fast path is built and warmed up here
        self.get_logger().info(f"forecasts through {self.forecaster.description}")
        self.n_points = self.forecaster.n_segments
        self.history = ObservationHistory(warmup)
        self._windows: dict = {}  # window stamp -> (history revision, window), the newest RECENT_WINDOWS
        self._newest_window = None  # (history revision, window) of the newest window
        self._beliefs: dict[int, object] = {}  # history revision -> belief (the worker's only)
        self.windows_seen = 0  # windows the history produced (the executor thread's count)
        self.filterings = 0  # windows the worker filtered into a belief (ahead of time or for a plan)
        self.held_segment: int | None = None  # from rope/held_segment; None: not heard yet
        self._state_received_at: float | None = None  # time.monotonic() of the newest state
        self._plan_lengths: dict[str, int] = {}  # rows of the plans seen, by id (the newest 100)
        self._running: tuple[str, int, float] | None = None  # plan, row, time of the newest executed action
        self._waiting: dict[str, tuple[np.ndarray, float]] = {}  # plans the busy sim has not started, by id
        self._queued = None  # (plan id, rows, arrival time, history revision, window): the next forecast
        self.superseded = 0  # plans replaced before their forecast ran
        self.not_forecast: collections.Counter[str] = collections.Counter()  # other plans left without, by reason
        self._starts: dict[str, int] = {}  # times the sim started each plan (the newest 100 ids)
        self._start_sources: dict = {}  # plan id -> stamp of the state its newest start began from
        self._arrivals: dict[str, int] = {}  # times each plan arrived here (the newest 100 ids)
        self._wake = threading.Condition()
        self._stopping = False
        self._worker = threading.Thread(target=self._forecast_worker, name="rope-forecasts", daemon=True)
        self._worker.start()
        i = interfaces
        self.forecast_pub = self.create_publisher(MultiDOFJointTrajectory, i.FORECAST.name, qos_of(i.FORECAST))
        self.plan_pub = self.create_publisher(Float64MultiArray, i.FORECAST_PLAN.name, qos_of(i.FORECAST_PLAN))
        self.marker_pub = self.create_publisher(MarkerArray, i.FORECAST_MARKERS.name, qos_of(i.FORECAST_MARKERS))
        self.create_subscription(PoseArray, i.STATE.name, self.on_state, qos_of(i.STATE), raw=True)
        self.create_subscription(
            Float64MultiArray, i.EXECUTED_ACTION.name, self.on_executed, qos_of(i.EXECUTED_ACTION), raw=True
        )
        self.create_subscription(Int32, i.HELD_SEGMENT.name, self.on_held_segment, qos_of(i.HELD_SEGMENT))
        self.create_subscription(Float64MultiArray, i.ACTION.name, self.on_plan, qos_of(i.ACTION), raw=True)
        self.get_logger().info(f"{checkpoint.name} from {path} ready for ropes of {self.n_points} points")

    def on_state(self, data: bytes) -> None:
        try:
            state = decode_pose_array(data)
            positions = check_rope_state(
                state.positions, self.n_points, self.forecaster.link_length_m, self.link_tolerance
            )
        except ValueError as error:
            self.get_logger().warning(f"ignored a state on {self.resolve_topic_name(interfaces.STATE.name)}: {error}")
            return
        self._state_received_at = time.monotonic()
        if not self.history.ready:
            self.get_logger().info("first rope state received: forecasting plans from now on")
        self._log_pairing(self.history.add_state(positions, state.stamp))
        self._note_window()

    def on_executed(self, data: bytes) -> None:
        try:
            dims, executed = decode_executed_action(data)
            parse_action_plan(executed.action, self.n_points, self.max_step_m, dims)
        except ValueError as error:
            self.get_logger().warning(f"ignored {self.resolve_topic_name(interfaces.EXECUTED_ACTION.name)}: {error}")
            return
        if executed.plan is not None:
            if executed.step == 0:
                _count(self._starts, executed.plan)
                _keep_newest(self._start_sources, executed.plan, executed.source)
            if executed.step == 0 and executed.plan in self._waiting:
                self._replace_older_waiting(executed.plan)
                plan, arrived = self._waiting.pop(executed.plan)
                self._forecast_from(executed.plan, plan, arrived, executed.source)
            self._running = (executed.plan, executed.step, time.monotonic())
        self._log_pairing(self.history.add_action(executed))
        self._note_window()  # the action may have settled a waiting state: a new window

    def _sim_busy(self) -> bool:
        """Whether the sim is running a plan with rows left (as its newest executed action says)."""
        if self._running is None:
            return False
        identity, row, at = self._running
        if time.monotonic() - at >= max(1.0, self.stale_after_s):
            return False
        length = self._plan_lengths.get(identity)
        # rows left, or plans still waiting: the sim may have just started one of them
        return bool(self._waiting) or (length is not None and row < length - 1)

    def on_held_segment(self, message: Int32) -> None:
        if message.data != self.held_segment:
            self.get_logger().info(f"the sim holds segment {message.data}: plans must move it")
        self.held_segment = int(message.data)

    def _log_pairing(self, notes: list[str]) -> None:
        """Log what the history could not pair, or where it restarted (a sim reset, a lost message)."""
        for note in notes:
            self.get_logger().warning(note)

    def on_plan(self, data: bytes) -> None:
        start = time.perf_counter()
        try:
            dims, values = decode_float64_multiarray(data)
            plan = parse_action_plan(
                values, self.n_points, self.max_step_m, dims, self.max_plan_actions, self.held_segment
            )
            identity = plan_id(dims, plan)
        except ValueError as error:
            self.get_logger().warning(f"ignored a plan on {self.resolve_topic_name(interfaces.ACTION.name)}: {error}")
            return
        arrivals = _count(self._arrivals, identity)  # before any refusal: the sim may run it all the same
        if not self.history.ready:
            self.get_logger().warning("got a plan before any rope state: no forecast")
            return
        _keep_newest(self._plan_lengths, identity, len(plan))
        if self._starts.get(identity, 0) >= arrivals:
            # its start overtook it (another topic; the executor may serve that one first)
            self._waiting.pop(identity, None)
            self._replace_older_waiting(identity)
            self._forecast_from(identity, plan[: self.horizon], start, self._start_sources.get(identity))
            return
        if self._sim_busy():
            self._waiting.pop(identity, None)  # the same plan again: wait for its newest arrival
            self._waiting[identity] = (plan[: self.horizon], start)
            while len(self._waiting) > 100:
                self._supersede(next(iter(self._waiting)), identity, "before it started")
                del self._waiting[next(iter(self._waiting))]
            self.get_logger().debug(f"plan {identity}: the sim is busy; forecasting when its first row starts")
            return
        for older in list(self._waiting):  # the sim is idle: these will not start any more
            self._supersede(older, identity, "before it started")
        self._waiting.clear()
        self._forecast(identity, plan[: self.horizon], start)

    def _replace_older_waiting(self, identity: str) -> None:
        """Count the plans waiting before ``identity`` (which the sim started) as replaced unstarted."""
        for older in list(self._waiting):
            if older == identity:
                break
            self._supersede(older, identity, "before it started")
            del self._waiting[older]

    def _forecast_from(self, identity: str, plan: np.ndarray, start: float, source) -> None:
        """Queue the forecast of a plan the sim started from the state stamped ``source``.

        From that state's window when it is one of the newest here, whatever the order in which
        the plan, its first executed row and that state arrived; else the plan is counted.
        """
        if source in self._windows:
            self._forecast(identity, plan, start, source)
        else:
            self._no_forecast(identity, "it started from a state not received here")

    def _forecast(self, identity: str, plan: np.ndarray, start: float, at=None) -> None:
        """Queue the forecast of ``plan (H, 3)`` for the worker.

        From the newest window, or from the window ending at the state stamped ``at`` (one of
        the newest here). ``start``: when the plan arrived (``time.perf_counter()``), for the
        latency log.
        """
        age_s = time.monotonic() - self._state_received_at
        if age_s > self.stale_after_s:
            self.get_logger().warning(
                f"the newest rope state is {age_s:.1f} s old (stale_after_s {self.stale_after_s:g}): "
                "forecasting from it, but is the sim still running?"
            )
        revision, window = self._newest_window if at is None else self._windows[at]
        job = (identity, plan, start, revision, window)
        with self._wake:
            if self._queued is not None:
                self._supersede(self._queued[0], identity, "before its forecast ran")
            self._queued = job
            self._wake.notify()

    def _no_forecast(self, identity: str, reason: str) -> None:
        """Count (and log) a plan that gets no forecast for ``reason``."""
        self.not_forecast[reason] += 1
        self.get_logger().warning(f"plan {identity}: no forecast: {reason}")

    def _supersede(self, old: str, new: str, when: str) -> None:
        """Count and log (at most once a second) a plan replaced by a newer one without a forecast."""
        self.superseded += 1
        self.get_logger().warning(
            f"plan {old} superseded by plan {new} {when} ({self.superseded} so far): "
            "plans arrive faster than they start or are forecast",
            throttle_duration_sec=1.0,
        )

    def _note_window(self) -> None:
        """Keep the history's current window (when it changed) for the worker to filter."""
        if not self.history.ready:
            return
        window, revision = self.history.window(), self.history.revision
        with self._wake:
            newest = self._newest_window
            if newest is not None and newest[0] == revision and newest[1].stamp == window.stamp:
                return
            if newest is None or newest[0] != revision:  # new states or actions, not a new stamp only
                self.windows_seen += 1
                self._wake.notify()
            self._newest_window = (revision, window)
            _keep_newest(self._windows, window.stamp, self._newest_window, RECENT_WINDOWS)

    def _forecast_worker(self) -> None:
        """Forecast the queued plan; with none queued, filter the newest window ahead of time."""
        while True:
            with self._wake:
                while not self._stopping and self._queued is None and not self._newest_unfiltered():
                    self._wake.wait()
                if self._stopping:
                    return
                job, self._queued = self._queued, None
                newest = self._newest_window
            try:
                if job is None:
                    self._belief_of(*newest)
                else:
                    self._publish_forecast(*job)
            except Exception as error:
                if self._stopping:
                    return  # shutting down: the context may have gone first
                what = "filtering the newest window" if job is None else f"forecast of plan {job[0]}"
                self.get_logger().error(f"{what} failed: {type(error).__name__}: {error}", throttle_duration_sec=1.0)

    def _newest_unfiltered(self) -> bool:
        return self._newest_window is not None and self._newest_window[0] not in self._beliefs

    def _belief_of(self, revision: int, window):
        """Return the belief of ``window`` (history ``revision``), filtered once, on the worker thread."""
        belief = self._beliefs.get(revision)
        if belief is None:
            self.filterings += 1
            try:
                belief = self.forecaster.observe(window.states[None], window.actions[None])
            finally:  # a failed one is marked (None), not retried ahead of time: only when a plan asks
                _keep_newest(self._beliefs, revision, belief, RECENT_WINDOWS)
        return belief

    def _publish_forecast(self, identity: str, plan: np.ndarray, start: float, revision: int, window) -> None:
        """Roll ``plan (H, 3)`` out from ``window`` (history ``revision``) and publish."""
        belief, stamp = self._belief_of(revision, window), window.stamp
        points, frames = self.forecaster.forecast_poses(belief, plan[None])
        points = points[0].numpy().astype(np.float64)
        orientations = frames[0].numpy()[..., [1, 2, 3, 0]].astype(np.float64)  # -> ROS (x, y, z, w)
        self.plan_pub.publish(encode_plan_record(plan, identity, stamp))
        self.forecast_pub.publish(encode_forecast(points, orientations, stamp, self.frame_id))
        latency_ms = 1e3 * (time.perf_counter() - start)
        if self.marker_pub.get_subscription_count() > 0:
            self.marker_pub.publish(encode_forecast_markers(points, stamp, self.frame_id))
        self.get_logger().debug(
            f"forecast of plan {identity} ({len(plan)} steps) published {latency_ms:.1f} ms after the plan arrived"
        )

    def close(self) -> None:
        with self._wake:
            self._stopping = True
            self._wake.notify()
        self._worker.join(timeout=5.0)
        self.not_forecast["still waiting for the sim to start it at shutdown"] += len(self._waiting)
        if self._queued is not None:
            self.not_forecast["queued for its forecast at shutdown"] += 1
        if self.superseded:
            self.get_logger().info(f"{self.superseded} plans were superseded before their forecast")
        self.get_logger().info(
            f"{self.windows_seen} observed windows, {self.filterings} filtered into beliefs "
            "(ahead of a plan when the model was free, or for a plan; newer windows replaced the others first)"
        )
        for reason, count in self.not_forecast.items():
            if count:
                self.get_logger().info(f"{count} plans got no forecast: {reason}")


def _count(counts: dict[str, int], identity: str, keep: int = 100) -> int:
    """Add one to ``counts[identity]`` (keeping the newest ``keep`` ids); the new count."""
    return _keep_newest(counts, identity, counts.get(identity, 0) + 1, keep)


def _keep_newest(values: dict, key, value, keep: int = 100):
    """Set ``values[key] = value`` as the newest entry, dropping the oldest beyond ``keep``; ``value``."""
    values.pop(key, None)
    values[key] = value
    while len(values) > keep:
        values.pop(next(iter(values)))
    return value


def main() -> None:
    raise SystemExit(run(PredictorNode, "rope_predictor"))


if __name__ == "__main__":
    main()
