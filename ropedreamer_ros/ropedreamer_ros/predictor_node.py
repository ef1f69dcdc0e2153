"""``ros2 run ropedreamer_ros predictor``: 50-step rope forecasts for every action plan.

Topics (relative names, :mod:`ropedreamer_core.interfaces`): subscribes ``rope/state`` and
``rope/executed_action`` (the observed trajectory, filtered into the model's latent state over
the last ``warmup`` steps), ``rope/held_segment`` (latched: plans moving another segment are
refused) and ``rope/action`` (plans). For each plan it publishes ``rope/forecast/plan`` (its id,
:func:`ropedreamer_core.plans.plan_id`, its rows as forecast and the state they start from), then
``rope/forecast`` (trajectory_msgs/MultiDOFJointTrajectory: one point per planned action up to
``horizon``, one transform per rope point, stamped with that state's stamp) and, while someone
subscribes, RViz line strips on ``rope/forecast/markers`` (a DELETEALL first); with
``spread_samples`` > 0, then ``rope/forecast/spread`` (the 90% radii of that many sampled
forecasts, :func:`ropedreamer_core.uncertainty.forecast_radius_m`) and, while someone subscribes,
their RViz bands on ``rope/forecast/spread/markers``. All CDR bytes are written
straight from the arrays (``tools/bench_markers.py``).

Which plan is forecast from which state, and which plans are superseded or get no forecast, is
decided by :class:`ropedreamer_core.runtime.forecast_scheduler.ForecastScheduler`; this node
decodes, calls it under one lock (``_wake``) and logs its decisions (superseded plans at most
once a second). A worker thread runs the model: the queued forecast, else the filtering of the
newest window ahead of the next plan. Plan-to-publish latency is logged at debug level.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import numpy as np
import torch
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, Int32
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from ropedreamer_core import interfaces
from ropedreamer_core.messages.codec import (
    decode_executed_action,
    decode_float64_multiarray,
    decode_pose_array,
    encode_band_markers,
    encode_forecast,
    encode_forecast_markers,
    encode_plan_record,
    encode_spread,
)
from ropedreamer_core.node_settings import PredictorSettings
from ropedreamer_core.perception import RopeInput
from ropedreamer_core.runtime.forecast_scheduler import Decision, Filtering, Forecast, ForecastScheduler, Superseded
from ropedreamer_core.settings import build, ros_params
from ropedreamer_core.uncertainty import forecast_radius_m, spread_bands
from ropedreamer_ros.parameters import declare
from ropedreamer_ros.runner import StartupError, load_node_checkpoint, run
from ropedreamer_ros.topics import qos_of, subscribe_latched

PARAMS = ros_params(PredictorSettings)

LIMITS = ("warmup", "horizon", "max_step_m", "max_plan_actions", "link_tolerance", "stale_after_s")  # the scheduler's


class PredictorNode(Node):
    def __init__(self) -> None:
        super().__init__("rope_predictor")
        p = declare(self, PARAMS, lambda name, value: setattr(self.scheduler, name, value))
        torch.set_num_threads(p["threads"])
        checkpoint, path = load_node_checkpoint(p["checkpoint"])
        self.forecaster = checkpoint.forecaster(p["inference"])  # the fast path is built and warmed up here
        self.get_logger().info(f"forecasts through {self.forecaster.description}")
        f, self.frame_id = self.forecaster, p["frame_id"]
        ropes = RopeInput.from_settings(
            f.n_segments, f.link_length_m, build(PredictorSettings, p).ropes, p["link_tolerance"]
        )
        limits = {name: p[name] for name in LIMITS}
        self.scheduler = ForecastScheduler(f.n_segments, f.link_length_m, ropes=ropes, **limits)
        self._wake = threading.Condition()  # held around every scheduler call; wakes the worker
        self._stopping = False
        self._worker = threading.Thread(target=self._forecast_worker, name="rope-forecasts", daemon=True)
        self._worker.start()
        i = interfaces
        self.forecast_pub = self.create_publisher(MultiDOFJointTrajectory, i.FORECAST.name, qos_of(i.FORECAST))
        self.plan_pub = self.create_publisher(Float64MultiArray, i.FORECAST_PLAN.name, qos_of(i.FORECAST_PLAN))
        self.marker_pub = self.create_publisher(MarkerArray, i.FORECAST_MARKERS.name, qos_of(i.FORECAST_MARKERS))
        self.spread_samples, self.calibration = p["spread_samples"], checkpoint.calibration
        if self.spread_samples:
            if not f.samples:
                raise StartupError(f"spread_samples: {path} holds {checkpoint.name}, which has no prior to sample")
            if self.calibration is None:
                self.get_logger().warning(
                    f"{path} is not calibrated: its raw spread is overconfident (docs/uncertainty.md)"
                )
            self.spread_pub = self.create_publisher(
                Float64MultiArray, i.FORECAST_SPREAD.name, qos_of(i.FORECAST_SPREAD)
            )
            self.spread_marker_pub = self.create_publisher(
                MarkerArray, i.FORECAST_SPREAD_MARKERS.name, qos_of(i.FORECAST_SPREAD_MARKERS)
            )
        self.create_subscription(PoseArray, i.STATE.name, self.on_state, qos_of(i.STATE), raw=True)
        self.create_subscription(
            Float64MultiArray, i.EXECUTED_ACTION.name, self.on_executed, qos_of(i.EXECUTED_ACTION), raw=True
        )
        subscribe_latched(self, Int32, i.HELD_SEGMENT, self.on_held_segment)
        self.create_subscription(Float64MultiArray, i.ACTION.name, self.on_plan, qos_of(i.ACTION), raw=True)  # last
        self.get_logger().info(f"{checkpoint.name} from {path} ready for ropes of {f.n_segments} points")

    def on_state(self, data: bytes) -> None:
        def event(now: float) -> list[Decision]:
            state = decode_pose_array(data)
            return self.scheduler.on_state(state.positions, state.stamp, now)

        self._feed("a state on ", interfaces.STATE, event)

    def on_executed(self, data: bytes) -> None:
        event = self.scheduler.on_executed
        self._feed("", interfaces.EXECUTED_ACTION, lambda now: event(*decode_executed_action(data), now))

    def on_held_segment(self, message: Int32) -> None:
        self._feed("", interfaces.HELD_SEGMENT, lambda now: self.scheduler.on_held_segment(int(message.data)))

    def on_plan(self, data: bytes) -> None:
        event = self.scheduler.on_plan
        self._feed("a plan on ", interfaces.ACTION, lambda now: event(*decode_float64_multiarray(data), now))

    def _feed(self, what: str, topic: interfaces.Topic, event: Callable[[float], list[Decision]]) -> None:
        """Run ``event(now)`` under the lock, wake the worker, log the decisions.

        Input that fails its checks is logged as ``ignored <what><topic>: <why>``.
        """
        now = time.monotonic()
        try:
            with self._wake:
                decisions = event(now)
                self._wake.notify()
        except ValueError as error:
            self.get_logger().warning(f"ignored {what}{self.resolve_topic_name(topic.name)}: {error}")
            return
        self._log(decisions)

    def _log(self, decisions: list[Decision]) -> None:
        """Log the scheduler's decisions at their levels; superseded plans at most once a second."""
        log = self.get_logger()
        for decision in decisions:
            if isinstance(decision, Superseded):
                log.warning(decision.message, throttle_duration_sec=1.0)
            elif decision.level == "warning":
                log.warning(decision.message)
            elif decision.level == "info":
                log.info(decision.message)
            else:
                log.debug(decision.message)

    def _forecast_worker(self) -> None:
        """Run the scheduler's next job: the queued forecast, else the newest window's filtering."""
        while True:
            with self._wake:
                while not self._stopping and (work := self.scheduler.next_work()) is None:
                    self._wake.wait()
                if self._stopping:
                    return
            job, belief = work
            try:
                belief = self._filter(job) if belief is None else belief
                if isinstance(job, Forecast):
                    self._publish_forecast(job, belief)
            except Exception as error:
                if self._stopping:
                    return  # shutting down: the context may have gone first
                what = (
                    f"forecast of plan {job.identity}" if isinstance(job, Forecast) else "filtering the newest window"
                )
                self.get_logger().error(f"{what} failed: {type(error).__name__}: {error}", throttle_duration_sec=1.0)

    def _filter(self, job: Forecast | Filtering) -> object:
        """Filter the job's window into a belief (worker thread); hand it to the scheduler, return it."""
        belief = None
        try:
            belief = self.forecaster.observe(job.window.states[None], job.window.actions[None])
        finally:  # a failed one is handed over as None: filtered again only for a plan
            with self._wake:
                self.scheduler.filtered(job.revision, belief)
        return belief

    def _publish_forecast(self, job: Forecast, belief: object) -> None:
        """Roll the job's rows ``(H, 3)`` out from ``belief`` and publish."""
        points, frames = self.forecaster.forecast_poses(belief, job.rows[None])
        points = points[0].numpy().astype(np.float64)
        orientations = frames[0].numpy()[..., [1, 2, 3, 0]].astype(np.float64)  # -> ROS (x, y, z, w)
        stamp = job.window.stamp
        self.plan_pub.publish(encode_plan_record(job.rows, job.identity, stamp))
        self.forecast_pub.publish(encode_forecast(points, orientations, stamp, self.frame_id))
        latency_ms = 1e3 * (time.monotonic() - job.arrived)
        if self.marker_pub.get_subscription_count() > 0:
            self.marker_pub.publish(encode_forecast_markers(points, stamp, self.frame_id))
        if self.spread_samples:
            radius = forecast_radius_m(self.forecaster, belief, job.rows, self.spread_samples, self.calibration)
            self.spread_pub.publish(encode_spread(radius, job.identity, stamp))
            if self.spread_marker_pub.get_subscription_count() > 0:
                bands = spread_bands(points, radius)
                self.spread_marker_pub.publish(encode_band_markers(bands, len(points), stamp, self.frame_id))
        self.get_logger().debug(
            f"forecast of plan {job.identity} ({len(job.rows)} steps) published {latency_ms:.1f} ms "
            "after the plan arrived"
        )

    def close(self) -> None:
        with self._wake:
            self._stopping = True
            self._wake.notify()
        self._worker.join(timeout=5.0)
        with self._wake:
            decisions = self.scheduler.close()
        self._log(decisions)


def main() -> None:
    raise SystemExit(run(PredictorNode, "rope_predictor"))


if __name__ == "__main__":
    main()
