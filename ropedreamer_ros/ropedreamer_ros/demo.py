"""``ros2 run ropedreamer_ros demo`` (what ``make demo`` runs): the node set end to end.

Starts the installed sim, predictor and recorder on localhost, sends 5 warm-up actions and then
a plan of 50 random pick-and-place actions (the dataset's protocol: the held segment moves
50 mm with a uniform heading), waits for the forecast and the executed trajectory, stops the
nodes, scores the recorded bag (``ropedreamer score-bag``) and writes to ``--out``: the bag,
``score.json``, ``rmse_per_step.png``, ``forecast_vs_truth.png`` and ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ropedreamer_core import interfaces
from ropedreamer_ros.processes import start_installed_node, stop_nodes
from ropedreamer_ros.readiness import wait_until_ready

WARMUP, HORIZON = 5, 50


class DemoError(Exception):
    pass


def spin_until(node, condition: Callable[[], bool], what: str, timeout_s: float = 120.0) -> None:
    """Spin ``node`` until ``condition()``; :class:`DemoError` naming ``what`` after ``timeout_s``."""
    import rclpy

    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise DemoError(f"timed out waiting for {what}")
        rclpy.spin_once(node, timeout_sec=0.05)


def start_node(executable: str, params: dict, out: Path) -> tuple[subprocess.Popen, Path]:
    """Start an installed node, its log in ``out/<executable>.log``."""
    log = out / f"{executable}.log"
    return start_installed_node(executable, params, log), log


def wait_ready(probe, name: str, node: tuple[subprocess.Popen, Path], timeout_s: float = 120.0) -> None:
    """Wait until the node ``name`` serves, as the ROS graph shows it to ``probe``.

    :class:`DemoError`, naming its log, if it exits or times out.
    """
    try:
        wait_until_ready(probe, name, timeout_s, process=node[0])
    except RuntimeError as error:
        raise DemoError(f"{error} (see {node[1]})") from None


def check_stopped(statuses: dict[str, int | str]) -> None:
    """:class:`DemoError` unless every node exited 0."""
    if any(status != 0 for status in statuses.values()):
        raise DemoError(f"a node did not stop cleanly: {statuses}")


def run_demo(checkpoint: str, out: Path, seed: int) -> dict:
    import rclpy
    from geometry_msgs.msg import PoseArray
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from ropedreamer_core.bags.reader import pair_transitions, read_rope_bag
    from ropedreamer_core.bags.replay import forecast_truth, score_bag
    from ropedreamer_core.messages.codec import decode_forecast
    from ropedreamer_core.models.checkpoint import load_checkpoint
    from ropedreamer_core.plots import plot_forecast_overlay

    config = load_checkpoint(checkpoint).model.config
    rng = np.random.default_rng(seed)
    grasp = int(rng.integers(config.n_segments))
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    if bag.exists():
        raise DemoError(f"{bag} exists already; remove it or choose another --out")
    print(
        f"[1/5] starting sim ({config.n_segments} segments), predictor ({checkpoint}) and recorder on localhost, "
        f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} ...",
        flush=True,
    )
    nodes = {
        "recorder": start_node("recorder", {"output_dir": str(bag)}, out),
        "sim": start_node(
            "sim",
            {
                "segments": config.n_segments,
                "link_length_m": config.link_length_m,
                "grasp_segment": grasp,
                "state_rate_hz": 2.0,
            },
            out,
        ),
        "predictor": start_node("predictor", {"checkpoint": checkpoint, "horizon": HORIZON}, out),
    }
    rclpy.init()
    probe = rclpy.create_node("ropedreamer_demo")
    forecasts, executed = [], []
    probe.create_subscription(
        MultiDOFJointTrajectory,
        interfaces.FORECAST.name,
        lambda b: forecasts.append((time.perf_counter(), decode_forecast(b))),
        10,
        raw=True,
    )
    probe.create_subscription(
        Float64MultiArray, interfaces.EXECUTED_ACTION.name, lambda m: executed.append(list(m.data)), 100
    )
    states: list[float] = []
    probe.create_subscription(
        PoseArray, interfaces.STATE.name, lambda b: states.append(time.perf_counter()), 10, raw=True
    )
    plans = probe.create_publisher(Float64MultiArray, interfaces.ACTION.name, 10)

    def send(n: int) -> tuple[np.ndarray, float]:
        heading = rng.uniform(0.0, 2.0 * np.pi, n)
        plan = np.column_stack([np.full(n, grasp), 0.05 * np.cos(heading), 0.05 * np.sin(heading)])
        sent = time.perf_counter()
        plans.publish(Float64MultiArray(data=plan.ravel().tolist()))
        return plan, sent

    start = time.perf_counter()
    try:
        for name in ("recorder", "sim", "predictor"):
            wait_ready(probe, f"rope_{name}", nodes[name])
        spin_until(
            probe,
            lambda: probe.count_subscribers(interfaces.ACTION.name) >= 3,
            f"the nodes to subscribe to {interfaces.ACTION.name}",
        )
        settle = time.monotonic() + 2.0  # let every node discover every other (the recorder must see all publishers)
        spin_until(probe, lambda: time.monotonic() > settle, "discovery")
        # states the sim published after every node had matched: the predictor has its first one
        ready_at = time.perf_counter()
        spin_until(probe, lambda: sum(t > ready_at for t in states) >= 2, "rope states from the sim")
        print(f"[2/5] {WARMUP} warm-up actions, then a plan of {HORIZON} actions on segment {grasp} ...", flush=True)
        send(WARMUP)
        spin_until(probe, lambda: len(executed) >= WARMUP and len(forecasts) >= 1, "the warm-up actions")
        time.sleep(1.0)  # the predictor has filtered the warm-up states
        plan, sent = send(HORIZON)
        spin_until(probe, lambda: len(forecasts) >= 2, "the forecast")
        latency_ms = 1e3 * (forecasts[1][0] - sent)
        print(
            f"      forecast of {HORIZON} steps received {latency_ms:.0f} ms after the plan; executing it ...",
            flush=True,
        )
        spin_until(probe, lambda: len(executed) >= WARMUP + HORIZON, "the executed plan", timeout_s=300)
        time.sleep(1.5)  # last states reach the recorder
    finally:
        probe.destroy_node()
        rclpy.try_shutdown()
        print("[3/5] stopping the nodes ...", flush=True)
        statuses = stop_nodes(nodes)
    check_stopped(statuses)

    print("[4/5] scoring the recorded bag ...", flush=True)
    score = score_bag(bag, out)
    print("[5/5] figures ...", flush=True)
    forecast = forecasts[1][1]
    found = forecast_truth(pair_transitions(read_rope_bag(bag)), forecast.stamp)
    if found is None:
        raise DemoError("the forecast's start state is not in the recorded trajectory")
    truth = found[0][:HORIZON]
    steps = [s for s in (1, 10, 25, 50) if s <= len(truth)]
    plot_forecast_overlay(
        truth,
        {f"{Path(checkpoint).parent.name} forecast": forecast.positions[: len(truth)]},
        steps,
        out / "forecast_vs_truth.png",
        title="forecast (from the state before the plan) vs what the sim did",
    )
    rmse = score["rmse_mm_mean"]
    summary = {
        "checkpoint": checkpoint,
        "bag": str(bag),
        "forecasts_scored": score["scored"],
        "plan_actions": HORIZON,
        "rmse_mm_at_step": {str(s): round(rmse[s - 1], 1) for s in (1, 10, 50) if s <= len(rmse)},
        "topology_accuracy_at_step": {
            str(s): score["topology_accuracy"][s - 1] for s in (1, 10, 30, 50) if s <= len(rmse)
        },
        "forecast_latency_ms": round(latency_ms, 1),
        "wall_s": round(time.perf_counter() - start, 1),
        "figures": [str(out / n) for n in ("rmse_per_step.png", "topology_per_step.png", "forecast_vs_truth.png")],
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    return summary


def demo_main(parser: argparse.ArgumentParser, run: Callable[[str, argparse.Namespace], object]) -> None:
    """Run a demo's ``main()``.

    Parses ``parser`` (it has ``--checkpoint``), keeps discovery on localhost in a ROS domain of
    its own, uses the shipped checkpoint by default and turns errors into one line and exit 1.
    """
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(30 + os.getpid() % 60))
    try:
        from ropedreamer_core.pretrained import default_checkpoint

        run(args.checkpoint or str(default_checkpoint()), args)
    except (DemoError, ValueError, OSError) as error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        raise SystemExit(1) from None
    except KeyboardInterrupt:
        raise SystemExit(130) from None


def main() -> None:
    parser = argparse.ArgumentParser(prog="demo", description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", help="RopeDreamer checkpoint for the predictor (default: the shipped one)")
    parser.add_argument("--out", default="demo_out", help="output directory (default demo_out)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the held segment and the plan")
    demo_main(parser, lambda checkpoint, args: run_demo(checkpoint, Path(args.out), args.seed))


if __name__ == "__main__":
    main()
