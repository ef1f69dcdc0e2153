"""Write ``ropedreamer_ros/config/ropedreamer.yaml`` and the parameter tables of ``docs/ros.md``
from the nodes' settings.

The file is :func:`ropedreamer_core.node_settings.ros_config_yaml` (every node's parameters at
their defaults, with their descriptions), the tables :func:`~ropedreamer_core.node_settings.ros_parameter_docs`.
Run it after changing a setting in ``ropedreamer_core/node_settings.py`` (or a default that one
takes from elsewhere); ``tests/test_settings.py`` checks that the committed files are what it writes.

    .venv/bin/python tools/write_ros_config.py
"""

from __future__ import annotations

from pathlib import Path

from ropedreamer_core.node_settings import ros_config_yaml, with_parameter_docs

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "ropedreamer_ros" / "config" / "ropedreamer.yaml"
ROS_DOCS = ROOT / "docs" / "ros.md"


def main() -> None:
    CONFIG.write_text(ros_config_yaml())
    ROS_DOCS.write_text(with_parameter_docs(ROS_DOCS.read_text()))
    print(f"wrote {CONFIG} and the parameter tables of {ROS_DOCS}")


if __name__ == "__main__":
    main()
