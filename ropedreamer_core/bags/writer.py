"""Writing serialized rope messages into a rosbag2 MCAP bag through rosbags.

The bag is what ``ros2 bag record -s mcap`` writes (rosbag2 metadata version 9): readable by
``ros2 bag info``, Foxglove and rosbags' ``AnyReader``. Messages are stored exactly as received
(CDR bytes); every connection carries its type name, message definition (from the ROS 2 Jazzy
typestore) and the QoS profile it was recorded with.

Crash safety: :meth:`BagWriter.flush` (the recorder calls it every second) writes the pending
chunk, ends the file with a data-end record and a footer without summary (MCAP readers then scan
the data section: rosbags, the ``mcap`` library and this project's reader all do), syncs it to
disk, and rewrites ``metadata.yaml`` with the current counts. The next chunk overwrites that
provisional ending and is followed by a new one (also a chunk rosbags closes by itself at
1 MiB), and :meth:`BagWriter.close` writes the full summary. A writer killed with ``kill -9``
leaves a bag that opens with everything up to its last flush or its last full chunk.
"""

from __future__ import annotations

import os
from io import StringIO
from pathlib import Path

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

from ropedreamer_core import interfaces
from ropedreamer_core.interfaces import topic_types

_NEVER = QosTime(0x7FFFFFFF, 0xFFFFFFFF)  # rosbag2's "infinite" duration
_PROVISIONAL_END = (
    b"\x0f"
    + (4).to_bytes(8, "little")
    + bytes(4)  # DataEnd: data section CRC 0 (not computed)
    + b"\x02"
    + (20).to_bytes(8, "little")
    + bytes(20)  # Footer: no summary (0, 0), CRC 0
    + b"\x89MCAP0\r\n"
)
"""What :meth:`BagWriter.flush` ends the file with until more data or the summary follow."""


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
        latched: frozenset[str] | None = None,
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
        if latched is None:  # the node set's latched topics, in the default namespace
            latched = frozenset(t.resolved() for t in interfaces.RECORDED if t.latched)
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
        self.flush()  # metadata.yaml and a readable (empty) file from the start

    def write(self, topic: str, data: bytes | memoryview, timestamp_ns: int) -> None:
        """Store one serialized message received at ``timestamp_ns`` (nanoseconds)."""
        if topic not in self._connections:
            raise KeyError(f"{topic} is not a topic of this bag ({', '.join(self._connections)})")
        storage = self._writer.storage
        chunks = len(storage.chunks)
        self._writer.write(self._connections[topic], timestamp_ns, data)
        self.counts[topic] += 1
        if len(storage.chunks) != chunks:  # rosbags closed a full (1 MiB) chunk over the provisional end
            self._end_provisionally()

    def _end_provisionally(self) -> None:
        """End the file with :data:`_PROVISIONAL_END`, to be overwritten by what comes next."""
        bio = self._writer.storage.bio
        end = bio.tell()
        bio.write(_PROVISIONAL_END)
        bio.flush()
        bio.seek(end)

    def flush(self) -> None:
        """Make everything written so far durable and readable (see the module docstring)."""
        storage = self._writer.storage
        if storage.chunk.msgs:  # a chunk with messages (the first also holds schemas, channels)
            storage.close_chunk()
        self._end_provisionally()
        os.fsync(storage.bio.fileno())
        self._write_metadata()

    def _write_metadata(self) -> None:
        """``metadata.yaml`` as rosbags' writer writes it at close, for the messages so far."""
        writer = self._writer
        count = sum(writer.counts.values())
        start = writer.min_timestamp if count else 0
        duration = max(0, writer.max_timestamp - writer.min_timestamp) if count else 0
        name = writer.storage.path.name
        info = {
            "version": writer.version,
            "storage_identifier": "mcap",
            "relative_file_paths": [name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": c.topic,
                        "type": c.msgtype,
                        "serialization_format": c.ext.serialization_format,
                        "offered_qos_profiles": dump_qos_v9(c.ext.offered_qos_profiles),
                        "type_description_hash": c.digest,
                    },
                    "message_count": writer.counts[c.id],
                }
                for c in writer.connections
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": None,
            "ros_distro": "rosbags",
        }
        text = StringIO()
        yaml = YAML(typ="safe")
        yaml.default_flow_style = False
        yaml.dump({"rosbag2_bagfile_information": info}, text)
        tmp = writer.metapath.with_suffix(".yaml.tmp")
        tmp.write_text(text.getvalue())
        os.replace(tmp, writer.metapath)

    def close(self) -> None:
        """Finish the MCAP file (with its summary) and write ``metadata.yaml``; safe to call twice."""
        if not self._closed:
            self._closed = True
            self._writer.storage.bio.truncate()  # drop the provisional end of the last flush
            self._writer.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
