"""Rope messages <-> numpy arrays, as CDR bytes (no ROS import; tested against rclpy).

The ROS 2 topics of the project (docs/ros.md) carry

- ``geometry_msgs/msg/PoseArray``: a rope state, one pose per point (position [m], orientation);
- ``std_msgs/msg/Float64MultiArray``: an action plan, rows ``[segment, dx_m, dy_m]``; an executed
  action is one such row whose first layout label names the stamps of the state it started from
  and of the state it produced (see :func:`encode_executed_action`);
- ``trajectory_msgs/msg/MultiDOFJointTrajectory``: a forecast, one point per planned action,
  one transform per rope point, ``time_from_start`` = action number (in seconds).

Building these from Python message objects costs tens of milliseconds for a 50 x 70 forecast;
writing the CDR bytes from the arrays directly costs well under one. Quaternions are (x, y, z, w)
in messages, as in ROS.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from ropedreamer_core.messages.cdr import CdrReader, CdrWriter


@dataclasses.dataclass(frozen=True)
class Stamp:
    """A ROS time: whole seconds and nanoseconds."""

    sec: int = 0
    nanosec: int = 0

    @classmethod
    def from_seconds(cls, seconds: float) -> "Stamp":
        nanoseconds = int(round(seconds * 1e9))
        return cls(nanoseconds // 1_000_000_000, nanoseconds % 1_000_000_000)


def _write_header(w: CdrWriter, stamp: Stamp, frame_id: str) -> None:
    w.int32(stamp.sec)
    w.uint32(stamp.nanosec)
    w.string(frame_id)


def _read_header(r: CdrReader) -> tuple[Stamp, str]:
    sec = r.int32()
    return Stamp(sec, r.uint32()), r.string()


def _poses(positions: np.ndarray, orientations: np.ndarray | None) -> np.ndarray:
    """``(..., 7)`` float64 ``[x, y, z, qx, qy, qz, qw]``; identity orientations when None."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape[-1] != 3:
        raise ValueError(f"positions must be (..., 3), got {positions.shape}")
    if orientations is None:
        orientations = np.broadcast_to([0.0, 0.0, 0.0, 1.0], (*positions.shape[:-1], 4))
    orientations = np.asarray(orientations, dtype=np.float64)
    if orientations.shape != (*positions.shape[:-1], 4):
        raise ValueError(f"orientations must be {(*positions.shape[:-1], 4)}, got {orientations.shape}")
    return np.concatenate([positions, orientations], axis=-1)


# ------------------------------------------------------------------------------- PoseArray
def write_pose_array(
    w: CdrWriter,
    positions: np.ndarray,
    orientations: np.ndarray | None = None,
    stamp: Stamp = Stamp(),
    frame_id: str = "world",
) -> CdrWriter:
    """``positions (N, 3)`` [m], ``orientations (N, 4)`` (x, y, z, w) -> a PoseArray into ``w``."""
    poses = _poses(positions, orientations)
    _write_header(w, stamp, frame_id)
    w.uint32(len(poses))
    w.float64_block(poses)
    return w


def encode_pose_array(
    positions: np.ndarray, orientations: np.ndarray | None = None, stamp: Stamp = Stamp(), frame_id: str = "world"
) -> bytes:
    """PoseArray CDR bytes (see :func:`write_pose_array`)."""
    return write_pose_array(CdrWriter(), positions, orientations, stamp, frame_id).bytes()


@dataclasses.dataclass(frozen=True)
class PoseArrayData:
    stamp: Stamp
    frame_id: str
    positions: np.ndarray
    """``(N, 3)`` [m]"""
    orientations: np.ndarray
    """``(N, 4)`` (x, y, z, w)"""


def decode_pose_array(data: bytes) -> PoseArrayData:
    r = CdrReader(data)
    stamp, frame_id = _read_header(r)
    n = r.sequence_length(56)
    poses = r.float64_block(7 * n).reshape(n, 7)
    return PoseArrayData(stamp, frame_id, poses[:, :3], poses[:, 3:])


# ------------------------------------------------------------------------ Float64MultiArray
def write_action_plan(w: CdrWriter, actions: np.ndarray, label: str = "actions") -> CdrWriter:
    """``(N, 3)`` rows ``[segment, dx_m, dy_m]`` -> a Float64MultiArray with layout ``[N, 3]``,
    the first dimension labelled ``label``."""
    actions = np.asarray(actions, dtype=np.float64).reshape(-1, 3)
    w.uint32(2)
    for label, size, stride in ((label, len(actions), actions.size), ("segment_dx_dy", 3, 3)):
        w.string(label)
        w.uint32(size)
        w.uint32(stride)
    w.uint32(0)  # data_offset
    w.uint32(actions.size)
    w.float64_block(actions)
    return w


def encode_action_plan(actions: np.ndarray, label: str = "actions") -> bytes:
    """Float64MultiArray CDR bytes of an action plan (see :func:`write_action_plan`); a label
    ``plan <id>`` names the plan for the sim and the predictor."""
    return write_action_plan(CdrWriter(), actions, label).bytes()


def decode_float64_multiarray(data: bytes) -> tuple[list[tuple[str, int, int]], np.ndarray]:
    """Float64MultiArray CDR bytes -> (layout dims ``(label, size, stride)``, flat data)."""
    r = CdrReader(data)
    dims = []
    for _ in range(r.sequence_length(12)):
        label = r.string()
        dims.append((label, r.uint32(), r.uint32()))
    offset = r.uint32()
    values = r.float64_block(r.sequence_length(8))
    return dims, values[offset:]


@dataclasses.dataclass(frozen=True, eq=False)
class ExecutedAction:
    """An action the sim executed: ``action [segment, dx_m, dy_m]``, the stamps of the state it
    started from (``source``) and of the state it produced (``result``), ``reset`` when the
    physics became unstable and ``result`` is the rope reset, not the action's outcome.

    ``source`` and ``result`` are None for executed actions that name no states (bags recorded
    before the sim named them, hand-published messages); stamps are :class:`Stamp` from the sim
    (any hashable value in tests). ``plan`` and ``step``: the plan (:func:`plans.plan_id`) and
    its row that the action was, None for a reset by request or an older bag. Two messages are
    never equal: each is one event."""

    action: np.ndarray
    source: object = None
    result: object = None
    reset: bool = False
    plan: str | None = None
    step: int | None = None


PLAN_ID = r"[A-Za-z0-9_.:-]{1,64}"
"""What a plan id may hold (see :func:`ropedreamer_core.plans.plan_id`)."""
_EXECUTED_LABEL = re.compile(
    rf"(executed|reset) from (\d+)\.(\d{{9}}) to (\d+)\.(\d{{9}})(?: plan ({PLAN_ID}) step (\d+))?"
)


def encode_executed_action(
    action: np.ndarray,
    source: Stamp,
    result: Stamp,
    reset: bool = False,
    plan: str | None = None,
    step: int | None = None,
) -> bytes:
    """Float64MultiArray CDR bytes of one executed action ``[segment, dx_m, dy_m]``: an action
    plan of one row whose first dimension is labelled ``executed from <sec>.<nanosec> to
    <sec>.<nanosec>`` (``reset from ...`` after an unstable action), the stamps of the state the
    action started from and of the state it produced, then `` plan <id> step <k>`` when it was
    row k of plan <id>."""
    label = (
        f"{'reset' if reset else 'executed'} from {source.sec}.{source.nanosec:09d} "
        f"to {result.sec}.{result.nanosec:09d}"
    )
    if plan is not None:
        label += f" plan {plan} step {step}"
    return write_action_plan(CdrWriter(), np.asarray(action).reshape(1, 3), label).bytes()


def decode_executed_action(data: bytes) -> tuple[list[tuple[str, int, int]], ExecutedAction]:
    """Float64MultiArray CDR bytes -> (layout dims, :class:`ExecutedAction`). A message whose
    first label is not that of :func:`encode_executed_action` names no states; the values are
    returned unchecked (``ValueError`` only when they are not one row of 3)."""
    dims, values = decode_float64_multiarray(data)
    if values.size != 3:
        raise ValueError(f"an executed action is one row [segment, dx, dy], got {values.size} values")
    match = _EXECUTED_LABEL.fullmatch(dims[0][0]) if dims else None
    if match is None:
        return dims, ExecutedAction(values)
    kind, *numbers, plan, step = match.groups()
    source, result = Stamp(int(numbers[0]), int(numbers[1])), Stamp(int(numbers[2]), int(numbers[3]))
    return dims, ExecutedAction(values, source, result, kind == "reset", plan, None if step is None else int(step))


# ----------------------------------------------------------------------- forecast plan record
_PLAN_RECORD_LABEL = re.compile(rf"plan ({PLAN_ID}) from (\d+)\.(\d{{9}})")


def encode_plan_record(plan: np.ndarray, plan_id: str, start: Stamp) -> bytes:
    """Float64MultiArray CDR bytes of the plan a forecast answers: its rows ``(H, 3)`` as
    forecast, the first dimension labelled ``plan <id> from <sec>.<nanosec>`` (the state the
    forecast starts from). The predictor publishes it just before the forecast."""
    label = f"plan {plan_id} from {start.sec}.{start.nanosec:09d}"
    return write_action_plan(CdrWriter(), np.asarray(plan).reshape(-1, 3), label).bytes()


def decode_plan_record(data: bytes) -> tuple[str, Stamp, np.ndarray]:
    """Bytes of :func:`encode_plan_record` -> ``(plan id, start stamp, plan (H, 3))``."""
    dims, values = decode_float64_multiarray(data)
    match = _PLAN_RECORD_LABEL.fullmatch(dims[0][0]) if dims else None
    if match is None or values.size % 3:
        raise ValueError("not a forecast plan record (label 'plan <id> from <sec>.<nanosec>', rows of 3)")
    return match.group(1), Stamp(int(match.group(2)), int(match.group(3))), values.reshape(-1, 3)


_SPREAD_LABEL = re.compile(rf"spread of plan ({PLAN_ID}) from (\d+)\.(\d{{9}})")


def encode_spread(radius: np.ndarray, plan_id: str, start: Stamp) -> bytes:
    """Float64MultiArray CDR bytes of a forecast's spread: ``radius (H, L)`` [m] (per step and
    rope point, the radius around the forecast that holds 90% of the sampled ropes), layout
    ``[H, L]``, the first dimension labelled ``spread of plan <id> from <sec>.<nanosec>``."""
    radius = np.asarray(radius, dtype=np.float64)
    if radius.ndim != 2:
        raise ValueError(f"a spread is (H, L) radii, got shape {radius.shape}")
    w = CdrWriter()
    w.uint32(2)
    label = f"spread of plan {plan_id} from {start.sec}.{start.nanosec:09d}"
    for name, size, stride in ((label, radius.shape[0], radius.size), ("point", radius.shape[1], radius.shape[1])):
        w.string(name)
        w.uint32(size)
        w.uint32(stride)
    w.uint32(0)  # data_offset
    w.uint32(radius.size)
    w.float64_block(radius.reshape(-1))
    return w.bytes()


def decode_spread(data: bytes) -> tuple[str, Stamp, np.ndarray]:
    """Bytes of :func:`encode_spread` -> ``(plan id, start stamp, radius (H, L) [m])``."""
    dims, values = decode_float64_multiarray(data)
    match = _SPREAD_LABEL.fullmatch(dims[0][0]) if len(dims) == 2 else None
    if match is None or values.size != dims[0][1] * dims[1][1]:
        raise ValueError("not a forecast spread (label 'spread of plan <id> from <sec>.<nanosec>', layout [H, L])")
    return match.group(1), Stamp(int(match.group(2)), int(match.group(3))), values.reshape(dims[0][1], dims[1][1])


# ------------------------------------------------------------------ MultiDOFJointTrajectory
def joint_names(n_points: int) -> list[str]:
    return [f"segment_{i}" for i in range(n_points)]


def write_forecast(
    w: CdrWriter,
    positions: np.ndarray,
    orientations: np.ndarray | None = None,
    stamp: Stamp = Stamp(),
    frame_id: str = "world",
    step_s: float = 1.0,
) -> CdrWriter:
    """Forecast ``positions (H, L, 3)`` [m] (and ``orientations (H, L, 4)``) -> a
    MultiDOFJointTrajectory into ``w``: joints ``segment_0..``, point k at
    ``time_from_start = (k+1) step_s``, no velocities or accelerations."""
    poses = _poses(positions, orientations)
    if poses.ndim != 3:
        raise ValueError(f"a forecast is (H, L, 3) positions, got {np.shape(positions)}")
    horizon, n_points = poses.shape[:2]
    _write_header(w, stamp, frame_id)
    w.uint32(n_points)
    for name in joint_names(n_points):
        w.string(name)
    w.uint32(horizon)
    for k in range(horizon):
        w.uint32(n_points)
        w.float64_block(poses[k])
        w.uint32(0)  # velocities
        w.uint32(0)  # accelerations
        t = Stamp.from_seconds((k + 1) * step_s)
        w.int32(t.sec)
        w.uint32(t.nanosec)
    return w


def encode_forecast(
    positions: np.ndarray,
    orientations: np.ndarray | None = None,
    stamp: Stamp = Stamp(),
    frame_id: str = "world",
    step_s: float = 1.0,
) -> bytes:
    """MultiDOFJointTrajectory CDR bytes of a forecast (see :func:`write_forecast`)."""
    return write_forecast(CdrWriter(), positions, orientations, stamp, frame_id, step_s).bytes()


@dataclasses.dataclass(frozen=True)
class ForecastData:
    stamp: Stamp
    frame_id: str
    joint_names: list[str]
    positions: np.ndarray
    """``(H, L, 3)`` [m]"""
    orientations: np.ndarray
    """``(H, L, 4)`` (x, y, z, w)"""
    times_s: np.ndarray
    """``(H,)`` time_from_start [s]"""


def decode_forecast(data: bytes) -> ForecastData:
    """MultiDOFJointTrajectory CDR bytes -> arrays (velocities/accelerations must be empty)."""
    r = CdrReader(data)
    stamp, frame_id = _read_header(r)
    names = [r.string() for _ in range(r.sequence_length(5))]
    horizon = r.sequence_length(20)
    poses, times = [], []
    for _ in range(horizon):
        n = r.sequence_length(56)
        poses.append(r.float64_block(7 * n).reshape(n, 7))
        if r.uint32() or r.uint32():
            raise ValueError("forecast points with velocities or accelerations are not supported")
        sec = r.int32()
        times.append(sec + 1e-9 * r.uint32())
    if len({len(p) for p in poses}) > 1:
        raise ValueError("forecast points hold different numbers of transforms")
    stacked = np.stack(poses) if poses else np.zeros((0, len(names), 7))
    return ForecastData(stamp, frame_id, names, stacked[..., :3], stacked[..., 3:], np.array(times))


# ------------------------------------------------------------------ MarkerArray (line strips, bands)
MARKER_LINE_STRIP, MARKER_TRIANGLE_LIST, MARKER_ADD, MARKER_DELETEALL = 4, 11, 0, 3
"""visualization_msgs/Marker ``type`` and ``action`` values used here."""


def _write_marker(
    w: CdrWriter,
    stamp: Stamp,
    frame_id: str,
    ns: str,
    marker_id: int,
    action: int,
    points: np.ndarray,
    color: tuple[float, float, float, float],
    width_m: float,
    marker_type: int = MARKER_LINE_STRIP,
) -> None:
    """One visualization_msgs/Marker (Jazzy layout): a LINE_STRIP through ``points (n, 3)``,
    ``width_m`` wide, or a TRIANGLE_LIST of them (three points a triangle, unit scale)."""
    _write_header(w, stamp, frame_id)
    w.string(ns)
    w.int32(marker_id)
    w.int32(marker_type)
    w.int32(action)
    w.float64_block([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])  # pose: identity
    w.float64_block([width_m, 0.0, 0.0] if marker_type == MARKER_LINE_STRIP else [1.0, 1.0, 1.0])  # scale
    w.float32_block(color)
    w.int32(0)  # lifetime: forever
    w.uint32(0)
    w.uint8(0)  # frame_locked
    w.uint32(len(points))
    w.float64_block(points)
    w.uint32(0)  # colors
    w.string("")  # texture_resource
    _write_header(w, Stamp(), "")  # texture: sensor_msgs/CompressedImage
    w.string("")  # texture.format
    w.uint32(0)  # texture.data
    w.uint32(0)  # uv_coordinates
    w.string("")  # text
    w.string("")  # mesh_resource
    w.string("")  # mesh_file.filename
    w.uint32(0)  # mesh_file.data
    w.uint8(0)  # mesh_use_embedded_materials


def write_forecast_markers(
    w: CdrWriter,
    positions: np.ndarray,
    stamp: Stamp = Stamp(),
    frame_id: str = "world",
    ns: str = "rope_forecast",
) -> CdrWriter:
    """Forecast ``positions (H, L, 3)`` [m] -> a visualization_msgs/MarkerArray into ``w``: a
    DELETEALL (so a shorter forecast leaves none of the previous one's strips), then one
    LINE_STRIP per step (id k), 4 mm wide, red fading to blue."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[-1] != 3:
        raise ValueError(f"a forecast is (H, L, 3) positions, got {positions.shape}")
    horizon = len(positions)
    w.uint32(horizon + 1)
    _write_marker(w, stamp, frame_id, ns, 0, MARKER_DELETEALL, np.zeros((0, 3)), (0.0, 0.0, 0.0, 0.0), 0.0)
    for k, rope in enumerate(positions):
        fade = k / max(1, horizon - 1)
        _write_marker(w, stamp, frame_id, ns, k, MARKER_ADD, rope, (1.0 - fade, 0.2, fade, 0.8), 0.004)
    return w


def encode_forecast_markers(
    positions: np.ndarray, stamp: Stamp = Stamp(), frame_id: str = "world", ns: str = "rope_forecast"
) -> bytes:
    """MarkerArray CDR bytes of a forecast (see :func:`write_forecast_markers`)."""
    return write_forecast_markers(CdrWriter(), positions, stamp, frame_id, ns).bytes()


def write_band_markers(
    w: CdrWriter,
    bands: dict[int, np.ndarray],
    horizon: int,
    stamp: Stamp = Stamp(),
    frame_id: str = "world",
    ns: str = "rope_forecast_spread",
) -> CdrWriter:
    """A forecast's spread bands for RViz, a visualization_msgs/MarkerArray into ``w``: a
    DELETEALL, then per forecast step k of ``bands`` (id k) a translucent TRIANGLE_LIST of its
    triangles ``(3n, 3)`` [m] (:func:`ropedreamer_core.uncertainty.spread_bands`), red fading to
    blue over the ``horizon`` steps as the forecast's line strips do."""
    w.uint32(len(bands) + 1)
    _write_marker(w, stamp, frame_id, ns, 0, MARKER_DELETEALL, np.zeros((0, 3)), (0.0, 0.0, 0.0, 0.0), 0.0)
    for k, triangles in sorted(bands.items()):
        fade = k / max(1, horizon - 1)
        triangles = np.asarray(triangles, dtype=np.float64)
        _write_marker(
            w, stamp, frame_id, ns, k, MARKER_ADD, triangles, (1.0 - fade, 0.2, fade, 0.3), 0.0, MARKER_TRIANGLE_LIST
        )
    return w


def encode_band_markers(
    bands: dict[int, np.ndarray], horizon: int, stamp: Stamp = Stamp(), frame_id: str = "world"
) -> bytes:
    """MarkerArray CDR bytes of a forecast's spread bands (see :func:`write_band_markers`)."""
    return write_band_markers(CdrWriter(), bands, horizon, stamp, frame_id).bytes()


def encode_plan_markers(
    goal: np.ndarray, expected: np.ndarray, stamp: Stamp = Stamp(), frame_id: str = "world"
) -> bytes:
    """MarkerArray CDR bytes for a planner: a DELETEALL, the ``goal (L, 3)`` [m] as a green line
    strip (id 0) and the rope the plan is ``expected (L, 3)`` to reach as an orange one (id 1)."""
    w = CdrWriter()
    w.uint32(3)
    ns = "rope_plan"
    _write_marker(w, stamp, frame_id, ns, 0, MARKER_DELETEALL, np.zeros((0, 3)), (0.0, 0.0, 0.0, 0.0), 0.0)
    _write_marker(w, stamp, frame_id, ns, 0, MARKER_ADD, np.asarray(goal, float), (0.1, 0.8, 0.1, 0.9), 0.005)
    _write_marker(w, stamp, frame_id, ns, 1, MARKER_ADD, np.asarray(expected, float), (1.0, 0.5, 0.0, 0.8), 0.004)
    return w.bytes()
