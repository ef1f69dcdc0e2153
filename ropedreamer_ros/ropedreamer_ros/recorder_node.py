"""``ros2 run ropedreamer_ros recorder``: every ``/rope/*`` topic into a rosbag2 MCAP bag.

Raw (serialized) subscriptions: messages are stored as received, never deserialized. Parameter
``output_dir``: the bag directory to create (default ``rope_<date>_<time>`` in the working
directory). On SIGINT / SIGTERM the bag is closed and readable with every message received.
"""

from __future__ import annotations

import importlib
import time

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from ropedreamer_core.bags.writer import ROPE_TOPICS, BagWriter, qos_profile
from ropedreamer_ros.runner import StartupError, run

QOS_DEPTH = 1000


def message_class(type_name: str):
    """``geometry_msgs/msg/PoseArray`` -> the rclpy message class."""
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__("rope_recorder")
        output = self.declare_parameter("output_dir", "").value or time.strftime("rope_%Y%m%d_%H%M%S")
        try:
            self.bag = BagWriter(output, ROPE_TOPICS, qos_profile(QOS_DEPTH))
        except (FileExistsError, OSError) as error:
            raise StartupError(f"cannot create the bag: {error}") from None
        qos = QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        for topic, type_name in ROPE_TOPICS.items():
            self.create_subscription(message_class(type_name), topic, self._writer_for(topic), qos, raw=True)
        self.get_logger().info(f"recording {', '.join(ROPE_TOPICS)} into {output}")

    def _writer_for(self, topic: str):
        def write(data: bytes) -> None:
            self.bag.write(topic, data, time.time_ns())

        return write

    def close(self) -> None:
        self.bag.close()
        counts = ", ".join(f"{topic} {n}" for topic, n in self.bag.counts.items())
        self.get_logger().info(f"closed {self.bag.path}: {counts}")


def main() -> None:
    raise SystemExit(run(RecorderNode, "rope_recorder"))


if __name__ == "__main__":
    main()
