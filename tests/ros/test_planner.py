"""The planner node over real processes: bad goals refused while it keeps serving, and the closed
loop with the sim and the shipped checkpoint bringing the rope to a goal three actions away."""

from __future__ import annotations

import math
import re
import time

import numpy as np
from test_nodes import Probe

from ropedreamer_core.evaluation.metrics import rmse_mm
from ropedreamer_core.messages.codec import encode_pose_array
from ropedreamer_core.sim import RopeSimulator

HELD = 35
GOAL_HEADINGS_DEG = (0.0, 60.0, 120.0)


def _goal() -> tuple[np.ndarray, np.ndarray]:
    """The sim node's start rope (reset, segment 35 grasped) and the rope three 50 mm moves make."""
    sim = RopeSimulator()
    sim.reset()
    sim.grasp(HELD)
    start = sim.points()
    for heading in GOAL_HEADINGS_DEG:
        sim.apply_action(HELD, 0.05 * math.cos(math.radians(heading)), 0.05 * math.sin(math.radians(heading)))
    return start, sim.points()


def _sim_planner_and_probe(start_node, ros_context):
    """The sim holding segment 35 and a small, quick planner, both ready; the probe; the status lines it receives."""
    from std_msgs.msg import String

    sim = start_node("sim", grasp_segment=HELD, state_rate_hz=1.0)
    planner = start_node(
        "planner", samples=64, horizon=4, iterations=2, time_budget_s=1.0, max_actions=8, goal_tolerance_m=0.01
    )
    sim.wait_ready()
    planner.wait_ready(timeout_s=120)
    probe = Probe(ros_context)
    statuses: list[str] = []
    probe.node.create_subscription(String, "/rope/plan/status", lambda m: statuses.append(m.data), 10)
    return sim, planner, probe, statuses


def test_the_planner_refuses_bad_goals_then_closes_the_loop_to_a_good_one(start_node, ros_context):
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import DurabilityPolicy, QoSProfile

    start, goal = _goal()
    start_mm = float(rmse_mm(start, goal))
    assert start_mm > 30  # a goal worth planning for
    sim, planner, probe, statuses = _sim_planner_and_probe(start_node, ros_context)
    labels: list[str] = []
    probe.node.create_subscription(
        probe.Float64MultiArray, "/rope/executed_action", lambda m: labels.append(m.layout.dim[0].label), 100
    )
    goals = probe.node.create_publisher(
        PoseArray, "/rope/goal", QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    )
    probe.wait_for_subscribers("/rope/goal", 1)
    for topic in ("/rope/executed_action", "/rope/plan/status"):  # matched before anything is sent
        probe.spin_until(lambda: probe.node.count_publishers(topic) >= 1, what=f"a publisher of {topic}")
    probe.spin_until(lambda: len(probe.states) > 0, what="a state from the sim")

    def publish(points: np.ndarray) -> None:
        goals.publish(encode_pose_array(points))
        probe.spin_until(lambda: True)

    publish(goal[:10])  # 10 of its 70 points: taken as a perceived rope, far too short
    planner.wait_for_log("the rope is 90 mm long, the model's 690 mm")
    publish(goal * [1.5, 1.5, 1.0])  # every link 15 mm long: too long for the model's rope
    planner.wait_for_log("mm long, the model's 690 mm (70 points 10 mm apart; tolerance 15%)")
    broken = goal.copy()
    broken[5, 1] = np.nan
    publish(broken)
    planner.wait_for_log("NaN")
    assert not statuses  # none of them became a goal

    publish(goal)
    probe.spin_until(lambda: any(re.match(r"goal 1 (reached|stopped|given up)", s) for s in statuses), 180, "the end")
    assert statuses[0] == "goal 1 received"
    assert any(s.startswith("planning: plan G1-0") for s in statuses)
    assert "plan G1-0 step 0" in " ".join(labels)  # the sim executed the planner's first plan
    probe.states.clear()
    probe.spin_until(lambda: len(probe.states) > 0, what="the rope after the end")
    final_mm = float(rmse_mm(probe.states[-1].positions, goal))
    assert final_mm < 0.5 * start_mm, (start_mm, final_mm, statuses)

    # publish:=whole (a runtime parameter): whole plans, the next one planned after the last row ran
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = probe.node.create_client(SetParameters, "/rope_planner/set_parameters")
    assert client.wait_for_service(timeout_sec=15)
    future = client.call_async(
        SetParameters.Request(parameters=[Parameter("publish", value="whole").to_parameter_msg()])
    )
    probe.spin_until(future.done, what="set_parameters")
    assert future.result().results[0].successful
    publish(start)  # back to the start rope
    try:
        probe.spin_until(lambda: any(re.match(r"goal 2 (reached|stopped|given up)", s) for s in statuses), 60, "goal 2")
    except AssertionError:
        raise AssertionError((statuses, planner.log()[-2500:], sim.log()[-1500:])) from None
    executed = " ".join(labels)
    assert "plan G2-0 step 1" in executed  # more than its first row ran
    rows = len(re.findall(r"plan G2-0 step \d+", executed))
    if any(s.startswith("planning: plan G2-1") for s in statuses):  # it came only after all of G2-0's rows ran
        assert f"executed plan G2-0 of {rows} actions" in sim.log() and "plan G2-0 preempted" not in sim.log()
    assert planner.stop() == 0 and sim.stop() == 0
    assert "Traceback" not in planner.log()
    probe.node.destroy_node()  # its latched goal must not reach the next test's planner


def test_a_goal_from_a_plain_publisher_is_heard_and_reached(start_node, ros_context):
    """A goal from a default-QoS publisher (a first script, ``ros2 topic pub``: volatile, which a
    transient-local subscription alone never matches) is planned for as a latched one is."""
    from geometry_msgs.msg import PoseArray

    _, goal = _goal()
    sim, planner, probe, statuses = _sim_planner_and_probe(start_node, ros_context)
    plans: list[str] = []
    probe.node.create_subscription(
        probe.Float64MultiArray, "/rope/action", lambda m: plans.append(m.layout.dim[0].label), 10
    )
    goals = probe.node.create_publisher(PoseArray, "/rope/goal", 10)  # default QoS: volatile
    probe.spin_until(lambda: goals.get_subscription_count() >= 1, what="the planner matching a plain goal publisher")
    for topic, count in (("/rope/action", 2), ("/rope/plan/status", 1)):  # the planner's (and the probe's own)
        probe.spin_until(lambda: probe.node.count_publishers(topic) >= count, what=f"the planner's {topic}")
    probe.spin_until(lambda: len(probe.states) > 0, what="a state from the sim")

    goals.publish(encode_pose_array(goal))
    probe.spin_until(lambda: any(re.match(r"goal 1 (reached|stopped|given up)", s) for s in statuses), 180, "the end")
    assert statuses[0] == "goal 1 received" and "goal 2 received" not in statuses
    assert plans and plans == [f"plan G1-{k}" for k in range(len(plans))]  # one goal, its plans in order
    probe.states.clear()
    probe.spin_until(lambda: len(probe.states) > 0, what="the rope after the end")
    final_mm = float(rmse_mm(probe.states[-1].positions, goal))
    assert final_mm < 30, (final_mm, statuses)
    assert planner.stop() == 0 and sim.stop() == 0
    probe.node.destroy_node()


def test_a_plan_nothing_comes_of_is_reported_and_planned_again(start_node, ros_context):
    """No sim executes the plan (a refused or replaced plan looks the same): after plan_timeout_s
    the planner says so and plans again, instead of waiting for ever."""
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import Int32

    start, goal = _goal()
    planner = start_node("planner", samples=64, horizon=4, iterations=2, plan_timeout_s=0.5)
    planner.wait_ready(timeout_s=120)
    probe = Probe(ros_context)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.node.create_publisher(Int32, "/rope/held_segment", latched).publish(Int32(data=HELD))
    probe.node.create_publisher(PoseArray, "/rope/goal", latched).publish(encode_pose_array(goal))
    probe.wait_for_subscribers("/rope/state", 2)  # the probe's own and the planner's
    deadline = time.monotonic() + 60
    while planner.log().count("planning: plan") < 2:  # the rope never moves: no sim runs the plans
        assert time.monotonic() < deadline, planner.log()
        probe.fake_states.publish(encode_pose_array(start))
        probe.spin_until(lambda: True)
        time.sleep(0.2)
    assert "plan G1-0: no row executed for 0.5 s: planning again" in planner.log()
    assert "planning: plan G1-1" in planner.log()  # a new id, not the lost one again
    assert planner.stop() == 0
    probe.node.destroy_node()
