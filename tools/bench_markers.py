"""Forecast markers: CDR bytes straight from the arrays vs rclpy Marker objects, side by side.

``.venv/bin/python tools/bench_markers.py``: builds the 50-step x 70-point MarkerArray both
ways 20 times each (same process, back to back) and prints the mean time of each and the ratio.
"""

from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import Point
from rclpy.serialization import serialize_message
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from ropedreamer_core.messages.codec import Stamp, encode_forecast_markers

REPEATS = 20


def python_markers(points: np.ndarray) -> bytes:
    """The same MarkerArray built the way the predictor built its markers before (Marker objects,
    then rclpy's serializer)."""
    clear = Marker(ns="rope_forecast", type=Marker.LINE_STRIP, action=Marker.DELETEALL)
    clear.header.frame_id = "world"
    clear.pose.orientation.w = 1.0
    markers = [clear]
    for k, rope in enumerate(points):
        m = Marker(ns="rope_forecast", id=k, type=Marker.LINE_STRIP, action=Marker.ADD)
        m.header.frame_id = "world"
        m.pose.orientation.w = 1.0
        m.scale.x = 0.004
        fade = k / max(1, len(points) - 1)
        m.color = ColorRGBA(r=1.0 - fade, g=0.2, b=fade, a=0.8)
        m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in rope]
        markers.append(m)
    return serialize_message(MarkerArray(markers=markers))


def main() -> None:
    points = np.random.default_rng(0).normal(size=(50, 70, 3))
    start = time.perf_counter()
    for _ in range(REPEATS):
        python_markers(points)
    python_ms = 1e3 * (time.perf_counter() - start) / REPEATS
    start = time.perf_counter()
    for _ in range(REPEATS):
        encode_forecast_markers(points, Stamp())
    cdr_ms = 1e3 * (time.perf_counter() - start) / REPEATS
    ratio = python_ms / cdr_ms
    print(f"50 x 70 forecast markers: rclpy objects {python_ms:.2f} ms, CDR bytes {cdr_ms:.2f} ms ({ratio:.0f}x)")


if __name__ == "__main__":
    main()
