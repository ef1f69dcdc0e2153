"""What a ROS user relies on, over real processes: checked parameters, namespaces, the held
segment, plan limits, the reset service, staleness, clean shutdown mid-plan, DELETEALL markers."""

from __future__ import annotations

import contextlib
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_nodes import SEGMENTS, Probe, wait_until_recorded

from ropedreamer_core.messages.codec import Stamp, encode_pose_array
from ropedreamer_core.node_settings import NODE_SETTINGS, RCLPY_PARAMETERS
from ropedreamer_core.settings import ros_params


def _latched():
    from rclpy.qos import DurabilityPolicy, QoSProfile

    return QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


ROPE = np.column_stack([0.01 * np.arange(SEGMENTS), np.zeros(SEGMENTS), np.full(SEGMENTS, 0.05)])
"""A straight rope 50 mm above the table, for the tests that play the sim's part."""


def _feed_until_ready(probe, predictor) -> None:
    """Publish :data:`ROPE` until the predictor has its first state (the two have matched)."""
    deadline = time.monotonic() + 30
    while "first rope state received" not in predictor.log():
        assert time.monotonic() < deadline, predictor.log()
        probe.fake_states.publish(encode_pose_array(ROPE))
        probe.spin_until(lambda: True)
        time.sleep(0.2)


def _predictor_and_its_plan_records(start_node, checkpoint, ros_context):
    """A started predictor, the probe, and the list the forecasts' plan records arrive in (decoded)."""
    from std_msgs.msg import Float64MultiArray

    from ropedreamer_core.messages.codec import decode_plan_record

    predictor = start_node("predictor", checkpoint=str(checkpoint))
    predictor.wait_ready()
    probe = Probe(ros_context)
    answered: list = []
    probe.node.create_subscription(
        Float64MultiArray, "/rope/forecast/plan", lambda b: answered.append(decode_plan_record(b)), 10, raw=True
    )
    return predictor, probe, answered


def _executed_labels(probe) -> list[str]:
    """The layout labels of every executed action the probe will receive, in order."""
    labels: list[str] = []
    probe.node.create_subscription(
        probe.Float64MultiArray, "/rope/executed_action", lambda m: labels.append(m.layout.dim[0].label), 100
    )
    return labels


@contextlib.contextmanager
def _busy_cores(count: int):
    """``count`` processes that spin a core each while the block runs (ended by their ids after it)."""
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    try:
        yield
    finally:
        for spinner in spinners:
            spinner.kill()
            spinner.wait()


def _exit_line(node) -> str:
    assert node.process.wait(timeout=30) == 1
    log = node.log()
    assert "Traceback" not in log
    return log


@pytest.mark.parametrize(
    ("executable", "params", "message"),
    [
        ("sim", {"state_rate_hz": 0.0}, "bad parameter: state_rate_hz must be at least 0.01, got 0.0"),
        ("sim", {"queue_depth": 0}, "queue_depth must be at least 1, got 0"),
        ("sim", {"max_step_m": "far"}, "max_step_m must be float, got 'far'"),
        ("sim", {"segments": 2.5}, "bad parameter: segments must be int, got 2.5"),
        ("sim", {"use_sim_time": "true"}, "use_sim_time is not supported"),
        ("predictor", {"horizon": 0}, "horizon must be at least 1, got 0"),
        ("predictor", {"warmup": 0}, "warmup must be at least 1, got 0"),
        ("predictor", {"threads": 0}, "threads must be at least 1, got 0"),
        ("predictor", {"inference": "turbo"}, "inference must be one of fast, eager, got 'turbo'"),
    ],
)
def test_a_bad_parameter_stops_the_node_with_one_line(start_node, checkpoint, executable, params, message):
    extra = {"checkpoint": str(checkpoint)} if executable == "predictor" else {"segments": SEGMENTS}
    node = start_node(executable, **{**extra, **params})
    assert message in _exit_line(node)


def test_parameters_are_described_changed_at_runtime_or_refused(start_node, checkpoint, ros_context):
    from rcl_interfaces.srv import DescribeParameters, SetParameters
    from rclpy.parameter import Parameter
    from visualization_msgs.msg import Marker, MarkerArray

    sim = start_node("sim", segments=SEGMENTS, state_rate_hz=5, grasp_segment=3, state_rate=9)  # 5: an int
    predictor = start_node("predictor", checkpoint=str(checkpoint))
    sim.wait_ready()
    assert "unknown parameter 'state_rate' ignored (did you mean state_rate_hz?)" in sim.log()
    predictor.wait_for_log("first rope state received")
    assert "forecasts through native fp16 kernel" in predictor.log()  # the fast path by default
    probe = Probe(ros_context)

    def call(service_type, name, request):
        client = probe.node.create_client(service_type, name)
        assert client.wait_for_service(timeout_sec=15)
        future = client.call_async(request)
        probe.spin_until(future.done, what=name)
        return future.result()

    described = call(
        DescribeParameters, "/rope_predictor/describe_parameters", DescribeParameters.Request(names=["horizon"])
    )
    assert "forecast steps per plan" in described.descriptors[0].description
    assert described.descriptors[0].integer_range[0].from_value == 1

    def set_parameter(name, value):
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return call(SetParameters, "/rope_predictor/set_parameters", request).results[0]

    refused = set_parameter("horizon", 0)
    assert not refused.successful and "horizon out of range" in refused.reason
    fixed = set_parameter("warmup", 3)
    assert not fixed.successful and "warmup is fixed at start-up" in fixed.reason
    assert set_parameter("horizon", 2).successful
    markers = []
    probe.node.create_subscription(MarkerArray, "/rope/forecast/markers", markers.append, 10)
    probe.wait_for_subscribers("/rope/action", 2)
    probe.spin_until(lambda: probe.node.count_publishers("/rope/forecast/markers") >= 1, what="the markers")
    deadline = time.monotonic() + 30
    while not markers:  # until the predictor has seen the probe's marker subscription
        assert time.monotonic() < deadline, "no markers"
        probe.publish_plan([3, 0.0, 0.02] * 5)
        pause = time.monotonic() + 0.3
        probe.spin_until(lambda: time.monotonic() > pause)
    probe.publish_plan([3, 0.0, 0.02])
    probe.spin_until(lambda: probe.forecasts[-1][1].positions.shape[0] == 1, what="the 1-step forecast")
    probe.spin_until(lambda: len(markers[-1].markers) == 2, what="its markers")
    assert {f.positions.shape for _, f in probe.forecasts[:-1]} == {(2, SEGMENTS, 3)}  # the new horizon
    # each forecast's markers clear the previous ones first: no stale strips after a shorter one
    assert [[m.action for m in array.markers] for array in markers[-2:]] == [
        [Marker.DELETEALL, Marker.ADD, Marker.ADD],
        [Marker.DELETEALL, Marker.ADD],
    ]
    assert sim.stop() == 0 and predictor.stop() == 0


def test_relative_names_follow_the_namespace(start_node, checkpoint, ros_context):
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    sim = start_node("sim", ros_args=("-r", "__ns:=/r1"), segments=SEGMENTS, grasp_segment=3, state_rate_hz=5.0)
    predictor = start_node("predictor", ros_args=("-r", "__ns:=/r1"), checkpoint=str(checkpoint))
    predictor.wait_for_log("first rope state received")
    assert "waiting for plans on /r1/rope/action" in sim.log()
    probe = Probe(ros_context)  # listens on /rope/...: must hear nothing
    node = probe.node
    forecasts = []
    node.create_subscription(MultiDOFJointTrajectory, "/r1/rope/forecast", forecasts.append, 10)
    plans = node.create_publisher(Float64MultiArray, "/r1/rope/action", 10)
    probe.spin_until(lambda: node.count_subscribers("/r1/rope/action") >= 2, what="the namespaced nodes")
    plans.publish(Float64MultiArray(data=[3.0, 0.0, 0.02]))
    probe.spin_until(lambda: forecasts, what="a forecast on /r1/rope/forecast")
    assert not probe.states and not probe.forecasts
    assert sim.stop() == 0 and predictor.stop() == 0


def test_the_held_segment_is_latched_and_plans_on_other_segments_are_refused(
    start_node,
    checkpoint,
    ros_context,
):
    from std_msgs.msg import Int32

    sim = start_node("sim", segments=SEGMENTS, grasp_segment=3, state_rate_hz=5.0)
    predictor = start_node("predictor", checkpoint=str(checkpoint))
    predictor.wait_for_log("the sim holds segment 3")
    probe = Probe(ros_context)  # joins late: the latched value must still arrive
    held = []
    probe.node.create_subscription(Int32, "/rope/held_segment", lambda m: held.append(m.data), _latched())
    probe.spin_until(lambda: held, what="the latched held segment")
    assert held == [3]
    probe.wait_for_subscribers("/rope/action", 2)
    probe.publish_plan([5, 0.0, 0.02])
    message = "action 0 moves segment 5, but the gripper holds segment 3"
    sim.wait_for_log(message)
    predictor.wait_for_log(message)
    long_plan = [3, 0.0, 0.001] * 1001
    probe.publish_plan(long_plan)
    sim.wait_for_log("a plan of 1001 actions is longer than the limit of 1000")
    predictor.wait_for_log("a plan of 1001 actions is longer than the limit of 1000")
    quiet_until = time.monotonic() + 1.0
    probe.spin_until(lambda: time.monotonic() > quiet_until, what="1 s in which nothing may run")
    assert not probe.executed and not probe.forecasts
    assert sim.stop() == 0 and predictor.stop() == 0


def test_a_held_segment_from_a_plain_publisher_is_heard(start_node, checkpoint, ros_context):
    """A robot's controller publishes ``rope/held_segment`` with a default-QoS (volatile) publisher:
    the predictor's transient-local subscription alone would never match it."""
    from std_msgs.msg import Int32

    predictor = start_node("predictor", checkpoint=str(checkpoint))
    predictor.wait_ready()
    probe = Probe(ros_context)
    held = probe.node.create_publisher(Int32, "/rope/held_segment", 10)  # volatile, as `ros2 topic pub` makes it
    deadline = time.monotonic() + 30
    while "the sim holds segment 6" not in predictor.log():
        assert time.monotonic() < deadline, predictor.log()
        held.publish(Int32(data=6))
        probe.spin_until(lambda: True)
        time.sleep(0.2)
    _feed_until_ready(probe, predictor)
    probe.wait_for_subscribers("/rope/action", 1)
    probe.publish_plan([5, 0.0, 0.02])
    predictor.wait_for_log("action 0 moves segment 5, but the gripper holds segment 6")
    assert predictor.log().count("the sim holds segment 6") == 1  # the same value again changes nothing
    assert "incompatible" not in predictor.log().lower()  # no QoS warning for the expected mismatch
    assert predictor.stop() == 0


def test_regrasp_is_explicit_and_published(start_node, ros_context):
    from std_msgs.msg import Int32

    sim = start_node("sim", segments=SEGMENTS, grasp_segment=3, regrasp="true")
    sim.wait_ready()
    probe = Probe(ros_context)
    held = []
    probe.node.create_subscription(Int32, "/rope/held_segment", lambda m: held.append(m.data), _latched())
    probe.spin_until(lambda: held, what="the latched held segment")
    probe.wait_for_subscribers("/rope/action", 1)
    probe.publish_plan([6, 0.0, 0.02])
    probe.spin_until(lambda: held[-1:] == [6], what="held segment 6")
    assert held == [3, 6] and probe.executed == [[6.0, 0.0, 0.02]]
    assert sim.stop() == 0


def test_reset_service_publishes_a_reset_step_the_predictor_sees(start_node, checkpoint, ros_context):
    from std_srvs.srv import Trigger

    sim = start_node("sim", segments=SEGMENTS, grasp_segment=3, state_rate_hz=5.0)
    predictor = start_node("predictor", checkpoint=str(checkpoint))
    predictor.wait_for_log("first rope state received")
    probe = Probe(ros_context)
    labels = _executed_labels(probe)
    probe.wait_for_subscribers("/rope/action", 2)
    probe.publish_plan([3, 0.0, 0.03] * 3)
    probe.spin_until(lambda: len(labels) >= 3, what="the plan executed")
    client = probe.node.create_client(Trigger, "/rope/reset")
    assert client.wait_for_service(timeout_sec=15)
    future = client.call_async(Trigger.Request())
    probe.spin_until(future.done, what="the reset")
    assert future.result().success and "segment 3 held" in future.result().message
    probe.spin_until(lambda: len(labels) >= 4, what="the reset step")
    assert labels[-1].startswith("reset from")
    predictor.wait_for_log("history restarted")
    sec, nanosec = labels[-1].split(" to ")[1].split()[0].split(".")
    reset_stamp = Stamp(int(sec), int(nanosec))
    probe.spin_until(lambda: any(st.stamp == reset_stamp for st in probe.states), what="the reset rope")
    state = next(st for st in probe.states if st.stamp == reset_stamp).positions
    assert np.allclose(state[:, 1], 0.0, atol=1e-3)  # straight along x again
    assert sim.stop() == 0 and predictor.stop() == 0


def test_a_stale_state_gets_a_warning(start_node, checkpoint, ros_context):
    predictor = start_node("predictor", checkpoint=str(checkpoint), stale_after_s=0.5)
    predictor.wait_ready()
    probe = Probe(ros_context)
    probe.wait_for_subscribers("/rope/state", 2)  # the probe's own and the predictor's
    _feed_until_ready(probe, predictor)
    time.sleep(1.0)  # no sim: nothing new arrives
    probe.publish_plan([3, 0.0, 0.02])
    predictor.wait_for_log("is the sim still running?")
    probe.spin_until(lambda: probe.forecasts, what="the forecast, still made")
    assert predictor.stop() == 0


def test_sigint_mid_plan_ends_the_sim_cleanly(start_node, ros_context):
    sim = start_node("sim", segments=SEGMENTS, grasp_segment=3)
    sim.wait_ready()
    probe = Probe(ros_context)
    probe.wait_for_subscribers("/rope/action", 1)
    probe.publish_plan([3, 0.0, 0.02] * 400)
    probe.spin_until(lambda: len(probe.executed) >= 3, what="the plan under way")
    assert sim.stop(signal.SIGINT) == 0
    assert "Traceback" not in sim.log() and "Error" not in sim.log()


def test_the_shipped_parameter_file_names_only_declared_parameters(start_node, ros_install):
    params = ros_install / "ropedreamer_ros" / "share" / "ropedreamer_ros" / "config" / "ropedreamer.yaml"
    sim = start_node("sim", ros_args=("--params-file", str(params)))
    recorder = start_node("recorder", ros_args=("--params-file", str(params)))
    sim.wait_ready()
    recorder.wait_ready()
    assert "unknown parameter" not in sim.log() + recorder.log()
    assert sim.stop() == 0 and recorder.stop() == 0


def test_every_parameter_a_running_node_declares_is_in_the_ros_docs(start_node, checkpoint, ros_context):
    """What ``ros2 param list`` shows on each node is named in docs/ros.md (its tables are
    generated from the settings: tools/write_ros_config.py)."""
    from rcl_interfaces.srv import ListParameters

    docs = (Path(__file__).resolve().parents[2] / "docs" / "ros.md").read_text()
    nodes = {
        "rope_sim": start_node("sim", segments=SEGMENTS),
        "rope_predictor": start_node("predictor", checkpoint=str(checkpoint)),
        "rope_recorder": start_node("recorder"),
        "rope_planner": start_node("planner", checkpoint=str(checkpoint), samples=16, horizon=2),
    }
    probe = Probe(ros_context)
    for name, node in nodes.items():
        node.wait_ready()
        client = probe.node.create_client(ListParameters, f"/{name}/list_parameters")
        assert client.wait_for_service(timeout_sec=15), name
        future = client.call_async(ListParameters.Request())
        probe.spin_until(future.done, what=f"{name}'s parameters")
        declared = future.result().result.names
        assert set(declared) == {p.name for p in ros_params(NODE_SETTINGS[name])} | set(RCLPY_PARAMETERS)
        missing = [p for p in declared if f"`{p}`" not in docs]
        assert not missing, f"{name} declares {missing}, which docs/ros.md does not name"


def test_a_bag_killed_with_sigkill_opens_with_what_arrived_until_a_second_before(start_node, ros_context, tmp_path):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from ropedreamer_core.bags.reader import read_rope_bag

    bag = tmp_path / "bag"
    recorder = start_node("recorder", output_dir=str(bag), flush_period_s=0.5)
    recorder.wait_ready()
    probe = Probe(ros_context)
    probe.wait_for_subscribers("/rope/state", 2)  # the probe's own and the recorder's, matched
    sent = 0
    with _busy_cores(2):  # what broke it: a loaded machine (a full suite on a slow day)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:  # 3 s at ~50 Hz, message i stamped i s
            probe.fake_states.publish(encode_pose_array(ROPE, stamp=Stamp(sent, 0)))
            sent += 1
            probe.spin_until(lambda: True)
            time.sleep(0.02)
        time.sleep(1.2)  # more than two flush periods with nothing new
    recorder.process.send_signal(signal.SIGKILL)
    recorder.process.wait(timeout=10)
    with AnyReader([bag]) as reader:
        stored = sum(1 for c, _, _ in reader.messages() if c.topic == "/rope/state")
    with open(next(bag.glob("*.mcap")), "rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == stored
    stamps = [stamp.sec for _, stamp, _ in read_rope_bag(bag).states]
    assert len(stamps) == stored > sent // 2
    # the first few may precede discovery; after that nothing is missing, up to the last one sent
    assert stamps == list(range(stamps[0], sent))


def test_the_newest_plan_preempts_and_score_bag_scores_each_forecast_over_its_own_steps(
    start_node,
    checkpoint,
    ros_context,
    tmp_path,
):
    from ropedreamer_core.bags.replay import score_bag

    bag = tmp_path / "bag"
    recorder = start_node("recorder", output_dir=str(bag))
    sim = start_node("sim", segments=SEGMENTS, grasp_segment=3, state_rate_hz=5.0)
    # a horizon as long as the plan: however many rows run before the preemption (that depends on
    # the machine's load), the preempted plan's forecast covers them
    predictor = start_node("predictor", checkpoint=str(checkpoint), horizon=300)
    recorder.wait_ready()
    predictor.wait_for_log("first rope state received")
    probe = Probe(ros_context)
    labels = _executed_labels(probe)
    probe.wait_for_subscribers("/rope/action", 3)
    probe.spin_until(
        lambda: probe.node.count_publishers("/rope/executed_action") >= 2, what="the sim's executed actions"
    )
    wait_until_recorded(bag, "/rope/state")  # the recorder hears the sim before the plan
    for topic in ("/rope/forecast", "/rope/forecast/plan"):  # the recorder's and the probe's, in the graph
        probe.wait_for_subscribers(topic, 2 if topic == "/rope/forecast" else 1)
    time.sleep(1.0)  # the recorder and the probe must have matched every publisher
    heading = 2.4 * np.arange(300)
    long_plan = np.column_stack([np.full(300, 3.0), 0.02 * np.cos(heading), 0.02 * np.sin(heading)])
    probe.plans.publish(probe.Float64MultiArray(data=long_plan.ravel().tolist()))
    probe.spin_until(lambda: len(labels) >= 5, what="the long plan under way")
    probe.publish_plan([3, 0.0, 0.02, 3, 0.02, 0.0, 3, 0.0, -0.02])
    sim.wait_for_log("of 3 actions")
    preempted = [line for line in sim.log().splitlines() if "preempted after" in line]
    assert len(preempted) == 1 and "of 300 actions" in preempted[0]
    steps_run = int(preempted[0].split("preempted after ")[1].split(" of")[0])
    assert 5 <= steps_run < 300
    probe.spin_until(lambda: len(labels) >= steps_run + 3, what="the short plan's steps")
    ids = [label.split(" plan ")[1].split(" step ")[0] for label in labels]
    assert len(set(ids)) == 2 and ids[-3:] == [ids[-1]] * 3
    assert [int(label.rsplit(" step ", 1)[1]) for label in labels] == [*range(steps_run), 0, 1, 2]
    time.sleep(1.0)
    assert recorder.stop() == 0 and sim.stop() == 0 and predictor.stop() == 0
    try:
        result = score_bag(bag, tmp_path / "score")
    except ValueError as error:  # say what the nodes saw
        raise AssertionError(f"{error}\n--- predictor:\n{predictor.log()}\n--- recorder:\n{recorder.log()}") from None
    assert result["forecasts"] == 2 and result["scored"] == 2 and result["scored_preempted"] == 1
    assert result["scored_unverified"] == 0 and result["not_scored_plan_did_not_run"] == 0
    assert result["scored_per_step"][:3] == [2, 2, 2]  # both plans' first three steps
    assert result["scored_per_step"][3:steps_run] == [1] * (steps_run - 3)  # the preempted plan's own steps
    assert any(f"ran {steps_run} of its 300 steps" in note for note in result["notes"])


def test_a_burst_of_plans_is_answered_newest_first_and_every_superseded_plan_is_counted(
    start_node,
    checkpoint,
    ros_context,
):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from ropedreamer_core.messages.codec import decode_plan_record

    predictor = start_node("predictor", checkpoint=str(checkpoint))
    predictor.wait_ready()
    probe = Probe(ros_context)
    answered = []
    probe.node.create_subscription(
        Float64MultiArray, "/rope/forecast/plan", lambda b: answered.append(decode_plan_record(b)[0]), 100, raw=True
    )
    probe.wait_for_subscribers("/rope/state", 2)
    _feed_until_ready(probe, predictor)
    plans = probe.node.create_publisher(Float64MultiArray, "/rope/action", 100)  # a burst: keep all of it
    probe.spin_until(lambda: probe.node.count_subscribers("/rope/action") >= 1, what="the predictor")
    time.sleep(0.5)
    plan = np.tile([3.0, 0.0, 0.02], 50)
    sent = 40
    for k in range(sent):  # every 2 ms: faster than 50-step forecasts, slower than DDS queues overflow
        message = Float64MultiArray(data=plan.tolist())
        message.layout.dim = [MultiArrayDimension(label=f"plan b{k}", size=50, stride=150)]
        plans.publish(message)
        time.sleep(0.002)
    probe.spin_until(lambda: answered and answered[-1] == f"b{sent - 1}", what="the newest plan's forecast")
    quiet_until = time.monotonic() + 1.0
    probe.spin_until(lambda: time.monotonic() > quiet_until, what="1 s in which nothing else may come")
    assert predictor.stop() == 0
    log = predictor.log()
    found = re.search(r"(\d+) plans were superseded before their forecast", log)
    superseded = int(found.group(1)) if found else 0
    order = [int(identity[1:]) for identity in answered]
    assert order == sorted(order) and len(answered) < sent  # newest first, never an older one after
    assert len(answered) + superseded == sent  # every plan answered or counted
    assert "superseded by plan" in log and "Traceback" not in log


def test_a_plan_whose_start_overtook_it_is_forecast_from_its_start_state(
    start_node,
    checkpoint,
    ros_context,
):
    """The sim's first executed row and the plan come on two topics; under load the executor may
    serve the row first, and the state it produced. The plan is still forecast, from the state that
    row started from, not from the newest."""
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from ropedreamer_core.messages.codec import encode_executed_action

    predictor, probe, answered = _predictor_and_its_plan_records(start_node, checkpoint, ros_context)
    probe.wait_for_subscribers("/rope/executed_action", 2)
    _feed_until_ready(probe, predictor)  # the rope, stamped 0.0
    start = deserialize_message(
        encode_executed_action(np.array([3.0, 0.0, 0.02]), Stamp(0, 0), Stamp(7, 0), plan="late", step=0),
        Float64MultiArray,
    )
    probe.fake_executed.publish(start)
    probe.fake_states.publish(encode_pose_array(ROPE + [0.0, 0.02, 0.0], stamp=Stamp(7, 0)))  # what row 0 produced
    time.sleep(0.5)  # the predictor has the start and the newer state; the plan comes after both
    plan = Float64MultiArray(data=[3.0, 0.0, 0.02, 3.0, 0.02, 0.0])
    plan.layout.dim = [MultiArrayDimension(label="plan late", size=2, stride=6)]
    probe.plans.publish(plan)
    probe.spin_until(lambda: answered, what="the late plan's forecast")
    assert predictor.stop() == 0
    identity, stamp, rows = answered[0]
    assert identity == "late" and stamp == Stamp(0, 0) and rows.shape == (2, 3)
    assert "no forecast" not in predictor.log()


def test_windows_arriving_faster_than_the_model_are_skipped_and_a_plan_gets_the_newest(
    start_node,
    checkpoint,
    ros_context,
):
    """The callbacks only pair messages; the worker filters the newest window when it is free, so
    a burst of observed steps costs a few filterings, not one per step, and the plan after it is
    forecast from the newest state."""
    from geometry_msgs.msg import PoseArray
    from std_msgs.msg import Float64MultiArray

    from ropedreamer_core.messages.codec import encode_executed_action

    predictor, probe, answered = _predictor_and_its_plan_records(start_node, checkpoint, ros_context)
    states = probe.node.create_publisher(PoseArray, "/rope/state", 400)  # a burst: keep all of it
    executed = probe.node.create_publisher(Float64MultiArray, "/rope/executed_action", 400)
    probe.wait_for_subscribers("/rope/executed_action", 1)
    probe.wait_for_subscribers("/rope/state", 1)
    _feed_until_ready(probe, predictor)  # the rope, stamped 0.0: the first window
    time.sleep(0.5)
    steps = 80  # within the predictor's queue depth (100) on each topic
    burst = [
        (
            encode_executed_action(np.array([3.0, 0.0, 0.001]), Stamp(k - 1, 0), Stamp(k, 0)),
            encode_pose_array(ROPE + [0.0, 0.001 * k, 0.0], stamp=Stamp(k, 0)),
        )
        for k in range(1, steps + 1)
    ]
    for action, state in burst:  # as fast as they go out: ~0.1 ms a step, one filtering takes 3-20 ms here
        executed.publish(action)
        states.publish(state)
    time.sleep(1.0)
    probe.publish_plan([3.0, 0.0, 0.02])
    probe.spin_until(lambda: answered, what="the plan's forecast")
    assert predictor.stop() == 0
    log = predictor.log()
    assert answered[0][1] == Stamp(steps, 0)  # from the newest state
    found = re.search(r"(\d+) observed windows, (\d+) filtered into beliefs", log)
    assert found, log
    seen, filtered = int(found.group(1)), int(found.group(2))
    assert seen == steps + 1 and 1 <= filtered < seen // 2, log
    assert "dropped" not in log and "Traceback" not in log


def test_a_late_subscriber_gets_the_latest_state_at_once(start_node, ros_context):
    from geometry_msgs.msg import PoseArray

    sim = start_node("sim", segments=SEGMENTS, grasp_segment=3, state_rate_hz=0.01)  # rope/state every 100 s
    sim.wait_ready()
    time.sleep(1.0)  # the start-up state on rope/state has gone by
    probe = Probe(ros_context)
    latest = []
    probe.node.create_subscription(PoseArray, "/rope/state/latest", latest.append, _latched())
    probe.spin_until(lambda: latest, timeout_s=10, what="the latched latest state")
    assert len(latest[0].poses) == SEGMENTS and not probe.states  # rope/state itself had nothing new
    assert sim.stop() == 0
