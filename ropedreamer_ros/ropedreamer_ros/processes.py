"""Starting the installed nodes as their own processes (for the bench and demo executables)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path


def start_installed_node(executable: str, params: dict, log: Path) -> subprocess.Popen:
    """Run ``lib/ropedreamer_ros/<executable>`` (beside the running script).

    ``params`` become ``-p name:=value`` ROS arguments; stdout and stderr go into ``log``.
    """
    path = Path(sys.argv[0]).resolve().parent / executable
    args = [str(path), "--ros-args"] + [a for k, v in params.items() for a in ("-p", f"{k}:={v}")]
    return subprocess.Popen(
        args, stdout=open(log, "w"), stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1")
    )


def wait_for_log(process: subprocess.Popen, log: Path, text: str, timeout_s: float) -> None:
    """Return once ``text`` is in ``log``; ``RuntimeError`` if the node exits or times out first."""
    deadline = time.monotonic() + timeout_s
    while text not in log.read_text():
        if process.poll() is not None:
            raise RuntimeError(
                f"{log.stem} exited with status {process.returncode}: {log.read_text().strip().splitlines()[-1:]}"
            )
        if time.monotonic() > deadline:
            raise RuntimeError(f"{log.stem} did not log {text!r} within {timeout_s:.0f} s (see {log})")
        time.sleep(0.1)
