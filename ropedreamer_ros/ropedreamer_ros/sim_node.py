"""``ros2 run ropedreamer_ros sim``: the MuJoCo rope, driven by action plans.

Topics (relative names, :mod:`ropedreamer_core.interfaces`): subscribes ``rope/action``
(std_msgs/Float64MultiArray, rows ``[segment, dx_m, dy_m]``); publishes ``rope/state``
(geometry_msgs/PoseArray, frame ``frame_id``: one pose per rope point, the capsule's
orientation; stamped when the state was reached, republished byte-identical) at
``state_rate_hz`` and after every executed action, ``rope/executed_action`` (Float64MultiArray
``[segment, dx, dy]`` whose layout label names the stamps of the state the action started from
and of the state it produced, see :func:`ropedreamer_core.messages.codec.encode_executed_action`)
just before that state, ``rope/state/latest`` (the same state whenever it changes, latched, for
late subscribers) and ``rope/held_segment`` (std_msgs/Int32, latched). Service
``rope/reset`` (std_srvs/Trigger): a straight rope, the held segment grasped again, published as
a ``reset`` executed action; a running plan stops after its current action, a waiting one is
dropped.

Grasp: the rope starts as the dataset's trajectories do, straight, with ``grasp_segment``
(random from ``seed`` when -1) lifted 50 mm and held. A plan that moves another segment is
refused with a warning unless ``regrasp`` is true; then the held segment is put down and the new
one lifted before the action (a motion the shipped models never saw in training), and
``rope/held_segment`` says so. When the physics becomes unstable the rope is reset the same way
and the executed action is marked ``reset``.

Plans run on a worker thread as :mod:`ropedreamer_core.runtime.plan_executor` decides
(``plan_policy`` ``preempt``: the newest plan wins, or ``queue``); what it does is logged. Every
executed action names its plan and row (``... plan <id> step <k>``, :func:`plans.plan_id`).
"""

from __future__ import annotations

import threading

import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, Int32
from std_srvs.srv import Trigger

from ropedreamer_core import interfaces
from ropedreamer_core.messages.codec import Stamp, decode_float64_multiarray, encode_executed_action, encode_pose_array
from ropedreamer_core.node_settings import SimSettings
from ropedreamer_core.plans import parse_action_plan, plan_id
from ropedreamer_core.runtime.plan_executor import PlanExecutor, Refused, Report, Row
from ropedreamer_core.settings import ros_params
from ropedreamer_core.sim import RopeSceneConfig, RopeSimulator, SimulationUnstable
from ropedreamer_ros.parameters import declare
from ropedreamer_ros.runner import StartupError, run, stamp_of
from ropedreamer_ros.topics import qos_of

PARAMS = ros_params(SimSettings)


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__("rope_sim")
        p = declare(self, PARAMS, self._apply)
        self.regrasp, self.max_step_m, self.max_plan_actions = p["regrasp"], p["max_step_m"], p["max_plan_actions"]
        self.frame_id = p["frame_id"]
        try:
            self.plans = PlanExecutor(p["plan_policy"], p["queue_depth"])
        except ValueError as error:
            raise StartupError(f"bad parameter: {error}") from None
        try:
            self.sim = RopeSimulator(RopeSceneConfig(n_segments=p["segments"], link_length_m=p["link_length_m"]))
        except ValueError as error:
            raise StartupError(f"cannot build the rope: {error}") from None
        grasp = p["grasp_segment"]
        if grasp < 0:
            grasp = int(np.random.default_rng(p["seed"]).integers(p["segments"]))
        if grasp >= p["segments"]:
            raise StartupError(f"grasp_segment {grasp} is not a segment of a {p['segments']}-segment rope")
        self.sim.grasp(grasp)
        publisher = lambda kind, topic: self.create_publisher(kind, topic.name, qos_of(topic))  # noqa: E731
        self.state_pub = publisher(PoseArray, interfaces.STATE)
        self.latest_pub = publisher(PoseArray, interfaces.LATEST_STATE)
        self.executed_pub = publisher(Float64MultiArray, interfaces.EXECUTED_ACTION)
        self.held_pub = publisher(Int32, interfaces.HELD_SEGMENT)
        self.create_subscription(
            Float64MultiArray, interfaces.ACTION.name, self.on_plan, qos_of(interfaces.ACTION), raw=True
        )
        self._sim_lock = threading.Lock()  # the simulator: the worker's actions, resets
        self._lock = threading.Lock()  # the published state: never between an action and its state
        self._state_stamp = stamp_of(self)
        self._state_bytes = self._encode_state(self._state_stamp)
        self._timer = self.create_timer(1.0 / p["state_rate_hz"], self.publish_state)
        self._worker = threading.Thread(target=self._execute_plans, name="rope-sim", daemon=True)
        self._worker.start()
        self.publish_state()
        self.latest_pub.publish(self._state_bytes)
        self.held_pub.publish(Int32(data=int(self.sim.held_segment)))
        self.get_logger().info(
            f"rope of {p['segments']} segments ready, segment {grasp} held (rope/held_segment); "
            f"waiting for plans on {self.resolve_topic_name(interfaces.ACTION.name)}"
        )
        self.create_service(Trigger, interfaces.RESET_SERVICE, self.on_reset)  # last: readiness.READY_ENDPOINT

    def _apply(self, name: str, value: object) -> None:
        """Make an accepted runtime parameter change take effect."""
        if name == "state_rate_hz":
            self._timer.timer_period_ns = int(1e9 / value)
            self._timer.reset()
        elif name in ("regrasp", "max_step_m", "max_plan_actions"):
            setattr(self, name, value)

    def _encode_state(self, stamp: Stamp) -> bytes:
        orientations = self.sim.orientations()[:, [1, 2, 3, 0]]  # (w, x, y, z) -> ROS (x, y, z, w)
        return encode_pose_array(self.sim.points(), orientations, stamp, self.frame_id)

    def _report(self, *reports: Report) -> None:
        """Log what the plan executor did with plans (a refused plan as a warning)."""
        for report in reports:
            (self.get_logger().warning if isinstance(report, Refused) else self.get_logger().info)(report.message)

    def publish_state(self) -> None:
        with self._lock:  # never between an executed action and the state it produced
            self.state_pub.publish(self._state_bytes)

    def on_plan(self, data: bytes) -> None:
        try:
            dims, values = decode_float64_multiarray(data)
            held = None if self.regrasp else self.sim.held_segment
            plan = parse_action_plan(
                values, self.sim.scene.n_segments, self.max_step_m, dims, self.max_plan_actions, held
            )
        except ValueError as error:
            self.get_logger().warning(f"ignored a plan on {self.resolve_topic_name(interfaces.ACTION.name)}: {error}")
            return
        self._report(*self.plans.submit(plan_id(dims, plan), plan))

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._report(*self.plans.reset())  # drops the waiting plan; the running one stops after its current action
        with self._sim_lock:
            self._reset_rope(self.sim.held_segment)
            self._publish_step(np.array([self.sim.held_segment, 0.0, 0.0]), reset=True)
        response.success, response.message = True, f"rope reset, segment {self.sim.held_segment} held"
        self.get_logger().info(response.message)
        return response

    def _reset_rope(self, segment: int) -> None:
        self.sim.reset()
        self.sim.grasp(int(segment))

    def _publish_step(self, action: np.ndarray, reset: bool, plan: str | None = None, step: int | None = None) -> None:
        """Publish the executed action (row ``step`` of ``plan``) and the state it produced (sim lock held)."""
        with self._lock:
            source, stamp = self._state_stamp, stamp_of(self)
            state = self._encode_state(stamp)
            self._state_bytes, self._state_stamp = state, stamp
            self.executed_pub.publish(encode_executed_action(action, source, stamp, reset, plan, step))
            self.state_pub.publish(state)
            self.latest_pub.publish(state)

    def _execute(self, row: Row) -> None:
        """Apply ``row`` to the rope (reset when the physics fails) and publish what it did."""
        with self._sim_lock:
            held = self.sim.held_segment
            reset = False
            try:
                self.sim.apply_action(row.segment, row.dx, row.dy)
            except SimulationUnstable as error:
                self.get_logger().error(f"simulation unstable, rope reset: {error}")
                self._reset_rope(row.segment)
                reset = True
            self._publish_step(np.array([row.segment, row.dx, row.dy]), reset, row.plan, row.step)
            if self.sim.held_segment != held:
                self.held_pub.publish(Int32(data=int(self.sim.held_segment)))

    def _execute_plans(self) -> None:
        """Execute the rows the plan executor hands out until it is closed (the worker thread)."""
        try:
            while (decision := self.plans.next_row()) is not None:
                if isinstance(decision, Row):
                    self._execute(decision)
                else:
                    self._report(decision)
        except Exception as error:
            if rclpy.ok(context=self.context) and not self.plans.closed:  # else shutting down: nothing to report
                self.get_logger().fatal(f"plan execution failed: {type(error).__name__}: {error}")
                self.context.try_shutdown()  # the sim cannot go on executing plans: end the node

    def close(self) -> None:
        self.plans.close()
        self._worker.join(timeout=5.0)


def main() -> None:
    raise SystemExit(run(SimNode, "rope_sim"))


if __name__ == "__main__":
    main()
