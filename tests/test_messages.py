"""CDR codecs of the rope messages against rclpy's own serializer, in both directions.

rclpy leaves alignment padding uninitialised (it differs from run to run), so equality is checked
as: same length, rclpy deserialises our bytes to a message equal to the one it serialised, our
decoder reads rclpy's bytes back to the arrays, and every byte outside the padding is identical.
"""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import Pose, PoseArray, Transform
from rclpy import serialization
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from ropedreamer_core.messages.cdr import CdrWriter
from ropedreamer_core.messages.codec import (
    Stamp,
    decode_executed_action,
    decode_float64_multiarray,
    decode_forecast,
    decode_pose_array,
    encode_action_plan,
    encode_executed_action,
    encode_forecast,
    encode_pose_array,
    joint_names,
    write_action_plan,
    write_band_markers,
    write_forecast,
    write_forecast_markers,
    write_pose_array,
)

RNG = np.random.default_rng(5)


def assert_same_message(writer: CdrWriter, msg) -> bytes:
    ours, theirs = writer.bytes(), serialization.serialize_message(msg)
    assert len(ours) == len(theirs)
    assert serialization.deserialize_message(ours, type(msg)) == msg
    padding = set(writer.padding)
    assert all(ours[i] == theirs[i] for i in range(len(ours)) if i not in padding)
    return ours


def unit_quaternions(*shape):
    q = RNG.normal(size=(*shape, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


@pytest.mark.parametrize("frame_id", ["world", "", "base_link_7"])  # string lengths change the alignment
def test_pose_array_bytes_equal_rclpy(frame_id):
    positions, orientations = RNG.normal(size=(70, 3)), unit_quaternions(70)
    msg = PoseArray()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 12, 345, frame_id
    for p, q in zip(positions, orientations):
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = map(float, p)
        pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = map(float, q)
        msg.poses.append(pose)
    data = assert_same_message(write_pose_array(CdrWriter(), positions, orientations, Stamp(12, 345), frame_id), msg)
    assert data == encode_pose_array(positions, orientations, Stamp(12, 345), frame_id)
    back = decode_pose_array(serialization.serialize_message(msg))
    assert back.stamp == Stamp(12, 345) and back.frame_id == frame_id
    assert np.array_equal(back.positions, positions) and np.array_equal(back.orientations, orientations)


def test_action_plan_bytes_equal_rclpy_and_decode():
    plan = np.column_stack([RNG.integers(0, 70, 7), RNG.normal(scale=0.05, size=(7, 2))])
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label="actions", size=7, stride=21),
        MultiArrayDimension(label="segment_dx_dy", size=3, stride=3),
    ]
    msg.data = plan.ravel().tolist()
    data = assert_same_message(write_action_plan(CdrWriter(), plan), msg)
    assert data == encode_action_plan(plan)
    dims, values = decode_float64_multiarray(serialization.serialize_message(msg))
    assert dims == [("actions", 7, 21), ("segment_dx_dy", 3, 3)] and np.array_equal(values.reshape(-1, 3), plan)
    # what `ros2 topic pub ... "{data: [...]}"` sends: no layout
    bare = serialization.serialize_message(Float64MultiArray(data=[3.0, 0.05, 0.0]))
    assert decode_float64_multiarray(bare) == ([], pytest.approx(np.array([3.0, 0.05, 0.0])))
    empty = Float64MultiArray()
    dims, values = decode_float64_multiarray(serialization.serialize_message(empty))
    assert dims == [] and values.size == 0


@pytest.mark.parametrize("reset", [False, True])
def test_executed_action_names_its_states_and_reads_back_through_rclpy(reset):
    data = encode_executed_action(np.array([4, 0.03, -0.01]), Stamp(1765, 5), Stamp(1765, 2_004_000), reset)
    msg = serialization.deserialize_message(data, Float64MultiArray)
    kind = "reset" if reset else "executed"
    assert msg.layout.dim[0].label == f"{kind} from 1765.000000005 to 1765.002004000" and list(msg.data) == [
        4,
        0.03,
        -0.01,
    ]
    dims, executed = decode_executed_action(serialization.serialize_message(msg))
    assert (executed.source, executed.result, executed.reset) == (Stamp(1765, 5), Stamp(1765, 2_004_000), reset)
    assert executed.action.tolist() == [4, 0.03, -0.01] and [d[1:] for d in dims] == [(1, 3), (3, 3)]


def test_executed_actions_that_name_no_states_read_as_such():
    for data in (
        encode_action_plan(np.array([[4, 0.03, -0.01]])),
        serialization.serialize_message(Float64MultiArray(data=[4.0, 0.03, -0.01])),
    ):
        _, executed = decode_executed_action(data)
        assert (
            executed.source is None
            and executed.result is None
            and not executed.reset
            and executed.action.tolist() == [4, 0.03, -0.01]
        )
    with pytest.raises(ValueError, match="one row"):
        decode_executed_action(encode_action_plan(np.zeros((2, 3))))


@pytest.mark.parametrize(("horizon", "n_points", "frame_id"), [(3, 5, "world"), (50, 70, "map"), (1, 1, "")])
def test_forecast_bytes_equal_rclpy(horizon, n_points, frame_id):
    positions, orientations = RNG.normal(size=(horizon, n_points, 3)), unit_quaternions(horizon, n_points)
    msg = MultiDOFJointTrajectory()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 7, 999_999_999, frame_id
    msg.joint_names = joint_names(n_points)
    for k in range(horizon):
        point = MultiDOFJointTrajectoryPoint()
        for p, q in zip(positions[k], orientations[k]):
            t = Transform()
            t.translation.x, t.translation.y, t.translation.z = map(float, p)
            t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w = map(float, q)
            point.transforms.append(t)
        point.time_from_start.sec = k + 1
        msg.points.append(point)
    data = assert_same_message(
        write_forecast(CdrWriter(), positions, orientations, Stamp(7, 999_999_999), frame_id), msg
    )
    assert data == encode_forecast(positions, orientations, Stamp(7, 999_999_999), frame_id)
    back = decode_forecast(serialization.serialize_message(msg))
    assert back.joint_names == msg.joint_names and back.stamp == Stamp(7, 999_999_999)
    assert np.array_equal(back.positions, positions) and np.array_equal(back.orientations, orientations)
    assert np.array_equal(back.times_s, np.arange(1, horizon + 1))


@pytest.mark.parametrize(("horizon", "n_points"), [(1, 3), (50, 70)])
def test_forecast_markers_bytes_equal_rclpy(horizon, n_points):
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA

    positions = RNG.normal(size=(horizon, n_points, 3))
    markers = []
    for k in range(-1, horizon):  # the DELETEALL, then one strip per step
        m = Marker()
        m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = 3, 4, "world"
        m.ns, m.id, m.type = "rope_forecast", max(k, 0), Marker.LINE_STRIP
        m.pose.orientation.w = 1.0
        if k < 0:
            m.action = Marker.DELETEALL
        else:
            fade = k / max(1, horizon - 1)
            m.action, m.scale.x = Marker.ADD, 0.004
            rgba = np.float32([1.0 - fade, 0.2, fade, 0.8]).tolist()  # as a float32 field holds them
            m.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
            m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in positions[k]]
        markers.append(m)
    assert_same_message(write_forecast_markers(CdrWriter(), positions, Stamp(3, 4)), MarkerArray(markers=markers))


def test_decoders_refuse_truncated_and_foreign_bytes():
    data = encode_forecast(RNG.normal(size=(4, 6, 3)))
    with pytest.raises(ValueError, match="truncated|does not fit"):
        decode_forecast(data[:-10])
    with pytest.raises(ValueError, match="encapsulation"):
        decode_pose_array(b"\x01\x00" + data[2:])
    with pytest.raises(ValueError, match=r"orientations must be \(6, 4\)"):
        encode_pose_array(np.zeros((6, 3)), np.zeros((5, 4)))


def test_plan_records_and_plan_steps_of_executed_actions_read_back():
    from ropedreamer_core.messages.codec import decode_plan_record, encode_plan_record

    plan = RNG.normal(size=(4, 3))
    identity, start, rows = decode_plan_record(encode_plan_record(plan, "h0123abcd", Stamp(9, 5)))
    assert (identity, start) == ("h0123abcd", Stamp(9, 5)) and np.array_equal(rows, plan)
    with pytest.raises(ValueError, match="not a forecast plan record"):
        decode_plan_record(encode_action_plan(plan))
    _, executed = decode_executed_action(encode_executed_action(plan[0], Stamp(1, 2), Stamp(3, 4), plan="p7", step=2))
    assert (executed.plan, executed.step, executed.source, executed.result) == ("p7", 2, Stamp(1, 2), Stamp(3, 4))
    _, bare = decode_executed_action(encode_executed_action(plan[0], Stamp(1, 2), Stamp(3, 4)))
    assert (bare.plan, bare.step, bare.source) == (None, None, Stamp(1, 2))  # the label of earlier bags


def test_spread_band_markers_bytes_equal_rclpy():
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA

    bands = {9: RNG.normal(size=(6 * 69, 3)), 49: RNG.normal(size=(6 * 69, 3))}
    markers = []
    for k in (-1, 9, 49):  # the DELETEALL, then one triangle list per band
        m = Marker()
        m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = 3, 4, "world"
        m.ns, m.id, m.pose.orientation.w = "rope_forecast_spread", max(k, 0), 1.0
        if k < 0:
            m.type, m.action = Marker.LINE_STRIP, Marker.DELETEALL
        else:
            m.type, m.action = Marker.TRIANGLE_LIST, Marker.ADD
            m.scale.x = m.scale.y = m.scale.z = 1.0
            rgba = np.float32([1.0 - k / 49, 0.2, k / 49, 0.3]).tolist()
            m.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
            m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in bands[k]]
        markers.append(m)
    assert_same_message(write_band_markers(CdrWriter(), bands, 50, Stamp(3, 4)), MarkerArray(markers=markers))
