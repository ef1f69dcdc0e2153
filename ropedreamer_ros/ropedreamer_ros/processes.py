"""Starting and stopping the installed nodes as their own processes (bench, demo, perception_eval)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path


def start_installed_node(executable: str, params: dict, log: Path) -> subprocess.Popen:
    """Run ``lib/ropedreamer_ros/<executable>`` (beside the running script).

    ``params`` become ``-p name:=value`` ROS arguments; stdout and stderr go into ``log``.
    """
    path = Path(sys.argv[0]).resolve().parent / executable
    args = [str(path), "--ros-args"] + [a for k, v in params.items() for a in ("-p", f"{k}:={v}")]
    with open(log, "w") as out:  # the child keeps its own copy of the file
        return subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"))


def stop_nodes(nodes: dict[str, tuple[subprocess.Popen, Path]]) -> dict[str, int | str]:
    """SIGINT every node and wait for it (kill after 30 s); the exit statuses by name."""
    statuses = {}
    for name, (process, _) in nodes.items():
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
        try:
            statuses[name] = process.wait(30)
        except subprocess.TimeoutExpired:
            process.kill()
            statuses[name] = "killed"
    return statuses
