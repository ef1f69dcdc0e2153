"""The perception front end: a tracker's rope of N noisy points, any spacing, either numbering,
brought to the model's L points one link length apart."""

from __future__ import annotations

import numpy as np
import pytest

from ropedreamer_core.perception import polyline_length_m, resample_like, resample_rope

L = 70
LINK_M = 0.01


def curve(arc_m: np.ndarray) -> np.ndarray:
    """Points [m] at arc lengths ``arc_m`` along a planar S-shaped curve (unit speed, 5 mm up)."""
    # heading changes smoothly; integrate unit-speed steps finely, then interpolate
    fine = np.linspace(0.0, arc_m.max() + 0.05, 20_001)
    heading = 1.2 * np.sin(fine / 0.12)
    step = np.diff(fine, prepend=0.0)
    xy = np.stack([np.cumsum(np.cos(heading) * step), np.cumsum(np.sin(heading) * step)], axis=1)
    points = np.stack([np.interp(arc_m, fine, xy[:, 0]), np.interp(arc_m, fine, xy[:, 1])], axis=1)
    return np.column_stack([points, np.full(len(arc_m), 0.005)])


TRUTH = curve(LINK_M * np.arange(L))
"""The model's rope of the curve: point i at i link lengths."""


def test_a_sparse_exact_rope_is_resampled_onto_the_models_points():
    tracker = curve(np.linspace(0.0, LINK_M * (L - 1), 36))  # 36 points ~20 mm apart
    rope = resample_rope(tracker, L, LINK_M)
    assert rope.shape == (L, 3)
    assert np.allclose(np.linalg.norm(np.diff(rope, axis=0), axis=1), LINK_M, rtol=1e-9)  # exact links
    error_mm = 1e3 * np.linalg.norm(rope - TRUTH, axis=1)
    assert error_mm.max() < 1.5  # chords of a 20 mm polyline on a curved rope
    assert np.allclose(rope[0], tracker[0])  # point 0 is end 0


def test_noise_of_2_mm_moves_the_points_by_a_few_millimetres():
    rng = np.random.default_rng(0)
    tracker = curve(np.linspace(0.0, LINK_M * (L - 1), 35)) + rng.normal(0.0, 0.002, (35, 3))
    assert polyline_length_m(tracker) > LINK_M * (L - 1)  # noise lengthens the polyline
    rope = resample_rope(tracker, L, LINK_M)
    error_mm = 1e3 * np.sqrt((np.linalg.norm(rope - TRUTH, axis=1) ** 2).mean())
    assert error_mm < 8.0
    assert np.allclose(np.linalg.norm(np.diff(rope, axis=0), axis=1), LINK_M, rtol=1e-9)


def test_a_rope_that_includes_the_far_capsule_end_is_the_same_rope():
    with_end = curve(np.linspace(0.0, LINK_M * L, 50))  # L link lengths: the far end of the last capsule too
    rope = resample_rope(with_end, L, LINK_M)
    assert 1e3 * np.linalg.norm(rope - TRUTH, axis=1).max() < 1.5


def test_repeated_points_are_dropped_and_bad_ropes_refused_in_one_line():
    tracker = curve(np.linspace(0.0, LINK_M * (L - 1), 20))
    doubled = np.repeat(tracker, 2, axis=0)
    assert np.allclose(resample_rope(doubled, L, LINK_M), resample_rope(tracker, L, LINK_M))
    with pytest.raises(ValueError, match="NaN or inf"):
        resample_rope(np.where(np.arange(20)[:, None] == 3, np.nan, tracker), L, LINK_M)
    with pytest.raises(ValueError, match="at least 2 distinct points, got 1"):
        resample_rope(np.repeat(tracker[:1], 5, axis=0), L, LINK_M)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        resample_rope(tracker[0], L, LINK_M)
    short = curve(np.linspace(0.0, 0.4, 20))  # 400 mm of a 690 mm rope
    with pytest.raises(ValueError, match="the rope is 400 mm long, the model's 690 mm"):
        resample_rope(short, L, LINK_M)
    long = curve(np.linspace(0.0, 1.0, 20))
    with pytest.raises(ValueError, match=f"the rope is {1e3 * polyline_length_m(long):.0f} mm long"):
        resample_rope(long, L, LINK_M, length_tolerance=0.2)


def test_a_sparse_noisy_tracker_rope_keeps_its_bends():
    """24 points 30 mm apart along the S-curve with 2 mm of noise per axis, 20 draws: a smoothing
    weight per mm² of noise set for points one link apart flattened the bends (4.4 mm from the
    rope on average); the cross-validated one leaves 2.8 mm."""
    errors = []
    for seed in range(20):
        tracker = curve(np.linspace(0.0, LINK_M * (L - 1), 24))
        tracker += np.random.default_rng(seed).normal(0.0, 0.002, tracker.shape)
        errors.append(1e3 * np.linalg.norm(resample_rope(tracker, L, LINK_M) - TRUTH, axis=1).mean())
    assert np.mean(errors) < 3.3


def test_a_numbering_flip_between_frames_is_detected_and_undone():
    rng = np.random.default_rng(1)
    tracker = curve(np.linspace(0.0, LINK_M * (L - 1), 35))
    first, flipped = resample_like(tracker + rng.normal(0, 0.002, tracker.shape), None, L, LINK_M)
    assert not flipped
    moved = tracker + np.array([0.02, -0.01, 0.0])  # the next settled rope, 22 mm away
    again, flipped = resample_like(moved[::-1] + rng.normal(0, 0.002, tracker.shape), first, L, LINK_M)
    assert flipped
    assert 1e3 * np.linalg.norm(again - (TRUTH + [0.02, -0.01, 0.0]), axis=1).mean() < 8.0
    same, flipped = resample_like(moved, first, L, LINK_M)
    assert not flipped and np.allclose(same, resample_rope(moved, L, LINK_M))


def test_a_rope_far_from_the_last_one_in_both_numberings_keeps_the_trackers_numbering():
    """A reset (or another rope): the distances to the old rope say nothing about the numbering."""
    from ropedreamer_core.perception import NEW_ROPE_DISTANCE_M, PerceptionFrontEnd

    tracker = curve(np.linspace(0.0, LINK_M * (L - 1), 35))
    front = PerceptionFrontEnd(L, LINK_M, settle_frames=1)
    front.add_frame(tracker, "a")
    reset = tracker[::-1] + np.array([0.0, 0.2, 0.0])  # numbered from the far end, 200 mm away
    as_sent = resample_rope(reset, L, LINK_M)
    turned = resample_rope(reset[::-1], L, LINK_M)
    from_old = [np.linalg.norm(rope - front.reference, axis=1).mean() for rope in (as_sent, turned)]
    assert NEW_ROPE_DISTANCE_M < from_old[1] < from_old[0]  # the turned numbering is nearer, yet both are far
    state, _ = front.add_frame(reset, "b")
    assert np.allclose(state, as_sent) and front.flips == 0
    front.action_executed(np.array([0, 0.02, -0.01]))
    moved = reset + np.array([0.02, -0.01, 0.0])  # the next settled rope, numbered from the other end
    state, _ = front.add_frame(moved[::-1], "c")
    assert front.flips == 1 and np.allclose(state, resample_rope(moved, L, LINK_M))
    # without the new-rope rule the reset would have been turned round
    assert resample_like(reset, resample_rope(tracker, L, LINK_M), L, LINK_M)[1]


def test_a_trackers_stream_of_a_simulated_trajectory_pairs_every_step_and_none_wrongly(short_trajectory):
    from ropedreamer_core.evaluation.perception_pairing import replay_trajectory
    from ropedreamer_core.perception import PERCEPTION_HELD_POINT_TOLERANCE_M

    _, trajectory = short_trajectory  # 15 held actions on the paper's 70-segment rope
    states, actions = trajectory.states.astype(float), trajectory.actions.astype(float)
    rng = np.random.default_rng(0)
    counts = replay_trajectory(states, actions, LINK_M, 36, 0.002, 3, PERCEPTION_HELD_POINT_TOLERANCE_M, rng, 0.3)
    assert counts.actions == 15 and counts.mispaired == 0 and counts.steps >= 14
    assert counts.flips_sent > 0 and counts.flips_undone == counts.flips_sent  # every flipped frame turned round
    exact = replay_trajectory(states, actions, LINK_M, 70, 0.0, 1, PERCEPTION_HELD_POINT_TOLERANCE_M, rng)
    assert exact.steps == 15 and exact.dropped == 0
    lossy = replay_trajectory(states, actions, LINK_M, 36, 0.002, 3, PERCEPTION_HELD_POINT_TOLERANCE_M, rng, 0, 0.3)
    assert lossy.lost > 0 and lossy.steps + lossy.lost <= 15 and lossy.mispaired <= lossy.lost


def test_pairing_eval_writes_its_table(tiny_dataset_dir, tmp_path):
    import json

    from ropedreamer_core.cli import main

    out = tmp_path / "pairing"
    assert main(["pairing-eval", "--data", str(tiny_dataset_dir), "--points", "6", "--out", str(out)]) == 0
    report = json.loads((out / "pairing.json").read_text())
    assert [row["sigma_mm"] for row in report["rows"]] == [0.0, 1.0, 2.0]
    assert all(row["actions"] == 20 and row["mispaired"] == 0 for row in report["rows"])  # 1 test trajectory
    assert "| noise [mm] |" in (out / "pairing.md").read_text()


@pytest.mark.slow
def test_forecasts_from_perceived_warm_up_ropes_against_the_recorded_ones(long_dataset_dir, tmp_path):
    from test_report import write_checkpoint

    from ropedreamer_core.data.dataset import load_dataset
    from ropedreamer_core.evaluation.perception_pairing import perceived_forecast_rmse_mm
    from ropedreamer_core.models.checkpoint import load_checkpoint

    write_checkpoint(tmp_path / "tiny.pt", long_dataset_dir)
    forecaster = load_checkpoint(tmp_path / "tiny.pt").forecaster()
    data = load_dataset(long_dataset_dir)
    states, actions = data.states.astype(float), data.actions.astype(float)
    clean = perceived_forecast_rmse_mm(forecaster, states, actions, 6, 0.0, 3, (0, 5), seed=0)
    assert clean.shape == (3 * 2, 50)
    # the clean reference is the forecast from the recorded window itself
    belief = forecaster.observe(states[1:2, 5:10], actions[1:2, 5:9])
    predicted = forecaster.forecast_poses(belief, actions[1:2, 9:59])[0][0].numpy()
    reference = 1e3 * np.sqrt(((predicted - states[1, 10:60]) ** 2).sum(-1).mean(-1))
    np.testing.assert_allclose(clean[3], reference, rtol=1e-5)
    perceived = perceived_forecast_rmse_mm(forecaster, states, actions, 6, 0.001, 3, (0, 5), seed=0)
    assert perceived.shape == clean.shape and np.isfinite(perceived).all()
    assert not np.allclose(perceived, clean)  # the perceived warm-up ropes are not the recorded ones
