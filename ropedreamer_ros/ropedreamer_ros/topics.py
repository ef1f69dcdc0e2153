"""rclpy QoS profiles of the topics in :mod:`ropedreamer_core.interfaces`.

Also the subscription that hears a latched topic from latched and from plain publishers alike.
"""

from __future__ import annotations

import collections
from typing import Any, Callable

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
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


def subscribe_latched(node: Node, msg_type: Any, topic: Topic, callback: Callable[[Any], None], raw: bool = False):
    """Subscribe to the latched ``topic`` so that every publisher is heard, latched or not.

    A transient-local subscription alone never matches a volatile publisher (what a first script
    or ``ros2 topic pub`` creates): DDS calls the pair incompatible and drops every sample. So
    there are two subscriptions: a transient-local one, which gets a latched publisher's last
    sample even when it joins late, and a volatile one, which hears every publisher from now on.
    A sample that reaches both (a latched publisher's live sample) is handed to ``callback`` once:
    the two copies share their source timestamp and publication sequence number. Returns both.
    """
    seen: collections.deque = collections.deque(maxlen=32)

    def once(message: Any, info: dict) -> None:
        key = (info.get("source_timestamp"), info.get("publication_sequence_number"))
        if key in seen:
            return
        seen.append(key)
        callback(message)

    # the incompatible pair (volatile publisher, transient-local reader) is expected: no warning
    quiet = SubscriptionEventCallbacks(incompatible_qos=lambda _event: None)
    plain = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=topic.depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
    return (
        node.create_subscription(msg_type, topic.name, once, qos_of(topic), raw=raw, event_callbacks=quiet),
        node.create_subscription(msg_type, topic.name, once, plain, raw=raw),
    )
