"""``ros2 run ropedreamer_ros recorder``: every topic of the node set into a rosbag2 MCAP bag.

Subscribes every topic of :data:`ropedreamer_core.interfaces.RECORDED` under the node's namespace
(``/rope/...`` by default; ``-r __ns:=/r1`` records ``/r1/rope/...``) and stores the messages
as received (serialized), under their resolved names; the latched ones (``rope/held_segment``,
``rope/goal``) from latched and from plain publishers alike. Parameter ``output_dir``: the bag
directory to create (default ``rope_<date>_<time>`` in the working directory). Every
``flush_period_s`` the bag is flushed (:meth:`BagWriter.flush`): killed with ``kill -9`` it
opens, with rosbags' AnyReader and the ``mcap`` library, holding everything received up to its
last flush. On SIGINT / SIGTERM the bag is closed and readable with every message received.
"""

from __future__ import annotations

import importlib
import time

from rclpy.node import Node

from ropedreamer_core import interfaces
from ropedreamer_core.bags.writer import BagWriter, qos_profile
from ropedreamer_core.node_settings import RecorderSettings
from ropedreamer_core.settings import ros_params
from ropedreamer_ros.parameters import declare
from ropedreamer_ros.runner import StartupError, run
from ropedreamer_ros.topics import qos_of, subscribe_latched

QOS_DEPTH = 1000
PARAMS = ros_params(RecorderSettings)


def message_class(type_name: str):
    """``geometry_msgs/msg/PoseArray`` -> the rclpy message class."""
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__("rope_recorder")
        p = declare(self, PARAMS)
        output = p["output_dir"] or time.strftime("rope_%Y%m%d_%H%M%S")
        names = {topic: self.resolve_topic_name(topic.name) for topic in interfaces.RECORDED}
        try:
            self.bag = BagWriter(
                output,
                {names[topic]: topic.type_name for topic in interfaces.RECORDED},
                qos_profile(QOS_DEPTH),
                latched=frozenset(names[topic] for topic in interfaces.RECORDED if topic.latched),
            )
        except (FileExistsError, OSError) as error:
            raise StartupError(f"cannot create the bag: {error}") from None
        self.create_timer(p["flush_period_s"], self.bag.flush)
        for topic in interfaces.RECORDED:  # the last one is the recorder's readiness (ropedreamer_ros.readiness)
            kind, write = message_class(topic.type_name), self._writer_for(names[topic])
            if topic.latched:  # from latched and plain publishers alike
                subscribe_latched(self, kind, topic, write, raw=True)
            else:
                self.create_subscription(kind, topic.name, write, qos_of(topic, depth=QOS_DEPTH), raw=True)
        self.get_logger().info(f"recording {', '.join(names.values())} into {output}")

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
