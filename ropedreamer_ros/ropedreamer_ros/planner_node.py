"""``planner``: model-predictive control of the rope towards a goal shape.

Subscribes to ``rope/state``, ``rope/executed_action`` (the observed window, paired as in the
predictor), ``rope/held_segment`` and ``rope/goal`` (geometry_msgs/PoseArray, one pose per rope
point; latched, plain publishers heard too). For each goal it plans with the CEM planner of
``ropedreamer_core.planning`` over a checkpoint's fast forecasts and publishes plans on
``rope/action``, labelled ``plan G<goal>-<k>``: only the first action (``publish:=first``, the
default: the sim executes it and the planner replans from the rope that follows) or the whole
plan (``publish:=whole``: the planner replans from the rope its last row produced). A plan with
no row executed within ``plan_timeout_s`` of its publication or of its previous row (the sim
refused it, another plan replaced it, a reset dropped it) is reported, and planned again from
the newest rope, also when no message arrives (a clock tick checks it).

It stops, and says why on ``rope/plan/status`` (std_msgs/String) and in the log, when the rope's
RMSE to the goal is at most ``goal_tolerance_m`` ("reached"), when no plan is expected to bring
the rope closer ("stopped"), or after ``max_actions`` actions ("given up"). ``rope/plan/markers``
shows the goal (green) and the rope the current plan is expected to reach (orange). States and
goals are taken as ``rope_input`` says (:class:`ropedreamer_core.perception.RopeInput`: by
default an exact rope as it is, any other resampled); one it refuses (NaN, too short or long, a
single point) is logged with the reason, and the node keeps serving.

The decisions are :class:`ropedreamer_core.runtime.goal_keeper.GoalKeeper`'s; this node decodes
messages for it, runs the CEM decisions it asks for on one worker thread (the callbacks never
run the model) and publishes what it decides.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from typing import Callable

import torch
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, Int32, String
from visualization_msgs.msg import MarkerArray

from ropedreamer_core import interfaces
from ropedreamer_core.interfaces import Topic
from ropedreamer_core.messages.codec import (
    decode_executed_action,
    decode_pose_array,
    encode_action_plan,
    encode_plan_markers,
)
from ropedreamer_core.node_settings import PlannerNodeSettings
from ropedreamer_core.perception import RopeInput
from ropedreamer_core.planning.cem import CEMPlanner
from ropedreamer_core.plans import parse_action_plan
from ropedreamer_core.runtime.goal_keeper import Decision, GoalKeeper, PlanRequest, PublishPlan, Status
from ropedreamer_core.settings import build, ros_params
from ropedreamer_ros.parameters import declare
from ropedreamer_ros.runner import StartupError, load_node_checkpoint, run, stamp_of
from ropedreamer_ros.topics import qos_of, subscribe_latched

PARAMS = ros_params(PlannerNodeSettings)


TICK_S = 0.1
"""Period of the keeper's clock (how late a stalled plan may be noticed) [s]."""


class PlannerNode(Node):
    def __init__(self) -> None:
        super().__init__("rope_planner")
        p = declare(self, PARAMS, lambda name, value: setattr(self.keeper, name, value))  # the runtime ones
        self.frame_id = p["frame_id"]
        torch.set_num_threads(p["threads"])  # the worker thread inherits it
        checkpoint, _ = load_node_checkpoint(p["checkpoint"])
        try:
            config = build(PlannerNodeSettings, p).cem
        except ValueError as error:
            raise StartupError(str(error)) from None
        forecaster = checkpoint.forecaster("fast")
        self.n_points, self.link_length_m = forecaster.n_segments, forecaster.link_length_m
        self.planner = CEMPlanner(forecaster, config)  # compiles the batched fast path here
        ropes = RopeInput.from_settings(
            self.n_points, self.link_length_m, build(PlannerNodeSettings, p).ropes, p["link_tolerance"]
        )
        self.keeper = GoalKeeper(
            p["warmup"], p["goal_tolerance_m"], p["max_actions"], p["publish"], p["plan_timeout_s"], ropes
        )
        self.lock = threading.Lock()  # the keeper is fed by the executor's callbacks and by the worker
        self.closed = False
        self.requests: queue.Queue[PlanRequest | None] = queue.Queue()  # at most one: the keeper waits for it
        self.worker = threading.Thread(target=self._work, name="cem", daemon=True)
        i = interfaces
        self.action_pub = self.create_publisher(Float64MultiArray, i.ACTION.name, qos_of(i.ACTION))
        self.status_pub = self.create_publisher(String, i.PLAN_STATUS.name, qos_of(i.PLAN_STATUS))
        self.marker_pub = self.create_publisher(MarkerArray, i.PLAN_MARKERS.name, qos_of(i.PLAN_MARKERS))
        self.create_subscription(PoseArray, i.STATE.name, self.on_state, qos_of(i.STATE), raw=True)
        self.create_subscription(
            Float64MultiArray, i.EXECUTED_ACTION.name, self.on_executed, qos_of(i.EXECUTED_ACTION), raw=True
        )
        subscribe_latched(self, Int32, i.HELD_SEGMENT, lambda m: self._feed(self.keeper.on_held_segment, int(m.data)))
        self.create_timer(TICK_S, lambda: self._feed(self.keeper.tick))
        self.worker.start()
        subscribe_latched(self, PoseArray, i.GOAL, self.on_goal, raw=True)  # last: the readiness endpoint
        self.get_logger().info(f"planning with {checkpoint.name} ({forecaster.description}): waiting for a goal")

    def on_goal(self, data: bytes) -> None:
        self._feed_rope(data, interfaces.GOAL, lambda rope, _stamp, now: self.keeper.on_goal(rope, now))

    def on_state(self, data: bytes) -> None:
        self._feed_rope(data, interfaces.STATE, self.keeper.on_state)

    def _feed_rope(self, data: bytes, topic: Topic, event: Callable[..., list[Decision]]) -> None:
        """Decode PoseArray bytes and hand the rope and its stamp to ``event``.

        A rope the keeper refuses (``ValueError``) is logged with the reason.
        """
        with self.lock:
            if self.closed:
                return
            try:
                message = decode_pose_array(data)
                decisions = event(message.positions, message.stamp, time.monotonic())
            except ValueError as error:
                what = "goal" if topic is interfaces.GOAL else "state"
                self.get_logger().warning(f"ignored a {what} on {self.resolve_topic_name(topic.name)}: {error}")
                return
            self._carry_out(decisions)

    def on_executed(self, data: bytes) -> None:
        try:
            dims, executed = decode_executed_action(data)
            parse_action_plan(executed.action, self.n_points, math.inf, dims)  # NaN, segment out of range
        except ValueError as error:
            self.get_logger().warning(f"ignored an executed action: {error}")
            return
        self._feed(self.keeper.on_executed, executed)

    def _work(self) -> None:
        """Run each CEM decision the keeper asks for and hand it the outcome (the worker thread)."""
        while (request := self.requests.get()) is not None:
            try:
                if request.reset:
                    self.planner.reset()
                outcome = self.planner.plan(
                    request.states, request.actions, request.goal, request.held_segment, max_actions=request.max_actions
                )
            except Exception as error:  # ValueError: the model failed on this rope; the goal stops, the node serves
                if not isinstance(error, ValueError):
                    self.get_logger().error(f"planning failed: {error!r}")
                outcome = error
            try:
                self._feed(self.keeper.planned, outcome)
            except Exception as error:  # publishing failed (shutting down?): the keeper still got the outcome
                self.get_logger().error(f"publishing the plan failed: {error!r}")

    def _feed(self, event: Callable[..., list[Decision]], *args) -> None:
        """Hand ``event(*args, now)`` to the keeper and carry out its decisions."""
        with self.lock:
            if self.closed:
                return
            self._carry_out(event(*args, time.monotonic()))

    def _carry_out(self, decisions: list[Decision]) -> None:
        """Publish, log or queue for the worker what the keeper decided (called with the lock held)."""
        for decision in decisions:
            if isinstance(decision, PlanRequest):
                self.requests.put(decision)
            elif isinstance(decision, PublishPlan):
                self.action_pub.publish(encode_action_plan(decision.rows, f"plan {decision.plan_id}"))
                markers = encode_plan_markers(decision.goal, decision.expected, stamp_of(self), self.frame_id)
                self.marker_pub.publish(markers)
            elif isinstance(decision, Status):
                self.get_logger().info(decision.text)
                self.status_pub.publish(String(data=decision.text))
            else:  # a Note: what the history could not pair
                self.get_logger().warning(decision.text)

    def close(self) -> None:
        """Stop the worker (after the decision it runs, whose outcome is dropped)."""
        with self.lock:
            self.closed = True
        self.requests.put(None)
        self.worker.join(timeout=10.0)


def main() -> None:
    raise SystemExit(run(PlannerNode, "rope_planner"))


if __name__ == "__main__":
    main()
