"""``ros2 run ropedreamer_ros predictor``: 50-step rope forecasts for every action plan.

Subscribes ``/rope/state`` and ``/rope/executed_action`` (the observed trajectory, filtered into
the model's latent state over the last ``warmup`` steps, as in the paper's protocol) and
``/rope/action`` (plans). For each plan it publishes ``/rope/forecast``
(trajectory_msgs/MultiDOFJointTrajectory: one point per planned action up to ``horizon``, one
transform per rope point, stamped with the stamp of the state the forecast starts from), written
as CDR bytes straight from the arrays, and, only while someone subscribes, RViz line strips on
``/rope/forecast/markers``. Plan-to-publish latency is logged at debug level.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from geometry_msgs.msg import Point, PoseArray
from rclpy.node import Node
from std_msgs.msg import ColorRGBA, Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from ropedreamer_core.history import ObservationHistory
from ropedreamer_core.messages.codec import (
    decode_executed_action,
    decode_float64_multiarray,
    decode_pose_array,
    encode_forecast,
)
from ropedreamer_core.models.checkpoint import CheckpointError, load_checkpoint
from ropedreamer_core.plans import check_rope_state, parse_action_plan
from ropedreamer_ros.runner import StartupError, run

QOS_DEPTH = 10
TRAJECTORY_QOS_DEPTH = 100
"""Depth of the /rope/state and /rope/executed_action subscriptions: every step of a burst of
short-rope actions must reach the history (a lost one cuts it)."""


class PredictorNode(Node):
    def __init__(self) -> None:
        super().__init__("rope_predictor")
        path = self.declare_parameter("checkpoint", "").value  # empty: the shipped checkpoint
        self.horizon = self.declare_parameter("horizon", 50).value
        warmup = self.declare_parameter("warmup", 5).value
        self.max_step_m = self.declare_parameter("max_step_m", 0.1).value
        self.link_tolerance = self.declare_parameter("link_tolerance", 0.1).value
        self.frame_id = self.declare_parameter("frame_id", "world").value
        torch.set_num_threads(
            self.declare_parameter("threads", 1).value
        )  # batch-1 inference: 1 is as fast, and leaves the sim a core
        try:
            if not path:
                from ropedreamer_core.pretrained import default_checkpoint

                path = str(default_checkpoint())  # the shipped one
            checkpoint = load_checkpoint(path)
        except (CheckpointError, FileNotFoundError) as error:
            raise StartupError(str(error)) from None
        self.forecaster = checkpoint.forecaster()
        self.n_points = self.forecaster.n_segments
        self.history = ObservationHistory(warmup)
        self._belief = None  # (history revision, belief): filtered when a state arrives, not when a plan does
        self.forecast_pub = self.create_publisher(MultiDOFJointTrajectory, "/rope/forecast", QOS_DEPTH)
        self.marker_pub = self.create_publisher(MarkerArray, "/rope/forecast/markers", QOS_DEPTH)
        self.create_subscription(PoseArray, "/rope/state", self.on_state, TRAJECTORY_QOS_DEPTH, raw=True)
        self.create_subscription(
            Float64MultiArray, "/rope/executed_action", self.on_executed, TRAJECTORY_QOS_DEPTH, raw=True
        )
        self.create_subscription(Float64MultiArray, "/rope/action", self.on_plan, QOS_DEPTH, raw=True)
        self.get_logger().info(f"{checkpoint.name} from {path} ready for ropes of {self.n_points} points")

    def on_state(self, data: bytes) -> None:
        try:
            state = decode_pose_array(data)
            positions = check_rope_state(
                state.positions, self.n_points, self.forecaster.link_length_m, self.link_tolerance
            )
        except ValueError as error:
            self.get_logger().warning(f"ignored a state on /rope/state: {error}")
            return
        if not self.history.ready:
            self.get_logger().info("first rope state received: forecasting plans from now on")
        self._log_pairing(self.history.add_state(positions, state.stamp))
        self._current_belief()

    def on_executed(self, data: bytes) -> None:
        try:
            dims, executed = decode_executed_action(data)
            parse_action_plan(executed.action, self.n_points, self.max_step_m, dims)
        except ValueError as error:
            self.get_logger().warning(f"ignored /rope/executed_action: {error}")
            return
        self._log_pairing(self.history.add_action(executed))

    def _log_pairing(self, notes: list[str]) -> None:
        """What the history could not pair, or where it restarted (a sim reset, a lost message)."""
        for note in notes:
            self.get_logger().warning(note)

    def on_plan(self, data: bytes) -> None:
        start = time.perf_counter()
        try:
            dims, values = decode_float64_multiarray(data)
            plan = parse_action_plan(values, self.n_points, self.max_step_m, dims)[: self.horizon]
        except ValueError as error:
            self.get_logger().warning(f"ignored a plan on /rope/action: {error}")
            return
        if not self.history.ready:
            self.get_logger().warning("got a plan before any rope state: no forecast")
            return
        window = self.history.window()
        points, frames = self.forecaster.forecast_poses(self._current_belief(), plan[None])
        points = points[0].numpy().astype(np.float64)
        orientations = frames[0].numpy()[..., [1, 2, 3, 0]].astype(np.float64)  # -> ROS (x, y, z, w)
        self.forecast_pub.publish(encode_forecast(points, orientations, window.stamp, self.frame_id))
        latency_ms = 1e3 * (time.perf_counter() - start)
        if self.marker_pub.get_subscription_count() > 0:
            self.marker_pub.publish(forecast_markers(points, self.frame_id, window.stamp))
        self.get_logger().debug(f"forecast of {len(plan)} steps published {latency_ms:.1f} ms after the plan arrived")

    def _current_belief(self):
        """The belief of the current window, filtered once per change of the window."""
        if self._belief is None or self._belief[0] != self.history.revision:
            window = self.history.window()
            self._belief = (self.history.revision, self.forecaster.observe(window.states[None], window.actions[None]))
        return self._belief[1]


def forecast_markers(points: np.ndarray, frame_id: str, stamp) -> MarkerArray:
    """One LINE_STRIP per forecast step ``points (H, L, 3)`` [m], red fading to blue."""
    markers = MarkerArray()
    horizon = len(points)
    for k, rope in enumerate(points):
        marker = Marker()
        marker.header.frame_id = frame_id
        marker.header.stamp.sec, marker.header.stamp.nanosec = stamp.sec, stamp.nanosec
        marker.ns, marker.id = "rope_forecast", k
        marker.type, marker.action = Marker.LINE_STRIP, Marker.ADD
        marker.pose.orientation.w = 1.0
        marker.scale.x = 0.004
        fade = k / max(1, horizon - 1)
        marker.color = ColorRGBA(r=1.0 - fade, g=0.2, b=fade, a=0.8)
        marker.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in rope]
        markers.markers.append(marker)
    return markers


def main() -> None:
    raise SystemExit(run(PredictorNode, "rope_predictor"))


if __name__ == "__main__":
    main()
