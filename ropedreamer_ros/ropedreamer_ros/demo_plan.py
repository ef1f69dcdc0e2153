"""``ros2 run ropedreamer_ros demo_plan`` (what ``make demo-plan`` runs): the planner closing the loop.

Computes a goal the way ``plan-eval`` does (the sim's start rope moved by ``--k`` random actions
of the data's distribution, simulated in this process), starts the installed sim, planner and
recorder on localhost, publishes the goal on ``rope/goal`` and waits until the planner reports
the goal reached, stopped or given up. Then it stops the nodes, reads the recorded bag and writes
to ``--out``: the bag, ``plan_demo.png`` (start, goal and final rope; RMSE to the goal after each
executed action) and ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ropedreamer_core import interfaces
from ropedreamer_ros.demo import DemoError, check_stopped, demo_main, spin_until, start_node, wait_ready
from ropedreamer_ros.processes import stop_nodes


def make_goal(k: int, seed: int, n_segments: int) -> tuple[int, np.ndarray, np.ndarray]:
    """Held segment, the sim node's start rope and the rope ``k`` random actions make from it."""
    from ropedreamer_core.sim import RopeSimulator
    from ropedreamer_core.sim.protocol import sample_trajectory_plan

    plan = sample_trajectory_plan(np.random.default_rng(seed), n_segments, k)
    sim = RopeSimulator()
    sim.reset()
    sim.grasp(plan.grasp_segment)
    start = sim.points()
    for segment, dx, dy in plan.actions:
        sim.apply_action(int(segment), float(dx), float(dy))
    return plan.grasp_segment, start, sim.points()


def run_demo(checkpoint: str, out: Path, k: int, seed: int) -> dict:
    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import String

    from ropedreamer_core.bags.reader import read_rope_bag
    from ropedreamer_core.evaluation.metrics import rmse_mm
    from ropedreamer_core.messages.codec import encode_pose_array
    from ropedreamer_core.plots import _pyplot

    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    if bag.exists():
        raise DemoError(f"{bag} exists already; remove it or choose another --out")
    held, start, goal = make_goal(k, seed, 70)
    distance = float(rmse_mm(start, goal))
    print(f"[1/4] goal: {k} random actions on segment {held}, {distance:.0f} mm RMSE from the start", flush=True)
    nodes = {
        "recorder": start_node("recorder", {"output_dir": str(bag)}, out),
        "sim": start_node("sim", {"grasp_segment": held, "state_rate_hz": 2.0}, out),
        "planner": start_node("planner", {"checkpoint": checkpoint, "max_actions": 2 * k}, out),
    }
    rclpy.init()
    probe = rclpy.create_node("ropedreamer_demo_plan")
    statuses: list[str] = []
    probe.create_subscription(String, interfaces.PLAN_STATUS.name, lambda m: statuses.append(m.data), 10)
    goals = probe.create_publisher(
        PoseArray, interfaces.GOAL.name, QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    )
    begin = time.perf_counter()

    try:
        for name in ("recorder", "sim", "planner"):
            wait_ready(probe, f"rope_{name}", nodes[name], timeout_s=180.0)
        spin_until(probe, lambda: probe.count_subscribers(interfaces.GOAL.name) >= 2, "the planner and recorder")
        print("[2/4] goal published; the planner replans after every action ...", flush=True)
        goals.publish(encode_pose_array(goal))
        done = ("reached", "stopped", "given up")
        spin_until(probe, lambda: any(word in s for s in statuses for word in done), "the planner to finish", 300.0)
        time.sleep(1.5)  # the last states reach the recorder
    finally:
        probe.destroy_node()
        rclpy.try_shutdown()
        print("[3/4] stopping the nodes ...", flush=True)
        stopped = stop_nodes(nodes)
    check_stopped(stopped)
    print("[4/4] reading the bag, figure ...", flush=True)
    recording = read_rope_bag(bag)
    ropes = [positions for _, _, positions in recording.states]
    errors = [float(rmse_mm(rope, goal)) for rope in ropes]
    executed = sum(1 for _, action in recording.executed if action.plan and action.plan.startswith("G"))
    plt = _pyplot()
    fig, (ax, curve) = plt.subplots(1, 2, figsize=(11, 4.6))
    for rope, style, label in ((start, "-", "start"), (goal, "-", "goal"), (ropes[-1], "-", "final")):
        mm = 1e3 * rope
        ax.plot(mm[:, 0], mm[:, 1], style, lw={"start": 3, "goal": 2.5, "final": 1.8}[label], label=label)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    curve.plot(errors, "o-", ms=3)
    curve.set_xlabel("recorded state")
    curve.set_ylabel("RMSE to the goal [mm]")
    curve.grid(alpha=0.3)
    fig.suptitle(f"planner: {statuses[-1]}", fontsize=9)
    fig.savefig(out / "plan_demo.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    summary = {
        "checkpoint": checkpoint,
        "bag": str(bag),
        "goal_actions": k,
        "start_rmse_mm": round(float(rmse_mm(start, goal)), 1),
        "final_rmse_mm": round(errors[-1], 1),
        "planner_actions_executed": executed,
        "status": statuses[-1],
        "wall_s": round(time.perf_counter() - begin, 1),
        "figure": str(out / "plan_demo.png"),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(prog="demo_plan", description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", help="checkpoint for the planner (default: the shipped one)")
    parser.add_argument("--out", default="demo_plan_out", help="output directory (default demo_plan_out)")
    parser.add_argument("--k", type=int, default=10, help="random actions between the start and the goal")
    parser.add_argument("--seed", type=int, default=1, help="seed of the held segment and the goal's actions")
    demo_main(parser, lambda checkpoint, args: run_demo(checkpoint, Path(args.out), args.k, args.seed))


if __name__ == "__main__":
    main()
