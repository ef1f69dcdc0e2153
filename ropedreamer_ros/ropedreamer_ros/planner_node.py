"""``planner``: model-predictive control of the rope towards a goal shape.

Subscribes to ``rope/state``, ``rope/executed_action`` (the observed window, paired as in the
predictor), ``rope/held_segment`` and ``rope/goal`` (geometry_msgs/PoseArray, one pose per rope
point, latched). For each goal it plans with the CEM planner of ``ropedreamer_core.planning``
over a checkpoint's fast forecasts and publishes plans on ``rope/action``, labelled
``plan G<goal>-<k>``: only the first action (``publish:=first``, the default: the sim executes
it and the planner replans from the rope that follows) or the whole plan (``publish:=whole``: the
planner replans from the rope its last row produced). It plans from the state the sim reports
as the result of its plan's last executed row. A plan that stalls, with no row executed within
``plan_timeout_s`` of its publication or of its previous row (the sim refused it, another plan
replaced it, a reset dropped it), is reported, and the planner plans again from the newest rope.

It stops, and says why on ``rope/plan/status`` (std_msgs/String) and in the log, when the rope's
RMSE to the goal is at most ``goal_tolerance_m`` ("reached"), when no plan is expected to bring
the rope closer ("stopped"), or after ``max_actions`` actions ("given up"). ``rope/plan/markers``
shows the goal (green) and the rope the current plan is expected to reach (orange). A goal with
the wrong number of points, NaN or links of the wrong length is refused with a warning; the node
keeps serving.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, Int32, String
from visualization_msgs.msg import MarkerArray

from ropedreamer_core import interfaces
from ropedreamer_core.evaluation.metrics import rmse_mm
from ropedreamer_core.history import ObservationHistory
from ropedreamer_core.messages.codec import (
    decode_executed_action,
    decode_pose_array,
    encode_action_plan,
    encode_plan_markers,
)
from ropedreamer_core.planning.cem import CEMPlanner, PlannerConfig
from ropedreamer_core.plans import check_rope_state
from ropedreamer_ros.parameters import Param, declare
from ropedreamer_ros.runner import StartupError, load_node_checkpoint, run, stamp_of
from ropedreamer_ros.topics import qos_of

PARAMS = (
    Param("checkpoint", "", "a best.pt from `ropedreamer train`; empty: the shipped checkpoint"),
    Param("samples", 256, "CEM samples per round", low=2, high=65_536),
    Param("horizon", 10, "planned actions", low=1, high=1000),
    Param("iterations", 3, "CEM rounds at most", low=1, high=100),
    Param("time_budget_s", 0.2, "wall time per replanning step [s]", low=0.001, high=60.0),
    Param("goal_tolerance_m", 0.02, "RMSE to the goal that counts as reached [m]", low=0.0, runtime=True),
    Param("max_actions", 100, "actions per goal before giving up", low=1, high=1_000_000, runtime=True),
    Param("publish", "first", "what to publish per decision", choices=("first", "whole"), runtime=True),
    Param("plan_timeout_s", 5.0, "replan when no row of the plan executed for this long [s]", low=0.1, runtime=True),
    Param("warmup", 5, "observed steps filtered into the model's state", low=1, high=1000),
    Param("link_tolerance", 0.1, "relative link-length error accepted in states and goals", low=0.0, high=1.0),
    Param("threads", 2, "inference threads", low=1, high=256),
    Param("seed", 0, "sampling seed", low=0),
    Param("frame_id", "world", "frame of the plan markers"),
)


class PlannerNode(Node):
    def __init__(self) -> None:
        super().__init__("rope_planner")
        p = declare(self, PARAMS, lambda name, value: setattr(self, name, value))
        self.goal_tolerance_m, self.max_actions, self.publish = p["goal_tolerance_m"], p["max_actions"], p["publish"]
        self.plan_timeout_s = p["plan_timeout_s"]
        self.link_tolerance, self.frame_id = p["link_tolerance"], p["frame_id"]
        torch.set_num_threads(p["threads"])
        checkpoint, _ = load_node_checkpoint(p["checkpoint"])
        try:
            config = PlannerConfig(
                samples=p["samples"],
                horizon=p["horizon"],
                iterations=p["iterations"],
                time_budget_s=p["time_budget_s"],
                seed=p["seed"],
            )
        except ValueError as error:
            raise StartupError(str(error)) from None
        forecaster = checkpoint.forecaster("fast")
        self.n_points, self.link_length_m = forecaster.n_segments, forecaster.link_length_m
        self.planner = CEMPlanner(forecaster, config)  # compiles the batched fast path here
        self.history = ObservationHistory(p["warmup"])
        self.held_segment: int | None = None
        self.goal: np.ndarray | None = None
        self.goals = 0  # goals received (plan ids G<goal>-<k>)
        self.used = 0  # actions of the current goal's plans the sim executed
        self.sent = 0  # plans published for the current goal (plan ids G<goal>-<sent>)
        # what the next decision waits for: (plan id, its last row, when it was published or its
        # newest row executed, the stamp of the state its last row produced once it executed); None: nothing
        self.awaiting: tuple[str, int, float, object] | None = None
        i = interfaces
        self.action_pub = self.create_publisher(Float64MultiArray, i.ACTION.name, qos_of(i.ACTION))
        self.status_pub = self.create_publisher(String, i.PLAN_STATUS.name, qos_of(i.PLAN_STATUS))
        self.marker_pub = self.create_publisher(MarkerArray, i.PLAN_MARKERS.name, qos_of(i.PLAN_MARKERS))
        self.create_subscription(PoseArray, i.STATE.name, self.on_state, qos_of(i.STATE), raw=True)
        self.create_subscription(
            Float64MultiArray, i.EXECUTED_ACTION.name, self.on_executed, qos_of(i.EXECUTED_ACTION), raw=True
        )
        self.create_subscription(Int32, i.HELD_SEGMENT.name, self.on_held_segment, qos_of(i.HELD_SEGMENT))
        self.create_subscription(PoseArray, i.GOAL.name, self.on_goal, qos_of(i.GOAL), raw=True)
        self.get_logger().info(f"planning with {checkpoint.name} ({forecaster.description}): waiting for a goal")

    def _status(self, text: str) -> None:
        self.get_logger().info(text)
        self.status_pub.publish(String(data=text))

    def _rope(self, data: bytes, what: str) -> tuple[np.ndarray, object] | None:
        """Return the checked rope points ``(L, 3)`` [m] of PoseArray bytes and their stamp (None, logged, if bad)."""
        try:
            message = decode_pose_array(data)
            positions = check_rope_state(message.positions, self.n_points, self.link_length_m, self.link_tolerance)
        except ValueError as error:
            self.get_logger().warning(f"ignored a {what}: {error}")
            return None
        return positions, message.stamp

    def on_goal(self, data: bytes) -> None:
        received = self._rope(data, f"goal on {self.resolve_topic_name(interfaces.GOAL.name)}")
        if received is None:
            return
        goal = received[0]
        self.goal, self.used, self.sent, self.awaiting = goal, 0, 0, None
        self.goals += 1
        self.planner.reset()
        self._status(f"goal {self.goals} received")
        self._decide()

    def on_held_segment(self, message: Int32) -> None:
        self.held_segment = int(message.data)

    def on_executed(self, data: bytes) -> None:
        try:
            _, executed = decode_executed_action(data)
        except ValueError as error:
            self.get_logger().warning(f"ignored an executed action: {error}")
            return
        for note in self.history.add_action(executed):
            self.get_logger().warning(note)
        if self.awaiting is None:
            return
        identity, last_row, published, _ = self.awaiting
        if executed.plan == identity:
            self.used += 1
            if executed.step == last_row:  # plan from the state this row produced (any, if it names none)
                self.awaiting = None if executed.result is None else (identity, last_row, published, executed.result)
                self._arrived(self.history.window().stamp if self.history.ready else None)
            else:  # the timeout counts from its newest row
                self.awaiting = (identity, last_row, time.monotonic(), None)
        elif executed.reset:
            self._status(f"plan {identity} dropped by a reset of the rope: planning again")
            self.awaiting = None

    def on_state(self, data: bytes) -> None:
        received = self._rope(data, f"state on {self.resolve_topic_name(interfaces.STATE.name)}")
        if received is None:
            return
        rope, stamp = received
        for note in self.history.add_state(rope, stamp):
            self.get_logger().warning(note)
        self._arrived(stamp)

    def _arrived(self, stamp) -> None:
        """Decide, now that the state with ``stamp`` is the window's newest (it may be the awaited one)."""
        if self.awaiting is not None and self.awaiting[3] is not None and self.awaiting[3] == stamp:
            self.awaiting = None
        self._decide()

    def _decide(self) -> None:
        """Plan and publish the next action, unless there is nothing to do yet."""
        if self.goal is None or not self.history.ready or self.held_segment is None:
            return
        if self.awaiting is not None:
            identity, _, published, _ = self.awaiting
            if time.monotonic() - published < self.plan_timeout_s:
                return
            self._status(f"plan {identity}: no row executed for {self.plan_timeout_s:g} s: planning again")
            self.awaiting = None
        window = self.history.window()
        error_mm = float(rmse_mm(window.states[-1], self.goal))
        if error_mm <= 1e3 * self.goal_tolerance_m:
            return self._finish(f"goal {self.goals} reached: RMSE {error_mm:.1f} mm after {self.used} actions")
        if self.used >= self.max_actions:
            return self._finish(
                f"goal {self.goals} given up after {self.used} actions (max_actions), RMSE {error_mm:.1f} mm"
            )
        if self.publish == "whole":
            self.planner.reset()  # the warm start assumes one executed action since the last plan
        try:
            plan = self.planner.plan(
                window.states, window.actions, self.goal, self.held_segment, max_actions=self.max_actions - self.used
            )
        except ValueError as error:  # the model failed on this rope
            return self._finish(f"goal {self.goals} stopped: {error}")
        if plan.stop:
            return self._finish(
                f"goal {self.goals} stopped: no plan is expected to bring the rope closer (RMSE {error_mm:.1f} mm "
                f"after {self.used} actions)"
            )
        identity = f"G{self.goals}-{self.sent}"
        self.sent += 1
        rows = plan.actions[:1] if self.publish == "first" else plan.actions[: self.max_actions - self.used]
        self.awaiting = (identity, len(rows) - 1, time.monotonic(), None)
        self.action_pub.publish(encode_action_plan(rows, f"plan {identity}"))
        self.marker_pub.publish(
            encode_plan_markers(self.goal, plan.predicted[plan.best_step], stamp_of(self), self.frame_id)
        )
        self._status(
            f"planning: plan {identity}, RMSE now {error_mm:.1f} mm, expected {1e3 * plan.cost:.1f} mm mean point "
            f"distance after {plan.best_step + 1} actions ({plan.iterations} rounds, {1e3 * plan.seconds:.0f} ms)"
        )

    def _finish(self, text: str) -> None:
        self.goal = None
        self._status(text)


def main() -> None:
    raise SystemExit(run(PlannerNode, "rope_planner"))


if __name__ == "__main__":
    main()
