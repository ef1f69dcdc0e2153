"""The sample bag in bags/: recorded by the node set itself; it replays and scores offline."""

from __future__ import annotations

import json
from pathlib import Path

import mcap.reader
import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from ropedreamer_core.bags.reader import pair_transitions, read_rope_bag
from ropedreamer_core.cli import main
from ropedreamer_core.data.dataset import load_dataset
from ropedreamer_core.evaluation.metrics import rmse_mm

SAMPLE = Path(__file__).resolve().parents[1] / "bags" / "sample_demo"


def test_sample_bag_is_small_and_opens_with_rosbags_and_mcap():
    files = list(SAMPLE.glob("*.mcap"))
    assert len(files) == 1 and files[0].stat().st_size <= 10 * 2**20
    with AnyReader([SAMPLE]) as reader:
        counts = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert counts["/rope/executed_action"] == ("std_msgs/msg/Float64MultiArray", 55)
        assert counts["/rope/action"][1] == 2 and counts["/rope/forecast"][1] == 2
        forecast = next(
            reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages() if c.topic == "/rope/forecast"
        )
        assert len(forecast.points[0].transforms) == 70
    with open(files[0], "rb") as f:
        summary = mcap.reader.make_reader(f).get_summary()
    assert summary.statistics.message_count == sum(n for _, n in counts.values())


def test_sample_bag_pairs_into_one_run_of_55_actions():
    pairs = pair_transitions(read_rope_bag(SAMPLE))
    assert pairs.dropped == 0 and [len(a) for _, a, _ in pairs.runs] == [55]
    states, actions, _ = pairs.runs[0]
    moved = states[1:, int(actions[0, 0]), :2] - states[:-1, int(actions[0, 0]), :2]
    assert np.abs(moved - actions[:, 1:]).max() < 2e-3  # the held segment followed every action


def test_sample_bag_replays_into_a_dataset_and_scores(tmp_path, capsys):
    assert main(["bag2data", str(SAMPLE), "--out", str(tmp_path / "data"), "--actions-per-trajectory", "11"]) == 0
    dataset = load_dataset(tmp_path / "data")
    assert dataset.states.shape == (5, 12, 70, 3) and dataset.n_segments == 70
    assert main(["score-bag", str(SAMPLE), "--out", str(tmp_path / "score")]) == 0
    result = json.loads((tmp_path / "score" / "score.json").read_text())
    assert result["scored"] == 2 and len(result["rmse_mm_mean"]) == 50
    assert (
        result["scored_per_step"][:5] == [2, 2, 2, 2, 2] and result["scored_per_step"][-1] == 1
    )  # the warm-up plan had 5 steps
    # step 1 of each recorded forecast beats holding the state it started from (the bag is fixed data)
    bag = read_rope_bag(SAMPLE)
    states, _, stamps = pair_transitions(bag).runs[0]
    starts = [stamps.index(forecast.stamp) for _, forecast in bag.forecasts]
    step1 = [rmse_mm(forecast.positions[0], states[i + 1]) for (_, forecast), i in zip(bag.forecasts, starts)]
    hold = [rmse_mm(states[i], states[i + 1]) for i in starts]
    assert (
        starts == [0, 5] and np.round(step1, 1).tolist() == [15.2, 26.8] and np.round(hold, 1).tolist() == [26.5, 34.0]
    )
    assert result["rmse_mm_mean"][0] == pytest.approx(np.mean(step1), abs=1e-3)


@pytest.mark.slow
def test_the_shipped_model_fine_tunes_on_a_bag_derived_dataset(tmp_path):
    """``train --init``: the shipped checkpoint onto bag2data output of the sample bag. It starts
    from the shipped weights, so its first validation loss is far below a fresh model's."""
    from ropedreamer_core.bags.replay import bags_to_dataset
    from ropedreamer_core.models.checkpoint import load_checkpoint
    from ropedreamer_core.pretrained import default_checkpoint
    from ropedreamer_core.training.trainer import TrainConfig, train

    bags_to_dataset([SAMPLE], tmp_path / "data", actions_per_trajectory=12)
    shipped = default_checkpoint()
    name = load_checkpoint(shipped).name
    config = TrainConfig(model=name, epochs=1, batch_size=4, window=12, pred_horizon=4, lr=1e-5, init=str(shipped))
    tuned = train(tmp_path / "data", tmp_path / "tuned", config)
    fresh = train(tmp_path / "data", tmp_path / "fresh", TrainConfig(**{**config.__dict__, "init": ""}))
    assert tuned["history"][0]["val_loss"] < 0.5 * fresh["history"][0]["val_loss"]
    assert load_checkpoint(tmp_path / "tuned" / "best.pt").model.config.pred_horizon == 4
