"""The node set over real rclpy, each node its own process started from the colcon install tree."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np

from ropedreamer_core.bags.reader import pair_transitions, read_rope_bag
from ropedreamer_core.messages.codec import (
    Stamp,
    decode_forecast,
    decode_pose_array,
    encode_action_plan,
    encode_pose_array,
)
from ropedreamer_core.pairing import held_point_miss_m

SEGMENTS = 10
LINK_M = 0.01
PLAN = 20


def test_install_tree_has_the_executables_and_the_ament_index_entry(ros_install):
    lib = ros_install / "ropedreamer_ros" / "lib" / "ropedreamer_ros"
    for executable in ("sim", "predictor", "recorder"):
        assert os.access(lib / executable, os.X_OK), executable
    share = ros_install / "ropedreamer_ros" / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "ropedreamer_ros").is_file()
    assert (share / "ropedreamer_ros" / "package.xml").is_file()
    assert list((share / "ropedreamer_ros" / "launch").glob("*.launch.py"))
    assert (share / "ropedreamer_ros" / "config" / "ropedreamer.yaml").is_file()


class Probe:
    """The test's own node: publishes plans and states, records what the nodes publish."""

    def __init__(self, rclpy):
        from geometry_msgs.msg import PoseArray
        from std_msgs.msg import Float64MultiArray
        from trajectory_msgs.msg import MultiDOFJointTrajectory

        self.rclpy = rclpy
        self.node = rclpy.create_node("probe")
        self.states, self.executed, self.forecasts = [], [], []
        self.node.create_subscription(
            PoseArray, "/rope/state", self._on_state, 100, raw=True
        )  # a plan's burst: keep every message
        self.node.create_subscription(Float64MultiArray, "/rope/executed_action", self._on_executed, 100)
        self.node.create_subscription(
            MultiDOFJointTrajectory,
            "/rope/forecast",
            lambda b: self.forecasts.append((time.perf_counter(), decode_forecast(b))),
            10,
            raw=True,
        )
        self.plans = self.node.create_publisher(Float64MultiArray, "/rope/action", 10)
        self.fake_states = self.node.create_publisher(PoseArray, "/rope/state", 10)
        self.fake_executed = self.node.create_publisher(Float64MultiArray, "/rope/executed_action", 10)
        self.Float64MultiArray = Float64MultiArray

    def _on_executed(self, msg) -> None:
        if msg.layout.dim and msg.layout.dim[0].label.startswith(("executed from", "reset from")):
            self.executed.append(list(msg.data))  # the sim's (they name their states), not the test's own

    def _on_state(self, data: bytes) -> None:
        try:
            self.states.append(decode_pose_array(data))
        except ValueError:
            pass  # the test's own cut-off bytes

    def spin_until(self, condition, timeout_s: float = 30.0, what: str = "") -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
            self.rclpy.spin_once(self.node, timeout_sec=0.05)

    def publish_plan(self, values) -> None:
        """What ``ros2 topic pub --once /rope/action std_msgs/msg/Float64MultiArray "{data: [...]}"`` sends."""
        self.plans.publish(self.Float64MultiArray(data=[float(v) for v in values]))

    def wait_for_subscribers(self, topic: str, count: int) -> None:
        """Until ``count`` subscriptions on ``topic`` are in the graph and, where the probe publishes
        on it, matched with its publisher (the graph can show a reader before the writer matched it,
        and samples published in between are lost)."""
        publishers = {
            "/rope/action": self.plans,
            "/rope/state": self.fake_states,
            "/rope/executed_action": self.fake_executed,
        }
        publisher = publishers.get(topic)

        def ready() -> bool:
            matched = publisher is None or publisher.get_subscription_count() >= count
            return matched and self.node.count_subscribers(topic) >= count

        self.spin_until(ready, what=f"{count} subscribers on {topic}")


def wait_until_recorded(bag: Path, topic: str, count: int = 1, timeout_s: float = 30.0) -> None:
    """Until the recorder's ``metadata.yaml`` (rewritten at every flush) counts ``count`` messages on
    ``topic``: its subscription has matched that publisher (the graph shows a reader before the
    writers it must hear have matched it, and what they publish in between is not recorded)."""
    from ruamel.yaml import YAML

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            info = YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
            counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
        except (FileNotFoundError, KeyError, TypeError):
            counts = {}  # not written yet, or replaced as it was read
        if counts.get(topic, 0) >= count:
            return
        assert time.monotonic() < deadline, f"the recorder had {counts.get(topic, 0)} of {count} on {topic}"
        time.sleep(0.1)


def assert_rope_like(positions: np.ndarray) -> None:
    assert np.isfinite(positions).all()
    links = np.linalg.norm(np.diff(positions, axis=-2), axis=-1)
    assert np.allclose(links, LINK_M, rtol=1e-4)


def test_sim_predictor_recorder_end_to_end(start_node, checkpoint, ros_context, tmp_path):
    bag = tmp_path / "bag"
    recorder = start_node("recorder", output_dir=str(bag))
    sim = start_node(
        "sim", segments=SEGMENTS, state_rate_hz=5.0, grasp_segment=4
    )  # the plan moves segment 4: no regrasp
    predictor = start_node("predictor", checkpoint=str(checkpoint))
    for node in (recorder, sim, predictor):
        node.wait_ready()
    assert "ready for ropes of 10 points" in predictor.log()
    probe = Probe(ros_context)
    probe.wait_for_subscribers("/rope/action", 3)  # sim, predictor, recorder
    predictor.wait_for_log("first rope state received")
    wait_until_recorded(bag, "/rope/state")  # the recorder hears the sim before the plan
    probe.spin_until(lambda: len(probe.states) >= 2, what="rope states")
    stamps = len(probe.states)
    probe.spin_until(lambda: len(probe.states) > stamps, what="a fresh state")
    start_stamp = probe.states[-1].stamp

    # one 20-action plan; consecutive headings 2.4 rad apart, so a transition paired with a
    # neighbouring action would miss the held point's motion by 90 mm
    heading = 2.4 * np.arange(PLAN)
    plan = np.column_stack([np.full(PLAN, 4.0), 0.05 * np.cos(heading), 0.05 * np.sin(heading)])
    probe.publish_plan(plan.ravel())
    probe.spin_until(lambda: probe.forecasts, what="a forecast")
    _, forecast = probe.forecasts[0]
    assert forecast.positions.shape == (PLAN, SEGMENTS, 3) and forecast.joint_names[0] == "segment_0"
    assert_rope_like(forecast.positions)
    assert forecast.stamp == start_stamp  # stamped with the state it started from
    probe.spin_until(lambda: len(probe.executed) >= PLAN, timeout_s=60, what=f"{PLAN} executed actions")
    assert np.allclose(np.array(probe.executed), plan)
    for state in probe.states:
        assert state.frame_id == "world" and state.positions.shape == (SEGMENTS, 3)
        assert_rope_like(state.positions)
    probe.spin_until(lambda: len(probe.states) >= stamps + PLAN + 2, what="the states after the plan")
    time.sleep(0.5)

    assert sim.stop(signal.SIGTERM) == 0
    assert predictor.stop(signal.SIGINT) == 0
    assert recorder.stop(signal.SIGINT) == 0
    for node in (sim, predictor, recorder):
        assert "Traceback" not in node.log()
    assert "dropped:" not in predictor.log() and "history restarted" not in predictor.log()  # paired every step online

    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        counts = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert counts["/rope/executed_action"] == ("std_msgs/msg/Float64MultiArray", PLAN)
        assert counts["/rope/action"] == ("std_msgs/msg/Float64MultiArray", 1)
        assert counts["/rope/forecast"] == ("trajectory_msgs/msg/MultiDOFJointTrajectory", 1)
        assert counts["/rope/state"][0] == "geometry_msgs/msg/PoseArray" and counts["/rope/state"][1] >= PLAN + 1
        forecasts = [
            reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages() if c.topic == "/rope/forecast"
        ]
    assert len(forecasts[0].points) == PLAN and len(forecasts[0].points[0].transforms) == SEGMENTS

    # bag2data's pairing, checked transition by transition against the held point's motion
    pairs = pair_transitions(read_rope_bag(bag))
    assert pairs.dropped == 0 and pairs.resets == 0 and [len(a) for _, a, _ in pairs.runs] == [PLAN], pairs.report
    states, actions, _ = pairs.runs[0]
    assert np.array_equal(actions, plan)
    miss = [held_point_miss_m(states[k], states[k + 1], actions[k]) for k in range(PLAN)]
    neighbour = [
        held_point_miss_m(states[k], states[k + 1], actions[k + d])
        for k in range(PLAN)
        for d in (-1, 1)
        if 0 <= k + d < PLAN
    ]
    assert max(miss) < 2e-3 and min(neighbour) > 0.08


def test_a_sim_reset_is_marked_and_cuts_the_run_online_and_in_the_bag(start_node, checkpoint, ros_context, tmp_path):
    bag = tmp_path / "bag"
    recorder = start_node("recorder", output_dir=str(bag))
    sim = start_node("sim", segments=SEGMENTS, state_rate_hz=5.0, grasp_segment=4, max_step_m=3.0)
    predictor = start_node("predictor", checkpoint=str(checkpoint), max_step_m=3.0)
    for node in (recorder, sim):
        node.wait_ready()
    predictor.wait_for_log("first rope state received")
    wait_until_recorded(bag, "/rope/state")  # the recorder hears the sim before the plan
    probe = Probe(ros_context)
    probe.wait_for_subscribers("/rope/action", 3)
    probe.spin_until(lambda: probe.states, what="a rope state")
    unstable = [4, 2.5, 0.0]  # takes the rope off the 2 m x 2 m floor: the physics is declared unstable
    plan = np.array([[4, 0.03, 0.0], [4, 0.0, 0.03], unstable, [4, -0.03, 0.0], [4, 0.0, -0.03]])
    probe.publish_plan(plan.ravel())
    probe.spin_until(lambda: len(probe.executed) >= 5, what="5 executed actions")
    sim.wait_for_log("simulation unstable, rope reset")
    predictor.wait_for_log("history restarted: sim reset after the unstable action [4.0, 2.5, 0.0]")
    probe.spin_until(lambda: len(probe.states) >= 8, what="the states after the plan")
    time.sleep(0.5)
    assert sim.stop() == 0 and predictor.stop() == 0 and recorder.stop() == 0

    pairs = pair_transitions(read_rope_bag(bag))
    assert pairs.resets == 1 and pairs.dropped == 0 and [len(a) for _, a, _ in pairs.runs] == [2, 2], pairs.report
    assert np.array_equal(pairs.runs[0][1], plan[:2]) and np.array_equal(pairs.runs[1][1], plan[3:])
    assert np.abs(pairs.runs[1][0][0, :, 1]).max() < 1e-3  # the second run starts from the reset rope: straight along x


def test_bad_input_is_logged_and_the_nodes_keep_serving(start_node, checkpoint, ros_context):
    predictor = start_node("predictor", checkpoint=str(checkpoint), max_step_m=0.1)
    predictor.wait_ready()
    probe = Probe(ros_context)
    probe.wait_for_subscribers("/rope/action", 1)
    probe.publish_plan([3, 0.0, 0.05])
    predictor.wait_for_log("got a plan before any rope state: no forecast")
    sim = start_node("sim", segments=SEGMENTS, state_rate_hz=5.0, max_step_m=0.1, grasp_segment=3)
    sim.wait_ready()
    probe.wait_for_subscribers("/rope/action", 2)
    predictor.wait_for_log("first rope state received")
    probe.spin_until(lambda: len(probe.states) >= 3, what="rope states")
    bad_plans = {
        "holds NaN or inf": [3, float("nan"), 0.0],
        "not an integer": [2.5, 0.01, 0.0],
        "is not an integer in [0, 9]": [10, 0.01, 0.0],
        "not a multiple of 3": [3, 0.01],
        "exceeds the limit of 100 mm": [3, 0.5, 0.0],
        "empty action plan": [],
    }
    for values in bad_plans.values():
        probe.publish_plan(values)
    good = encode_pose_array(probe.states[-1].positions)
    bad_states = [
        encode_pose_array(np.zeros((SEGMENTS - 1, 3))),  # one point, repeated
        encode_pose_array(np.full((SEGMENTS, 3), np.nan)),  # NaN
        encode_pose_array(np.cumsum(np.full((SEGMENTS, 3), 0.02), axis=0)),  # links 35 mm long
    ]
    for data in bad_states:
        probe.fake_states.publish(data)
    probe.fake_states.publish(good)
    bad_executed = {
        (
            "ignored /rope/executed_action: an executed action is one row [segment, dx, dy], got 6 values"
        ): encode_action_plan(np.zeros((2, 3))),
        "ignored /rope/executed_action: action 0 holds NaN or inf": encode_action_plan(np.array([[3, np.nan, 0.0]])),
        "ignored /rope/executed_action: action 0: segment 12 is not an integer in [0, 9]": encode_action_plan(
            np.array([[12, 0.0, 0.0]])
        ),
    }
    for data in bad_executed.values():
        probe.fake_executed.publish(data)
    truncated = {  # cut-off CDR bytes on each topic a node reads
        "ignored a state on /rope/state: sequence of 10 elements does not fit": (
            probe.fake_states,
            good[: len(good) // 2],
        ),
        "ignored a plan on /rope/action: message truncated": (
            probe.plans,
            encode_action_plan(np.array([[3, 0.0, 0.05]]))[:-4],
        ),
        "ignored /rope/executed_action: message truncated": (
            probe.fake_executed,
            encode_action_plan(np.array([[3, 0.0, 0.05]]))[:-4],
        ),
    }
    for publisher, data in truncated.values():
        publisher.publish(data)
    for message in (
        list(bad_plans)
        + ["at least 2 distinct points, got 1", "NaN or inf positions", "mm long, the model's 90 mm"]
        + list(bad_executed)
        + list(truncated)
    ):
        predictor.wait_for_log(message, timeout_s=15)
    for message in list(bad_plans) + ["ignored a plan on /rope/action: message truncated"]:
        sim.wait_for_log(message, timeout_s=15)
    probe.publish_plan([3, 0.0, 0.05])
    probe.spin_until(lambda: probe.forecasts, what="a forecast after the bad input")
    probe.spin_until(lambda: probe.executed, what="the good action executed")
    sim.wait_for_log("of 1 actions (1 in all)")
    quiet_until = time.monotonic() + 1.0
    probe.spin_until(lambda: time.monotonic() > quiet_until, what="1 s in which nothing else may run")
    assert probe.executed == [[3.0, 0.0, 0.05]]  # only the good action ran
    assert [f.positions.shape for _, f in probe.forecasts] == [(1, SEGMENTS, 3)]
    assert sim.stop() == 0 and predictor.stop() == 0
    assert "Traceback" not in sim.log() + predictor.log()


def test_predictor_without_a_usable_checkpoint_exits_non_zero(start_node, tmp_path):
    (tmp_path / "broken.pt").write_bytes(b"PK\x03\x04 not really a zip")
    cases = {str(tmp_path / "missing.pt"): "does not exist", str(tmp_path / "broken.pt"): "not a readable checkpoint"}
    for path, message in cases.items():
        node = start_node("predictor", checkpoint=path)
        assert node.process.wait(60) == 1
        assert message in node.log() and "Traceback" not in node.log()


def test_a_robots_perception_and_controller_drive_the_predictor_without_the_sim(start_node, checkpoint, ros_context):
    """What a robot sends: ropes of fewer points than the model's, 1 mm of noise, three frames per
    settled rope, sometimes numbered from the other end, and bare executed actions (no labels)."""
    from std_msgs.msg import Int32

    from ropedreamer_core.sim import RopeSceneConfig, RopeSimulator

    sim = RopeSimulator(RopeSceneConfig(n_segments=SEGMENTS, link_length_m=LINK_M))
    sim.grasp(4)
    rng = np.random.default_rng(0)
    actions = [np.array([4, 0.02 * np.cos(h), 0.02 * np.sin(h)]) for h in rng.uniform(0, 2 * np.pi, 6)]
    ropes = [sim.points()]
    for action in actions:
        sim.apply_action(int(action[0]), float(action[1]), float(action[2]))
        ropes.append(sim.points())

    predictor = start_node("predictor", checkpoint=str(checkpoint))
    predictor.wait_ready()
    probe = Probe(ros_context)
    held = probe.node.create_publisher(Int32, "/rope/held_segment", 10)
    probe.wait_for_subscribers("/rope/state", 2)
    probe.wait_for_subscribers("/rope/executed_action", 2)
    stamp = 0
    for k, rope in enumerate(ropes):
        for frame in range(3):
            arc = np.linspace(0.0, 1.0, 6)  # 6 points along the 10-point rope
            points = np.stack([np.interp(arc, np.linspace(0, 1, SEGMENTS), rope[:, a]) for a in range(3)], axis=1)
            points += rng.normal(0.0, 0.001, points.shape)
            stamp += 1
            probe.fake_states.publish(encode_pose_array(points[::-1] if k == 3 else points, stamp=Stamp(stamp, 0)))
            held.publish(Int32(data=4))
            probe.spin_until(lambda: True)
            time.sleep(0.05)
        if k < len(actions):
            probe.fake_executed.publish(encode_action_plan(actions[k][None]))  # bare [segment, dx, dy]
            time.sleep(0.05)
    predictor.wait_for_log("the sim holds segment 4")
    probe.wait_for_subscribers("/rope/action", 1)
    probe.publish_plan([4, 0.02, 0.0, 4, 0.0, 0.02])
    probe.spin_until(lambda: probe.forecasts, what="a forecast from perceived ropes")
    _, forecast = probe.forecasts[0]
    assert forecast.positions.shape == (2, SEGMENTS, 3)  # at the model's points, not the tracker's
    assert forecast.stamp == Stamp(stamp, 0)  # from the newest frame of the newest settled rope
    log = predictor.log()
    assert "dropped" not in log and "history restarted" not in log and "ignored" not in log, log
    assert predictor.stop() == 0
