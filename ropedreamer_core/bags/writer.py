"""Writing serialized rope messages into a rosbag2 MCAP bag through rosbags.

The bag is what ``ros2 bag record -s mcap`` writes (rosbag2 metadata version 9): readable by
``ros2 bag info``, Foxglove and rosbags' ``AnyReader``. Messages are stored exactly as received
(CDR bytes); every connection carries its type name, message definition (from the ROS 2 Jazzy
typestore) and the QoS profile it was recorded with.
"""

from __future__ import annotations

import os
from pathlib import Path

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from ropedreamer_core.interfaces import topic_types

_NEVER = QosTime(0x7FFFFFFF, 0xFFFFFFFF)  # rosbag2's "infinite" duration


def qos_profile(depth: int, reliable: bool = True, latched: bool = False) -> Qos:
    """A KEEP_LAST QoS record (transient local when ``latched``) as rosbag2 stores it."""
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=depth,
        reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        deadline=_NEVER,
        lifespan=_NEVER,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_NEVER,
        avoid_ros_namespace_conventions=False,
    )


class BagWriter:
    """An open MCAP bag; ``write`` serialized messages, then ``close`` (or use ``with``).

    ``path`` must not exist yet (rosbag2 convention: a new directory per bag).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        topics: dict[str, str] | None = None,
        qos: Qos | None = None,
        latched: frozenset[str] = frozenset(),
    ):
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"bag {self.path} exists already; choose a new output directory")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        profile = qos or qos_profile(depth=100)
        latched_profile = qos_profile(1, latched=True)
        self._connections = {
            topic: self._writer.add_connection(
                topic,
                msgtype,
                typestore=typestore,
                offered_qos_profiles=[latched_profile if topic in latched else profile],
            )
            for topic, msgtype in (topics or topic_types()).items()
        }
        self.counts = {topic: 0 for topic in self._connections}
        self._closed = False

    def write(self, topic: str, data: bytes | memoryview, timestamp_ns: int) -> None:
        """Store one serialized message received at ``timestamp_ns`` (nanoseconds)."""
        if topic not in self._connections:
            raise KeyError(f"{topic} is not a topic of this bag ({', '.join(self._connections)})")
        self._writer.write(self._connections[topic], timestamp_ns, data)
        self.counts[topic] += 1

    def close(self) -> None:
        """Finish the MCAP file and write ``metadata.yaml``; safe to call twice."""
        if not self._closed:
            self._closed = True
            self._writer.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
