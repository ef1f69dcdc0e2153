"""``ros2 run ropedreamer_ros bench``: forecast latency and recorder throughput, over real DDS.

Starts the installed ``predictor`` (with ``--checkpoint``) and ``recorder`` executables as their
own processes, on loopback with the current ``ROS_DOMAIN_ID``, then from this process:

- forecast latency: publishes a rope state and ``--plans`` plans of ``--horizon`` actions, one at
  a time, and measures the time from publishing a plan to receiving its forecast (raw bytes,
  plus decoding them to arrays with the core's CDR decoder): median and 90th percentile;
- recorder throughput: publishes 70-pose PoseArray messages on ``/rope/state`` at each rate of
  ``--rates`` for 2 s (reliable QoS), then counts per rate how many reached the bag.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from ropedreamer_core import interfaces
from ropedreamer_ros.processes import start_installed_node, wait_for_log


def _wait_for(log: Path, text: str, process: subprocess.Popen, timeout_s: float = 60.0) -> None:
    try:
        wait_for_log(process, log, text, timeout_s)
    except RuntimeError as error:
        raise SystemExit(f"bench: node did not start: {error}") from None


def main() -> None:
    parser = argparse.ArgumentParser(prog="bench", description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", help="checkpoint for the predictor (default: the shipped one)")
    parser.add_argument("--plans", type=int, default=100)
    parser.add_argument("--horizon", type=int, default=50)
    parser.add_argument("--rates", type=int, nargs="+", default=[1000, 2000, 4000], help="recorder test rates [msg/s]")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from ropedreamer_core.messages.codec import decode_forecast, encode_action_plan, encode_pose_array
    from ropedreamer_core.models.checkpoint import load_checkpoint
    from ropedreamer_core.pretrained import default_checkpoint

    args.checkpoint = args.checkpoint or str(default_checkpoint())
    config = load_checkpoint(args.checkpoint).model.config
    work = Path(tempfile.mkdtemp(prefix="ropedreamer_bench_"))
    predictor = start_installed_node(
        "predictor", {"checkpoint": args.checkpoint, "horizon": args.horizon}, work / "predictor.log"
    )
    recorder = start_installed_node("recorder", {"output_dir": str(work / "bag")}, work / "recorder.log")
    rclpy.init()
    node = rclpy.create_node("ropedreamer_bench")
    try:
        _wait_for(work / "predictor.log", "ready for ropes", predictor)
        _wait_for(work / "recorder.log", "recording", recorder)
        received: list[float] = []
        node.create_subscription(
            MultiDOFJointTrajectory,
            interfaces.FORECAST.name,
            lambda b: (decode_forecast(b), received.append(time.perf_counter())),
            10,
            raw=True,
        )
        state_pub = node.create_publisher(
            PoseArray, interfaces.STATE.name, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        )
        plan_pub = node.create_publisher(Float64MultiArray, interfaces.ACTION.name, 10)
        rope = np.column_stack(
            [
                config.link_length_m * np.arange(config.n_segments),
                np.zeros(config.n_segments),
                np.full(config.n_segments, 0.005),
            ]
        )
        rng = np.random.default_rng(0)
        while node.count_subscribers(interfaces.ACTION.name) < 2 or node.count_subscribers(interfaces.STATE.name) < 2:
            rclpy.spin_once(node, timeout_sec=0.05)
        while "first rope state" not in (work / "predictor.log").read_text():
            state_pub.publish(encode_pose_array(rope))
            rclpy.spin_once(node, timeout_sec=0.1)
        latencies = []
        for _ in range(args.plans + 5):
            heading = rng.uniform(0, 2 * np.pi, args.horizon)
            plan = np.column_stack(
                [np.full(args.horizon, config.n_segments // 2), 0.05 * np.cos(heading), 0.05 * np.sin(heading)]
            )
            before = len(received)
            sent = time.perf_counter()
            plan_pub.publish(encode_action_plan(plan))
            while len(received) == before:
                rclpy.spin_once(node, timeout_sec=0.01)
            latencies.append(1e3 * (received[-1] - sent))
        latencies = latencies[5:]  # warm-up
        print(
            f"forecast latency, {args.horizon}-action plan, "
            f"{config.n_segments}-point rope, {Path(args.checkpoint).name}: "
            f"median {statistics.median(latencies):.1f} ms, "
            f"p90 {np.percentile(latencies, 90):.1f} ms over {len(latencies)} plans"
        )

        data = encode_pose_array(rope)
        phases = []
        for rate in args.rates:
            time.sleep(1.0)
            begin, count = time.time_ns(), 0
            start = time.perf_counter()
            while count < 2 * rate:
                if time.perf_counter() - start >= count / rate:
                    state_pub.publish(data)
                    count += 1
            phases.append((rate, count, begin, time.time_ns()))
        time.sleep(2.0)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        predictor.send_signal(signal.SIGINT)
        recorder.send_signal(signal.SIGINT)
        predictor.wait(30)
        recorder.wait(30)
    from rosbags.highlevel import AnyReader

    with AnyReader([work / "bag"]) as reader:
        times = np.array([t for c, t, _ in reader.messages() if c.topic == interfaces.STATE.resolved()])
    for i, (rate, sent, begin, end) in enumerate(phases):
        until = phases[i + 1][2] if i + 1 < len(phases) else end + 3_000_000_000  # the 1 s pause before the next rate
        got = int(((times >= begin) & (times < until)).sum())
        print(
            f"recorder at {rate} msg/s: {got} of {sent} PoseArray messages in the bag "
            f"({sent - got} lost); bag {work / 'bag'}"
        )


if __name__ == "__main__":
    main()
