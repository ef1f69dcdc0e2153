"""The predictor's forecast spread over real processes: published only when asked, labelled with
its forecast's plan and start state, one radius per step and rope point."""

from __future__ import annotations

import time

import numpy as np
from test_nodes import PLAN, SEGMENTS, Probe

from ropedreamer_core.messages.codec import decode_plan_record, decode_spread
from ropedreamer_core.models.checkpoint import with_calibration
from ropedreamer_core.uncertainty import QUANTILES, Calibration


def test_the_predictor_publishes_each_forecasts_spread_when_asked(start_node, checkpoint, ros_context, tmp_path):
    from std_msgs.msg import Float64MultiArray
    from visualization_msgs.msg import Marker, MarkerArray

    calibrated = tmp_path / "calibrated.pt"
    with_calibration(checkpoint, calibrated, Calibration(QUANTILES, np.full((len(QUANTILES), 10), 2.0)))
    sim = start_node("sim", segments=SEGMENTS, state_rate_hz=5.0, grasp_segment=4)
    predictor = start_node("predictor", checkpoint=str(calibrated), spread_samples=16)
    for node in (sim, predictor):
        node.wait_ready()
    probe = Probe(ros_context)
    spreads, records, bands = [], [], []
    probe.node.create_subscription(MarkerArray, "/rope/forecast/spread/markers", bands.append, 10)
    probe.node.create_subscription(
        Float64MultiArray, "/rope/forecast/spread", lambda b: spreads.append(decode_spread(b)), 10, raw=True
    )
    probe.node.create_subscription(
        Float64MultiArray, "/rope/forecast/plan", lambda b: records.append(decode_plan_record(b)), 10, raw=True
    )
    probe.wait_for_subscribers("/rope/action", 2)  # sim, predictor
    probe.spin_until(lambda: probe.node.count_publishers("/rope/forecast/spread") == 1, what="the spread publisher")
    probe.spin_until(lambda: len(probe.states) >= 2, what="rope states")
    heading = 2.4 * np.arange(PLAN)
    probe.publish_plan(np.column_stack([np.full(PLAN, 4.0), 0.05 * np.cos(heading), 0.05 * np.sin(heading)]).ravel())
    probe.spin_until(
        lambda: probe.node.count_publishers("/rope/forecast/spread/markers") == 1, what="the band publisher"
    )
    probe.spin_until(lambda: spreads and records and probe.forecasts and bands, what="a forecast, its spread, bands")
    plan_id, start, radius = spreads[0]
    assert (plan_id, start) == records[0][:2] and start == probe.forecasts[0][1].stamp
    assert radius.shape == (PLAN, SEGMENTS) and np.isfinite(radius).all() and (radius > 0).all()
    assert len(spreads) == len(probe.forecasts) == 1
    # RViz bands at steps 10 and 20 (0-based 9, 19) of the 20-step plan, after a DELETEALL
    assert [(m.id, m.type, m.action) for m in bands[0].markers] == [
        (0, Marker.LINE_STRIP, Marker.DELETEALL),
        (9, Marker.TRIANGLE_LIST, Marker.ADD),
        (19, Marker.TRIANGLE_LIST, Marker.ADD),
    ]
    forecast = probe.forecasts[0][1].positions
    corners = np.array([[p.x, p.y, p.z] for p in bands[0].markers[2].points]).reshape(SEGMENTS - 1, 6, 3)
    width = np.linalg.norm(corners[:, 0] - corners[:, 1], axis=-1)  # each link's first point, side to side
    np.testing.assert_allclose(width, 2 * radius[19, :-1], rtol=1e-6)
    np.testing.assert_allclose(corners[:, :2].mean(1), forecast[19, :-1], atol=1e-9)  # centred on the forecast
    time.sleep(0.2)
    assert "Traceback" not in predictor.log()


def test_without_spread_samples_the_predictor_has_no_spread_publisher(start_node, checkpoint, ros_context):
    predictor = start_node("predictor", checkpoint=str(checkpoint))
    predictor.wait_ready()
    probe = Probe(ros_context)
    probe.spin_until(lambda: probe.node.count_publishers("/rope/forecast") == 1, what="the forecast publisher")
    assert probe.node.count_publishers("/rope/forecast/spread") == 0
