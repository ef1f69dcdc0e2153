"""The ``main()`` shared by the nodes: Jazzy-style init / spin / shutdown.

``rclpy.init()`` installs handlers for SIGINT and SIGTERM that shut the context down; ``spin``
then raises ``ExternalShutdownException`` (or ``KeyboardInterrupt``), the node's ``close()``
runs (the recorder closes its bag there) and the process exits 0 without a traceback. A node
that cannot start raises :class:`StartupError`: its message is logged and the exit status is 1.
"""

from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


class StartupError(Exception):
    """A node cannot run with its parameters (missing checkpoint, rope mismatch, ...)."""


def run(make_node: Callable[[], Node], name: str) -> int:
    rclpy.init(args=sys.argv)
    node = None
    status = 0
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as error:
        rclpy.logging.get_logger(name).error(str(error))
        status = 1
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return status


def load_node_checkpoint(path: str):
    """Load the checkpoint at ``path`` (empty: the shipped one); return it and its path.

    Raises :class:`StartupError` when it cannot be loaded.
    """
    from ropedreamer_core.models.checkpoint import CheckpointError, load_checkpoint

    try:
        if not path:
            from ropedreamer_core.pretrained import default_checkpoint

            path = str(default_checkpoint())
        return load_checkpoint(path), path
    except (CheckpointError, FileNotFoundError) as error:
        raise StartupError(str(error)) from None


def stamp_of(node: Node):
    """Return the node clock's current time as a :class:`ropedreamer_core.messages.codec.Stamp`."""
    from ropedreamer_core.messages.codec import Stamp

    sec, nanosec = node.get_clock().now().seconds_nanoseconds()
    return Stamp(sec, nanosec)
