"""Ask the running predictor for a forecast, as a robot program would: wait for the rope and the
held segment, publish a plan of ``--actions`` moves of 50 mm on that segment on ``rope/action``,
and print the forecast that comes back on ``rope/forecast`` (decoded with
:func:`ropedreamer_core.messages.codec.decode_forecast`) beside the rope it starts from.

A predictor that has not heard a rope state yet (just started, still discovering the sim) answers
no plan; after 5 s without a forecast the example plans again, from the rope as it is then.
Start the sim and the predictor first (README, "Quick start: ROS"); exit status 1 when no
forecast arrives within ``--timeout-s``.

    .venv/bin/python examples/plan_and_forecast.py [--actions 10]
"""

from __future__ import annotations

import argparse
import collections
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray
from ropedreamer_ros.topics import qos_of, subscribe_latched
from std_msgs.msg import Float64MultiArray, Int32
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ropedreamer_core import interfaces
from ropedreamer_core.messages.codec import decode_forecast, decode_pose_array


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--actions", type=int, default=10, help="moves in the plan (default 10)")
    parser.add_argument("--timeout-s", type=float, default=60.0, help="give up after this long (default 60)")
    args = parser.parse_args()

    rclpy.init()
    node = rclpy.create_node("plan_and_forecast")
    heard: dict = {}
    ropes: collections.OrderedDict = collections.OrderedDict()  # header stamp -> rope (L, 3) [m], the newest last

    def on_state(data: bytes) -> None:
        state = decode_pose_array(data)
        ropes[state.stamp] = state.positions
        while len(ropes) > 100:
            ropes.popitem(last=False)

    subscribe_latched(node, Int32, interfaces.HELD_SEGMENT, lambda msg: heard.update(held=msg.data))
    node.create_subscription(PoseArray, interfaces.STATE.name, on_state, qos_of(interfaces.STATE), raw=True)
    node.create_subscription(
        MultiDOFJointTrajectory, interfaces.FORECAST.name, lambda b: heard.update(forecast=decode_forecast(b)),
        qos_of(interfaces.FORECAST), raw=True,
    )  # fmt: skip
    plans = node.create_publisher(Float64MultiArray, interfaces.ACTION.name, qos_of(interfaces.ACTION))

    deadline = time.monotonic() + args.timeout_s

    def spin_until(ready, seconds: float) -> bool:
        until = min(deadline, time.monotonic() + seconds)
        while not ready() and time.monotonic() < until:
            rclpy.spin_once(node, timeout_sec=0.1)
        return ready()

    # the rope, the held segment, and both the sim and the predictor listening for plans
    if not spin_until(lambda: "held" in heard and ropes and plans.get_subscription_count() >= 2, args.timeout_s):
        print(f"no rope within {args.timeout_s:g} s: are the sim and the predictor running?", file=sys.stderr)
        return 1
    for attempt in range(1000):
        heading = np.linspace(0.0, np.pi, args.actions) + 0.1 * attempt  # another plan each attempt
        plan = np.column_stack([np.full(args.actions, heard["held"]), 0.05 * np.cos(heading), 0.05 * np.sin(heading)])
        heard.pop("forecast", None)
        plans.publish(Float64MultiArray(data=plan.ravel().tolist()))  # rows [segment, dx, dy] [m]
        moved_mm = np.round(1e3 * plan[:, 1:].sum(0), 1)
        print(f"plan: {args.actions} moves of 50 mm on the held segment {heard['held']}, {moved_mm} mm in all")
        if spin_until(lambda: "forecast" in heard, 5.0):
            break
        if time.monotonic() >= deadline:
            print(f"no forecast within {args.timeout_s:g} s: is the predictor running?", file=sys.stderr)
            return 1
        print("no forecast within 5 s (has the predictor heard a rope yet?): planning again")
    forecast = heard["forecast"]
    start = ropes.get(forecast.stamp)  # the rope the forecast starts from, by its stamp
    print(f"forecast: {forecast.positions.shape[0]} steps x {forecast.positions.shape[1]} points")
    if start is not None:
        held_start, held_end = start[heard["held"]], forecast.positions[-1, heard["held"]]
        print(f"held point: {np.round(1e3 * held_start, 1)} mm at the start, ", end="")
        print(f"{np.round(1e3 * held_end, 1)} mm after the plan")
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
