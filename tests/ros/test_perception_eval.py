"""``perception_eval``: the installed predictor fed as a robot feeds it (a tracker's frames, bare
actions, trajectories back to back), each forecast scored against the recorded ropes."""

from __future__ import annotations

import json
import os
import subprocess

import numpy as np


def _run(ros_install, checkpoint, data, out, *extra: str) -> subprocess.CompletedProcess:
    site = next((ros_install / "ropedreamer_ros" / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]))
    executable = ros_install / "ropedreamer_ros" / "lib" / "ropedreamer_ros" / "perception_eval"
    args = [str(executable), "--data", str(data), "--split", "all", "--trajectories", "2"]
    args += ["--checkpoint", str(checkpoint), "--horizon", "10", "--stride", "5", "--out", str(out), *extra]
    args += ["--domain-id", os.environ["ROS_DOMAIN_ID"]]  # the test's own
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=240)


def test_exact_ropes_over_ros_forecast_exactly_as_in_process(ros_install, checkpoint, tiny_dataset_dir, tmp_path):
    exact = ("--points", "10", "--sigma-mm", "0", "--flip", "0")  # the model's own points, as recorded
    result = _run(ros_install, checkpoint, tiny_dataset_dir, tmp_path, *exact)
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads((tmp_path / "perception_eval.json").read_text())
    assert report["counts"]["plans"] == 4 and report["counts"]["forecasts"] == 4  # starts 0 and 5 of 2 trajectories
    rollouts = report["rollouts_rmse_mm"]
    assert rollouts["rows"] == [[0, 0], [0, 5], [1, 0], [1, 5]]
    over_ros, clean = np.array(rollouts["over_ros"]), np.array(rollouts["clean_in_process"])
    assert over_ros.shape == (4, 10) and np.all(over_ros > 0)
    np.testing.assert_allclose(over_ros, clean, atol=1e-3)  # the same windows, the same forecasts
    log = (tmp_path / "predictor.log").read_text()
    assert log.count("history restarted") == 1  # the second trajectory: a new rope, its own history
    assert "Traceback" not in log


def test_a_noisy_sparse_renumbered_tracker_gets_a_forecast_for_every_plan(
    ros_install, checkpoint, tiny_dataset_dir, tmp_path
):
    tracker = ("--points", "6", "--sigma-mm", "1", "--flip", "0.3")
    result = _run(ros_install, checkpoint, tiny_dataset_dir, tmp_path, *tracker)
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads((tmp_path / "perception_eval.json").read_text())
    counts = report["counts"]
    assert counts["flipped_ropes"] > 0 and counts["frames"] == 3 * 2 * 10  # states 0-9 of each, 3 frames each
    assert counts["forecasts"] == counts["plans"] == 4 and counts["missing"] == 0
    over_ros, clean = np.array(report["rmse_mm"]["over_ros"]), np.array(report["rmse_mm"]["clean_in_process"])
    assert np.all(np.isfinite(over_ros)) and not np.allclose(over_ros, clean)  # the tracker's ropes, not the recorded
    assert "| tracker, over ROS | 4 |" in (tmp_path / "perception_eval.md").read_text()
    log = (tmp_path / "predictor.log").read_text()
    assert "ignored" not in log and "Traceback" not in log
