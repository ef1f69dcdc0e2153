"""The README's ROS quick start works as written: sim and predictor from the installed entry
points, examples/plan_and_forecast.py gets a forecast of its plan. Run in the test's own DDS
domain (the block's ``ROS_DOMAIN_ID=42`` replaced), every process it starts ended."""

from __future__ import annotations

import os
import re
import signal
import subprocess
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def test_the_ros_quick_start_gets_a_forecast_whose_held_point_follows_the_plan(quick_start, tmp_path):
    block = quick_start("ROS")
    assert block.count("ROS_DOMAIN_ID=42") == 1
    block = block.replace("ROS_DOMAIN_ID=42", f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}")
    log = tmp_path / "quick_start.log"
    with open(log, "w") as out:  # a file, not a pipe: a node left running would hold a pipe open
        shell = subprocess.Popen(
            ["bash", "-c", block], cwd=REPO, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
    try:
        shell.wait(timeout=240)
    finally:  # the block ends its nodes itself; this ends whatever is left of its process group
        try:
            os.killpg(shell.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        shell.wait()
    output = log.read_text()
    assert shell.returncode == 0, output[-3000:]
    assert "forecast: 10 steps x 70 points" in output, output[-3000:]
    moved = re.findall(r"plan: 10 moves of 50 mm on the held segment \d+, \[([^\]]*)\] mm in all", output)[-1]
    held = re.search(r"held point: \[([^\]]*)\] mm at the start, \[([^\]]*)\] mm after the plan", output)
    start, end = (np.array(group.split(), dtype=float) for group in held.groups())
    # RopeDreamer-Res puts the held point exactly where the plan moves it
    np.testing.assert_allclose(end - start, [*np.array(moved.split(), dtype=float), 0.0], atol=0.2)
