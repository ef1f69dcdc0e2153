"""``ros2 run ropedreamer_ros sim``: the MuJoCo rope, driven by action plans.

Subscribes ``/rope/action`` (std_msgs/Float64MultiArray, rows ``[segment, dx_m, dy_m]``);
publishes ``/rope/state`` (geometry_msgs/PoseArray, frame ``world``: one pose per rope point, the
capsule's orientation; stamped when the state was reached, republished byte-identical) at
``state_rate_hz`` and after every executed action, and ``/rope/executed_action``
(Float64MultiArray ``[segment, dx, dy]`` whose layout label names the stamps of the state the
action started from and of the state it produced, see
:func:`ropedreamer_core.messages.codec.encode_executed_action`) just before that state. When the
physics becomes unstable the rope is reset (straight, the action's segment grasped again) and the
executed action is marked ``reset``: its state is the reset rope, not the action's outcome.
Plans run in arrival order on a worker thread; at most ``queue_depth`` wait, more are logged and
dropped. The rope starts as the dataset's trajectories do: straight, with ``grasp_segment``
(random from ``seed`` when -1) lifted 50 mm and held.
"""

from __future__ import annotations

import queue
import threading

import numpy as np
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from ropedreamer_core.messages.codec import Stamp, decode_float64_multiarray, encode_executed_action, encode_pose_array
from ropedreamer_core.plans import parse_action_plan
from ropedreamer_core.sim import RopeSceneConfig, RopeSimulator, SimulationUnstable
from ropedreamer_ros.runner import StartupError, run, stamp_of

QOS_DEPTH = 10
TRAJECTORY_QOS_DEPTH = 100
"""Depth of /rope/state and /rope/executed_action: a short rope executes an action every few
milliseconds, and a reliable KEEP_LAST writer overwrites samples a slow reader has not taken;
100 covers a 50-action plan with the republished states in between."""


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__("rope_sim")
        segments = self.declare_parameter("segments", 70).value
        link_length_m = self.declare_parameter("link_length_m", 0.01).value
        seed = self.declare_parameter("seed", 0).value
        grasp = self.declare_parameter("grasp_segment", -1).value
        rate_hz = self.declare_parameter("state_rate_hz", 2.0).value
        self.max_step_m = self.declare_parameter("max_step_m", 0.1).value
        self.frame_id = self.declare_parameter("frame_id", "world").value
        depth = self.declare_parameter("queue_depth", 4).value
        try:
            self.sim = RopeSimulator(RopeSceneConfig(n_segments=segments, link_length_m=link_length_m))
        except ValueError as error:
            raise StartupError(f"cannot build the rope: {error}") from None
        if grasp < 0:
            grasp = int(np.random.default_rng(seed).integers(segments))
        if grasp >= segments:
            raise StartupError(f"grasp_segment {grasp} is not a segment of a {segments}-segment rope")
        self.sim.grasp(grasp)
        self.state_pub = self.create_publisher(PoseArray, "/rope/state", TRAJECTORY_QOS_DEPTH)
        self.executed_pub = self.create_publisher(Float64MultiArray, "/rope/executed_action", TRAJECTORY_QOS_DEPTH)
        self.create_subscription(Float64MultiArray, "/rope/action", self.on_plan, QOS_DEPTH, raw=True)
        self.plans: queue.Queue = queue.Queue(maxsize=depth)
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._state_stamp = stamp_of(self)
        self._state_bytes = self._encode_state(self._state_stamp)
        self.executed = 0
        self.create_timer(1.0 / rate_hz, self.publish_state)
        self._worker = threading.Thread(target=self._execute_plans, name="rope-sim", daemon=True)
        self._worker.start()
        self.publish_state()
        self.get_logger().info(
            f"rope of {segments} segments ready, segment {grasp} held; waiting for plans on /rope/action"
        )

    def _encode_state(self, stamp: Stamp) -> bytes:
        orientations = self.sim.orientations()[:, [1, 2, 3, 0]]  # (w, x, y, z) -> ROS (x, y, z, w)
        return encode_pose_array(self.sim.points(), orientations, stamp, self.frame_id)

    def publish_state(self) -> None:
        with self._lock:  # never between an executed action and the state it produced
            self.state_pub.publish(self._state_bytes)

    def on_plan(self, data: bytes) -> None:
        try:
            dims, values = decode_float64_multiarray(data)
            plan = parse_action_plan(values, self.sim.scene.n_segments, self.max_step_m, dims)
        except ValueError as error:
            self.get_logger().warning(f"ignored a plan on /rope/action: {error}")
            return
        try:
            self.plans.put_nowait(plan)
        except queue.Full:
            self.get_logger().warning(
                f"plan queue full ({self.plans.maxsize} waiting): dropped a plan of {len(plan)} actions"
            )

    def _execute_plans(self) -> None:
        while not self._stopping.is_set():
            try:
                plan = self.plans.get(timeout=0.1)
            except queue.Empty:
                continue
            for segment, dx, dy in plan:
                if self._stopping.is_set():
                    return
                reset = False
                try:
                    self.sim.apply_action(int(segment), float(dx), float(dy))
                except SimulationUnstable as error:
                    self.get_logger().error(f"simulation unstable, rope reset: {error}")
                    self.sim.reset()
                    self.sim.grasp(int(segment))
                    reset = True
                source, stamp = self._state_stamp, stamp_of(self)
                state = self._encode_state(stamp)
                executed = encode_executed_action(np.array([segment, dx, dy]), source, stamp, reset)
                with self._lock:
                    self._state_bytes, self._state_stamp = state, stamp
                    self.executed_pub.publish(executed)
                    self.state_pub.publish(state)
                self.executed += 1
            self.get_logger().info(f"executed a plan of {len(plan)} actions ({self.executed} in all)")

    def close(self) -> None:
        self._stopping.set()
        self._worker.join(timeout=5.0)


def main() -> None:
    raise SystemExit(run(SimNode, "rope_sim"))


if __name__ == "__main__":
    main()
