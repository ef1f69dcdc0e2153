"""``ros2 run ropedreamer_ros bench``: forecast latency, recorder throughput and load, over real DDS.

Starts the installed ``predictor`` (with ``--checkpoint``; its default fast inference path) and
later the ``recorder`` as their own processes, on loopback with the current ``ROS_DOMAIN_ID``,
then from this process:

- forecast latency: publishes a rope state and ``--plans`` plans of each length in
  ``--lengths``, one at a time, and measures the time from publishing a plan to receiving its
  forecast (raw bytes, plus decoding them to arrays with the core's CDR decoder): p50/p90/p99,
  first with nothing else running, then with the recorder recording and a subscriber to the
  forecast markers (as RViz would be);
- recorder throughput: publishes 70-pose PoseArray messages on ``rope/state`` at each rate of
  ``--rates`` for 2 s (reliable QoS), then counts per rate how many reached the bag;
- load: starts the installed ``sim`` as well and publishes ``--load-hz`` plans per second of
  ``--load-actions`` actions for ``--load-seconds``, each named ``plan L<k>``; a plan is answered
  when its forecast's plan record arrives (latency p50/p90/p99 from publishing it, split where the
  sim reports the plan's first executed row: its current action and that row, then the
  predictor, which forecasts a plan the busy sim started from that row's start state), or counted
  by the predictor as superseded (a newer plan replaced it first) or as left without a forecast
  (with its reason, e.g. still waiting for the sim at the end); ``unaccounted`` are plans neither
  answered nor counted, i.e. lost without a word.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from ropedreamer_core import interfaces
from ropedreamer_ros.processes import start_installed_node
from ropedreamer_ros.readiness import wait_until_ready


def _wait_ready(node, name: str, process: subprocess.Popen, log: Path, timeout_s: float = 120.0) -> None:
    """Until the node ``name`` serves, as the ROS graph shows it (exits the bench if it does not)."""
    try:
        wait_until_ready(node, name, timeout_s, process=process)
    except RuntimeError as error:
        raise SystemExit(f"bench: node did not start: {error} (see {log})") from None


def _percentiles(latencies_ms: list[float]) -> str:
    p50, p90, p99 = np.percentile(latencies_ms, [50, 90, 99])
    return f"p50 {p50:.1f} ms, p90 {p90:.1f} ms, p99 {p99:.1f} ms over {len(latencies_ms)} plans"


def _plans(rng: np.random.Generator, count: int, length: int, segment: int) -> list[np.ndarray]:
    """``count`` random plans of ``length`` 50 mm moves of ``segment``."""
    plans = []
    for _ in range(count):
        heading = rng.uniform(0, 2 * np.pi, length)
        plans.append(np.column_stack([np.full(length, segment), 0.05 * np.cos(heading), 0.05 * np.sin(heading)]))
    return plans


def main() -> None:
    parser = argparse.ArgumentParser(prog="bench", description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", help="checkpoint for the predictor (default: the shipped one)")
    parser.add_argument("--plans", type=int, default=50, help="plans per length in the latency test")
    parser.add_argument("--lengths", type=int, nargs="+", default=[1, 10, 50], help="plan lengths [actions]")
    parser.add_argument("--rates", type=int, nargs="+", default=[1000, 2000, 4000], help="recorder test rates [msg/s]")
    parser.add_argument("--load-hz", type=float, default=20.0, help="plans per second in the load test")
    parser.add_argument("--load-actions", type=int, default=10, help="actions per plan in the load test")
    parser.add_argument("--load-seconds", type=float, default=10.0)
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    from visualization_msgs.msg import MarkerArray

    from ropedreamer_core.messages.codec import (
        decode_executed_action,
        decode_forecast,
        decode_plan_record,
        encode_action_plan,
        encode_pose_array,
    )
    from ropedreamer_core.models.checkpoint import load_checkpoint
    from ropedreamer_core.pretrained import default_checkpoint

    args.checkpoint = args.checkpoint or str(default_checkpoint())
    config = load_checkpoint(args.checkpoint).model.config
    held = config.n_segments // 2
    work = Path(tempfile.mkdtemp(prefix="ropedreamer_bench_"))
    horizon = max(max(args.lengths), args.load_actions)
    predictor = start_installed_node(
        "predictor", {"checkpoint": args.checkpoint, "horizon": horizon}, work / "predictor.log"
    )
    recorder = sim = None
    rclpy.init()
    node = rclpy.create_node("ropedreamer_bench")
    load_sent: dict[str, float] = {}
    load_answered: dict[str, float] = {}
    load_started: dict[str, float] = {}  # when the sim's first executed row of each plan arrived
    try:
        _wait_ready(node, "rope_predictor", predictor, work / "predictor.log")
        received: list[float] = []
        node.create_subscription(
            MultiDOFJointTrajectory,
            interfaces.FORECAST.name,
            lambda b: (decode_forecast(b), received.append(time.perf_counter())),
            10,
            raw=True,
        )

        def on_plan_record(data: bytes) -> None:
            identity = decode_plan_record(data)[0]
            if identity in load_sent:
                load_answered[identity] = time.perf_counter()

        node.create_subscription(Float64MultiArray, interfaces.FORECAST_PLAN.name, on_plan_record, 100, raw=True)

        def on_executed(data: bytes) -> None:
            executed = decode_executed_action(data)[1]
            if executed.step == 0 and executed.plan in load_sent:
                load_started.setdefault(executed.plan, time.perf_counter())

        node.create_subscription(Float64MultiArray, interfaces.EXECUTED_ACTION.name, on_executed, 100, raw=True)
        state_pub = node.create_publisher(
            PoseArray, interfaces.STATE.name, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        )
        plan_pub = node.create_publisher(Float64MultiArray, interfaces.ACTION.name, 100)
        rope = np.column_stack(
            [
                config.link_length_m * np.arange(config.n_segments),
                np.zeros(config.n_segments),
                np.full(config.n_segments, 0.005),
            ]
        )
        rng = np.random.default_rng(0)

        def wait_for_subscribers(count: int) -> None:
            while (
                node.count_subscribers(interfaces.ACTION.name) < count
                or node.count_subscribers(interfaces.STATE.name) < count
            ):
                rclpy.spin_once(node, timeout_sec=0.05)

        def measure_latency(extras: str) -> None:
            for length in args.lengths:
                latencies = []
                for plan in _plans(rng, args.plans + 5, length, held):
                    before = len(received)
                    sent = time.perf_counter()
                    plan_pub.publish(encode_action_plan(plan))
                    while len(received) == before:
                        rclpy.spin_once(node, timeout_sec=0.01)
                    latencies.append(1e3 * (received[-1] - sent))
                print(
                    f"forecast latency, {length}-action plans, {config.n_segments}-point rope, "
                    f"{Path(args.checkpoint).name}, {extras}: {_percentiles(latencies[5:])}",
                    flush=True,
                )

        wait_for_subscribers(1)
        while state_pub.get_subscription_count() < 1:  # matched: the reliable state below arrives
            rclpy.spin_once(node, timeout_sec=0.05)
        state_pub.publish(encode_pose_array(rope))
        measure_latency("recorder and markers off")
        recorder = start_installed_node("recorder", {"output_dir": str(work / "bag")}, work / "recorder.log")
        _wait_ready(node, "rope_recorder", recorder, work / "recorder.log")
        node.create_subscription(MarkerArray, interfaces.FORECAST_MARKERS.name, lambda b: None, 10, raw=True)
        wait_for_subscribers(2)
        time.sleep(1.0)  # the predictor sees the marker subscriber
        measure_latency("recorder and markers on")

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
        time.sleep(3.5)  # the recorder phase's window ends 3 s after its last message

        sim = start_installed_node(
            "sim", {"segments": config.n_segments, "grasp_segment": held, "state_rate_hz": 5.0}, work / "sim.log"
        )
        _wait_ready(node, "rope_sim", sim, work / "sim.log")
        while node.count_subscribers(interfaces.ACTION.name) < 3:
            rclpy.spin_once(node, timeout_sec=0.05)
        settle = time.monotonic() + 2.0  # the predictor takes the sim's rope into its history
        while time.monotonic() < settle:
            rclpy.spin_once(node, timeout_sec=0.05)
        plans = _plans(rng, int(args.load_hz * args.load_seconds), args.load_actions, held)
        start = time.perf_counter()
        for k, plan in enumerate(plans):
            while time.perf_counter() - start < k / args.load_hz:
                rclpy.spin_once(node, timeout_sec=0.002)
            message = Float64MultiArray(data=plan.ravel().tolist())
            message.layout.dim = [MultiArrayDimension(label=f"plan L{k}", size=len(plan), stride=plan.size)]
            load_sent[f"L{k}"] = time.perf_counter()
            plan_pub.publish(message)
        settle = time.monotonic() + 3.0
        while time.monotonic() < settle:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for process in (p for p in (sim, predictor, recorder) if p is not None):
            process.send_signal(signal.SIGINT)
        for process in (p for p in (sim, predictor, recorder) if p is not None):
            process.wait(30)
    log = (work / "predictor.log").read_text()
    found = re.search(r"(\d+) plans were superseded before their forecast", log)
    superseded = int(found.group(1)) if found else 0
    unanswered = {reason: int(n) for n, reason in re.findall(r"(\d+) plans got no forecast: (.+)", log)}
    latencies = [1e3 * (load_answered[k] - load_sent[k]) for k in load_answered]
    print(
        f"load: {len(load_sent)} plans of {args.load_actions} actions at {args.load_hz:g} Hz with sim, predictor "
        f"and recorder: {len(load_answered)} answered, {superseded} superseded (counted by the predictor), "
        + "".join(f"{n} without a forecast because {reason}, " for reason, n in unanswered.items())
        + f"{len(load_sent) - len(load_answered) - superseded - sum(unanswered.values())} unaccounted; answered "
        + (_percentiles(latencies) if latencies else "none")
    )
    split = [k for k in load_answered if load_started.get(k, np.inf) <= load_answered[k]]
    if split:
        print(
            "  of which until the sim reported the plan's first row (its current action, then that row): "
            + _percentiles([1e3 * (load_started[k] - load_sent[k]) for k in split])
            + "; from there to the answer (the predictor): "
            + _percentiles([1e3 * (load_answered[k] - load_started[k]) for k in split])
            + f" ({len(load_answered) - len(split)} answered before their first row was reported: not split)"
        )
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
