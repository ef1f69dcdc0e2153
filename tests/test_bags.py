"""Bags without ROS: writing, pairing states with executed actions, bag2data, score-bag, bad bags."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from ropedreamer_core.bags.reader import pair_transitions, read_rope_bag
from ropedreamer_core.bags.replay import bags_to_dataset, score_bag
from ropedreamer_core.bags.writer import BagWriter
from ropedreamer_core.cli import main
from ropedreamer_core.data.dataset import load_dataset
from ropedreamer_core.messages.codec import Stamp, encode_action_plan, encode_forecast, encode_pose_array
from ropedreamer_core.sim import RopeSceneConfig, RopeSimulator
from ropedreamer_core.sim.protocol import run_trajectory, sample_trajectory_plan
from ropedreamer_core.training.trainer import TrainConfig, train

MS = 1_000_000


@pytest.fixture(scope="module")
def trajectory():
    """40 held actions of a 10-segment rope: states (41, 10, 3), actions (40, 3)."""
    sim = RopeSimulator(RopeSceneConfig(n_segments=10))
    return run_trajectory(sim, sample_trajectory_plan(np.random.default_rng(2), 10, 40))


def write_recording(path, states, actions, *, swap=(), lose_action=(), forecast_from=None, forecast=None, repeats=2):
    """What the recorder writes: each state republished ``repeats`` times, each executed action
    just before its state (or just after it for indices in ``swap``); actions in ``lose_action``
    are missing."""
    t = 0
    with BagWriter(path) as bag:
        def state(k):
            return encode_pose_array(states[k], stamp=Stamp(100 + k, 0))

        for _ in range(3):
            t += 100 * MS
            bag.write("/rope/state", state(0), t)
        for k, action in enumerate(actions):
            if forecast_from == k:
                bag.write("/rope/action", encode_action_plan(actions[k:]), t + MS)
                bag.write("/rope/forecast", encode_forecast(forecast, stamp=Stamp(100 + k, 0)), t + 2 * MS)
            t += 100 * MS
            executed = encode_action_plan(action[None])
            if k in swap:
                bag.write("/rope/state", state(k + 1), t)
                bag.write("/rope/executed_action", executed, t + 1 * MS)
            else:
                if k not in lose_action:
                    bag.write("/rope/executed_action", executed, t)
                bag.write("/rope/state", state(k + 1), t + 1 * MS)
            for _ in range(repeats):
                t += 100 * MS
                bag.write("/rope/state", state(k + 1), t)


def test_recorded_bag_opens_with_rosbags_and_pairs_back_exactly(trajectory, tmp_path):
    write_recording(tmp_path / "bag", trajectory.states, trajectory.actions, swap={3, 17})
    with AnyReader([tmp_path / "bag"]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/rope/state"] == 3 + 3 * 40 and counts["/rope/executed_action"] == 40
    pairs = pair_transitions(read_rope_bag(tmp_path / "bag"))
    assert pairs.dropped == 0 and len(pairs.runs) == 1
    states, actions, stamps = pairs.runs[0]
    assert np.array_equal(states, trajectory.states) and np.array_equal(actions, trajectory.actions)
    assert stamps[5] == Stamp(105, 0)


def test_a_lost_action_cuts_the_run_and_is_never_mispaired(trajectory, tmp_path):
    write_recording(tmp_path / "bag", trajectory.states, trajectory.actions, lose_action={10})
    pairs = pair_transitions(read_rope_bag(tmp_path / "bag"))
    assert pairs.dropped == 1 and [len(a) for _, a, _ in pairs.runs] == [10, 29]
    assert np.array_equal(pairs.runs[1][0], trajectory.states[11:])
    assert np.array_equal(pairs.runs[1][1], trajectory.actions[11:])
    assert any("0 executed actions" in line for line in pairs.report)


def test_bag2data_writes_a_dataset_that_trains(trajectory, tmp_path):
    write_recording(tmp_path / "bag", trajectory.states, trajectory.actions)
    manifest = bags_to_dataset([tmp_path / "bag"], tmp_path / "data", actions_per_trajectory=12)
    assert manifest["replay"]["trajectories"] == 3 and manifest["rope"] == {"n_segments": 10, "link_length_m": 0.01}
    dataset = load_dataset(tmp_path / "data")
    assert np.array_equal(dataset.states[1], trajectory.states[12:25]) and np.array_equal(dataset.actions[2], trajectory.actions[24:36])
    record = train(tmp_path / "data", tmp_path / "run", TrainConfig(model="rssm-tiny", epochs=2, batch_size=2, window=8, pred_horizon=4))
    assert record["epoch"] == 2 and np.isfinite(record["best_val"])
    with pytest.raises(ValueError, match="no run of 50 consecutive transitions"):
        bags_to_dataset([tmp_path / "bag"], tmp_path / "data50", actions_per_trajectory=50)


def test_score_bag_compares_a_forecast_with_what_followed(trajectory, tmp_path, capsys):
    forecast = trajectory.states[21:31].astype(np.float64).copy()
    forecast[:, :, 0] += 0.002  # 2 mm off everywhere
    write_recording(tmp_path / "bag", trajectory.states, trajectory.actions, forecast_from=20, forecast=forecast)
    assert main(["score-bag", str(tmp_path / "bag"), "--out", str(tmp_path / "score")]) == 0
    assert "1 of 1 forecasts scored" in capsys.readouterr().out
    result = json.loads((tmp_path / "score" / "score.json").read_text())
    assert np.allclose(result["rmse_mm_mean"], 2.0, atol=1e-3) and len(result["rmse_mm_mean"]) == 10
    assert result["topology_accuracy"] == [1.0] * 10
    assert (tmp_path / "score" / "rmse_per_step.png").is_file()


def test_bad_bags_give_one_line_or_read_as_far_as_they_go(trajectory, tmp_path, capsys):
    write_recording(tmp_path / "bag", trajectory.states, trajectory.actions, repeats=120)  # ~3 MB: several 1 MB chunks
    (tmp_path / "notabag").mkdir()
    (tmp_path / "notabag" / "x.mcap").write_bytes(b"hello, not an mcap file")
    with BagWriter(tmp_path / "states_only", {"/rope/state": "geometry_msgs/msg/PoseArray"}) as bag:
        bag.write("/rope/state", encode_pose_array(trajectory.states[0]), 1)
    cut = tmp_path / "killed"
    cut.mkdir()
    mcap = next((tmp_path / "bag").glob("*.mcap"))
    shutil.copy(mcap, cut / mcap.name)
    data = (cut / mcap.name).read_bytes()
    (cut / mcap.name).write_bytes(data[: int(len(data) * 0.6)])  # recorder killed: no summary, no footer

    killed = read_rope_bag(cut)
    assert killed.warnings and "data ends early" in killed.warnings[0]
    assert 0 < len(killed.states) < 3 + 121 * 40
    cases = {
        str(tmp_path / "missing"): "does not exist",
        str(tmp_path / "notabag"): "is not an MCAP file",
        str(tmp_path / "states_only"): "lacks the topic(s) /rope/executed_action",
    }
    for path, message in cases.items():
        assert main(["bag2data", path, "--out", str(tmp_path / "out")]) == 1
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
    assert main(["bag2data", str(cut), "--out", str(tmp_path / "from_killed"), "--actions-per-trajectory", "5"]) == 0
    assert "data ends early" in capsys.readouterr().out
