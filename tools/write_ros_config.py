"""Write ``ropedreamer_ros/config/ropedreamer.yaml`` from the nodes' settings.

The file is :func:`ropedreamer_core.node_settings.ros_config_yaml`: every node's parameters at
their defaults, with their descriptions. Run it after changing a setting in
``ropedreamer_core/node_settings.py`` (or a default that one takes from elsewhere);
``tests/test_settings.py`` checks that the committed file is what it writes.

    .venv/bin/python tools/write_ros_config.py
"""

from __future__ import annotations

from pathlib import Path

from ropedreamer_core.node_settings import ros_config_yaml

CONFIG = Path(__file__).resolve().parents[1] / "ropedreamer_ros" / "config" / "ropedreamer.yaml"


def main() -> None:
    CONFIG.write_text(ros_config_yaml())
    print(f"wrote {CONFIG}")


if __name__ == "__main__":
    main()
