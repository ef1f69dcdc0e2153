"""Record the node set forecasting with its spread, as a robot would run it, and score the bag.

    .venv/bin/python tools/record_spread_bag.py --checkpoint CALIBRATED.pt --out DIR [--plans 8 --actions 50]

Starts the installed sim (segment 30 held), predictor (``spread_samples`` 32) and recorder on
localhost in ROS domain 77 (``make ros`` first), sends a 5-action warm-up plan and then
``--plans`` plans of ``--actions`` random 50 mm moves, each after the last has run, stops the
nodes and runs ``ropedreamer score-bag``: RMSE, topology and the share of true points inside
the recorded 90% spread per step (docs/uncertainty.md).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
INSTALL = REPO / "ros2_ws" / "install" / "ropedreamer_ros"
HELD = 30


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, help="a calibrated checkpoint (ropedreamer calibrate)")
    parser.add_argument("--out", required=True, help="directory for the bag, the node logs and the score")
    parser.add_argument("--plans", type=int, default=8)
    parser.add_argument("--actions", type=int, default=50)
    args = parser.parse_args()
    out = Path(args.out)
    if (out / "bag").exists():
        sys.exit(f"{out / 'bag'} exists already")
    out.mkdir(parents=True, exist_ok=True)
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID="77")
    os.environ["PYTHONPATH"] = str(next((INSTALL / "lib").glob("python3*/site-packages")))

    import rclpy
    from std_msgs.msg import Float64MultiArray

    def start(executable: str, **params) -> subprocess.Popen:
        command = [str(INSTALL / "lib" / "ropedreamer_ros" / executable), "--ros-args"]
        command += [a for name, value in params.items() for a in ("-p", f"{name}:={value}")]
        return subprocess.Popen(command, stdout=open(out / f"{executable}.log", "w"), stderr=subprocess.STDOUT)

    nodes = [
        start("recorder", output_dir=str(out / "bag")),
        start("sim", grasp_segment=HELD, state_rate_hz=2.0),
        start("predictor", checkpoint=args.checkpoint, spread_samples=32),
    ]
    rclpy.init()
    probe = rclpy.create_node("record_spread_bag")
    executed: list[int] = []
    probe.create_subscription(Float64MultiArray, "/rope/executed_action", lambda _: executed.append(1), 100)
    plans = probe.create_publisher(Float64MultiArray, "/rope/action", 10)

    def spin_until(ready, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not ready():
            if time.monotonic() > deadline:
                raise TimeoutError("the nodes did not answer in time: see the logs in " + str(out))
            rclpy.spin_once(probe, timeout_sec=0.05)

    rng = np.random.default_rng(0)
    try:
        spin_until(lambda: plans.get_subscription_count() >= 3, 120)  # sim, predictor, recorder
        time.sleep(3.0)  # the nodes discovering each other
        for k, length in enumerate([5] + [args.actions] * args.plans):
            heading = rng.uniform(0.0, 2 * np.pi, length)
            rows = np.column_stack([np.full(length, float(HELD)), 0.05 * np.cos(heading), 0.05 * np.sin(heading)])
            before = len(executed)
            plans.publish(Float64MultiArray(data=rows.ravel().tolist()))
            spin_until(lambda: len(executed) >= before + length, 300)
            time.sleep(1.5)  # the last state and the spread recorded
            print(f"plan {k}: {length} actions executed", flush=True)
    finally:
        for node in nodes:
            node.send_signal(signal.SIGINT)
        for node in nodes:
            try:
                node.wait(30)
            except subprocess.TimeoutExpired:
                node.kill()
        probe.destroy_node()
        rclpy.shutdown()
    score = [sys.executable, "-m", "ropedreamer_core", "score-bag", str(out / "bag"), "--out", str(out / "score")]
    return subprocess.call(score)


if __name__ == "__main__":
    sys.exit(main())
