"""Readiness of the node set, seen through the ROS graph (never through log text).

Each node creates one endpoint last, once everything it needs is loaded and it serves; its
presence in the graph is that node's readiness. :data:`READY_ENDPOINT` names them, and every
node's constructor ends with that endpoint (a test starts each node and checks it).
"""

from __future__ import annotations

import subprocess
import time

from rclpy.node import Node

from ropedreamer_core import interfaces

READY_ENDPOINT: dict[str, tuple[str, str]] = {
    "rope_sim": ("service", interfaces.RESET_SERVICE),
    "rope_predictor": ("subscription", interfaces.ACTION.name),
    "rope_recorder": ("subscription", interfaces.RECORDED[-1].name),
    "rope_planner": ("subscription", interfaces.GOAL.name),
}
"""Node name -> (kind, relative name) of the endpoint it creates last."""


def is_ready(observer: Node, node_name: str, namespace: str = "/") -> bool:
    """Whether ``node_name`` in ``namespace`` has created its :data:`READY_ENDPOINT`.

    As the graph of ``observer`` shows it.
    """
    kind, name = READY_ENDPOINT[node_name]
    full = f"{namespace.rstrip('/')}/{name}"
    if (node_name, namespace) not in observer.get_node_names_and_namespaces():
        return False
    if kind == "service":
        endpoints = observer.get_service_names_and_types_by_node(node_name, namespace)
    else:
        endpoints = observer.get_subscriber_names_and_types_by_node(node_name, namespace)
    return any(topic == full for topic, _ in endpoints)


def wait_until_ready(
    observer: Node,
    node_name: str,
    timeout_s: float,
    namespace: str = "/",
    process: subprocess.Popen | None = None,
) -> None:
    """Poll the graph of ``observer`` until :func:`is_ready`.

    ``RuntimeError`` when ``process`` exits first or ``timeout_s`` [s] passes.
    """
    deadline = time.monotonic() + timeout_s
    while not is_ready(observer, node_name, namespace):
        if process is not None and process.poll() is not None:
            raise RuntimeError(f"{node_name} exited with status {process.returncode} before it was ready")
        if time.monotonic() > deadline:
            raise RuntimeError(f"{node_name} was not ready within {timeout_s:.0f} s (no {READY_ENDPOINT[node_name]})")
        time.sleep(0.1)  # the graph is updated by the middleware's own threads: nothing to spin
