"""The node set over real rclpy, each node its own process started from the colcon install tree."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from ropedreamer_core.messages.codec import decode_forecast, decode_pose_array, encode_pose_array
from ropedreamer_core.models.checkpoint import save_checkpoint
from ropedreamer_core.models.io import ModelIO
from ropedreamer_core.models.normalization import Normalizer
from ropedreamer_core.models.registry import model_config
from ropedreamer_core.models.rssm import RSSM

SEGMENTS = 10
LINK_M = 0.01


def test_install_tree_has_the_executables_and_the_ament_index_entry(ros_install):
    lib = ros_install / "ropedreamer_ros" / "lib" / "ropedreamer_ros"
    for executable in ("sim", "predictor", "recorder"):
        assert os.access(lib / executable, os.X_OK), executable
    share = ros_install / "ropedreamer_ros" / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "ropedreamer_ros").is_file()
    assert (share / "ropedreamer_ros" / "package.xml").is_file()
    assert list((share / "ropedreamer_ros" / "launch").glob("*.launch.py"))
    assert (share / "ropedreamer_ros" / "config" / "ropedreamer.yaml").is_file()


@pytest.fixture
def checkpoint(tmp_path) -> Path:
    """An untrained tiny model for a 10-segment rope (forecasts are wrong but well formed)."""
    torch.manual_seed(0)
    model = RSSM(model_config("rssm-tiny", n_segments=SEGMENTS))
    d = model.config.state_dim
    state_mean = torch.zeros(d)
    state_mean[3::4] = 1.0  # identity link rotations
    normalizer = Normalizer(state_mean, torch.full((d,), 0.05), torch.full((2,), 0.05))
    path = tmp_path / "tiny10.pt"
    save_checkpoint(path, "rssm-tiny", model, ModelIO(model.config, normalizer), {"manifest_hash": "0" * 16}, {"epoch": 0})
    return path


class Probe:
    """The test's own node: publishes plans and states, records what the nodes publish."""

    def __init__(self, rclpy):
        from geometry_msgs.msg import PoseArray
        from std_msgs.msg import Float64MultiArray
        from trajectory_msgs.msg import MultiDOFJointTrajectory

        self.rclpy = rclpy
        self.node = rclpy.create_node("probe")
        self.states, self.executed, self.forecasts = [], [], []
        self.node.create_subscription(PoseArray, "/rope/state", lambda b: self.states.append(decode_pose_array(b)), 10, raw=True)
        self.node.create_subscription(Float64MultiArray, "/rope/executed_action", lambda m: self.executed.append(list(m.data)), 10)
        self.node.create_subscription(
            MultiDOFJointTrajectory, "/rope/forecast", lambda b: self.forecasts.append((time.perf_counter(), decode_forecast(b))), 10, raw=True
        )
        self.plans = self.node.create_publisher(Float64MultiArray, "/rope/action", 10)
        self.fake_states = self.node.create_publisher(PoseArray, "/rope/state", 10)
        self.Float64MultiArray = Float64MultiArray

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
        self.spin_until(lambda: self.node.count_subscribers(topic) >= count, what=f"{count} subscribers on {topic}")


def assert_rope_like(positions: np.ndarray) -> None:
    assert np.isfinite(positions).all()
    links = np.linalg.norm(np.diff(positions, axis=-2), axis=-1)
    assert np.allclose(links, LINK_M, rtol=1e-4)


def test_sim_predictor_recorder_end_to_end(start_node, checkpoint, ros_context, tmp_path):
    bag = tmp_path / "bag"
    recorder = start_node("recorder", output_dir=str(bag))
    sim = start_node("sim", segments=SEGMENTS, state_rate_hz=5.0, seed=3)
    predictor = start_node("predictor", checkpoint=str(checkpoint))
    for node, text in ((recorder, "recording"), (sim, "waiting for plans"), (predictor, "ready for ropes of 10 points")):
        node.wait_for_log(text)
    probe = Probe(ros_context)
    probe.wait_for_subscribers("/rope/action", 3)  # sim, predictor, recorder
    predictor.wait_for_log("first rope state received")
    probe.spin_until(lambda: len(probe.states) >= 2, what="rope states")
    stamps = len(probe.states)
    probe.spin_until(lambda: len(probe.states) > stamps, what="a fresh state")
    start_stamp = probe.states[-1].stamp

    plan = np.column_stack([np.full(10, 4.0), 0.03 * np.cos(np.arange(10)), 0.03 * np.sin(np.arange(10))])
    probe.publish_plan(plan.ravel())
    probe.spin_until(lambda: probe.forecasts, what="a forecast")
    _, forecast = probe.forecasts[0]
    assert forecast.positions.shape == (10, SEGMENTS, 3) and forecast.joint_names[0] == "segment_0"
    assert_rope_like(forecast.positions)
    assert forecast.stamp == start_stamp  # stamped with the state it started from
    probe.spin_until(lambda: len(probe.executed) >= 10, timeout_s=60, what="10 executed actions")
    assert np.allclose(np.array(probe.executed), plan)
    for state in probe.states:
        assert state.frame_id == "world" and state.positions.shape == (SEGMENTS, 3)
        assert_rope_like(state.positions)
    probe.spin_until(lambda: len(probe.states) >= 16, what="the states after the plan")
    time.sleep(0.5)

    assert sim.stop(signal.SIGTERM) == 0
    assert predictor.stop(signal.SIGINT) == 0
    assert recorder.stop(signal.SIGINT) == 0
    for node in (sim, predictor, recorder):
        assert "Traceback" not in node.log()

    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        counts = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert counts["/rope/executed_action"] == ("std_msgs/msg/Float64MultiArray", 10)
        assert counts["/rope/action"] == ("std_msgs/msg/Float64MultiArray", 1)
        assert counts["/rope/forecast"] == ("trajectory_msgs/msg/MultiDOFJointTrajectory", 1)
        assert counts["/rope/state"][0] == "geometry_msgs/msg/PoseArray" and counts["/rope/state"][1] >= 11
        forecasts = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages() if c.topic == "/rope/forecast"]
    assert len(forecasts[0].points) == 10 and len(forecasts[0].points[0].transforms) == SEGMENTS


def test_bad_input_is_logged_and_the_nodes_keep_serving(start_node, checkpoint, ros_context):
    sim = start_node("sim", segments=SEGMENTS, state_rate_hz=5.0, max_step_m=0.1)
    predictor = start_node("predictor", checkpoint=str(checkpoint), max_step_m=0.1)
    sim.wait_for_log("waiting for plans")
    predictor.wait_for_log("ready for ropes")
    probe = Probe(ros_context)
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
        encode_pose_array(np.zeros((SEGMENTS - 1, 3))),  # wrong number of poses
        encode_pose_array(np.full((SEGMENTS, 3), np.nan)),  # NaN
        encode_pose_array(np.cumsum(np.full((SEGMENTS, 3), 0.02), axis=0)),  # links 35 mm long
    ]
    for data in bad_states:
        probe.fake_states.publish(data)
    probe.fake_states.publish(good)
    for message in list(bad_plans) + ["needs 10 points", "NaN or inf positions", "not 10 mm"]:
        predictor.wait_for_log(message, timeout_s=15)
    for message in bad_plans:
        sim.wait_for_log(message, timeout_s=15)
    probe.publish_plan([3, 0.0, 0.05])
    probe.spin_until(lambda: probe.forecasts, what="a forecast after the bad input")
    probe.spin_until(lambda: probe.executed, what="the good action executed")
    assert probe.forecasts[0][1].positions.shape == (1, SEGMENTS, 3)
    assert sim.stop() == 0 and predictor.stop() == 0


def test_predictor_without_a_usable_checkpoint_exits_non_zero(start_node, tmp_path):
    (tmp_path / "broken.pt").write_bytes(b"PK\x03\x04 not really a zip")
    cases = {str(tmp_path / "missing.pt"): "does not exist", str(tmp_path / "broken.pt"): "not a readable checkpoint"}
    for path, message in cases.items():
        node = start_node("predictor", checkpoint=path)
        assert node.process.wait(60) == 1
        assert message in node.log() and "Traceback" not in node.log()
