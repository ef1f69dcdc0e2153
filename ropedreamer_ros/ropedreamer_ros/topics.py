"""rclpy QoS profiles of the topics in :mod:`ropedreamer_core.interfaces`."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ropedreamer_core.interfaces import Topic


def qos_of(topic: Topic, depth: int | None = None) -> QoSProfile:
    """Reliable KEEP_LAST of ``topic.depth`` (or ``depth``), transient local when latched."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth or topic.depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if topic.latched else DurabilityPolicy.VOLATILE,
    )
