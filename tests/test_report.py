"""``ropedreamer evaluate``: report contents, topology matching, refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from ropedreamer_core.cli import main
from ropedreamer_core.data.dataset import load_dataset
from ropedreamer_core.evaluation.metrics import rmse_mm, topology_matches
from ropedreamer_core.evaluation.physics import physics_forecasts, scene_of
from ropedreamer_core.evaluation.report import NO_CHANGE, PHYSICS, evaluate
from ropedreamer_core.models.checkpoint import load_checkpoint, save_checkpoint
from ropedreamer_core.models.io import ModelIO
from ropedreamer_core.models.normalization import Normalizer
from ropedreamer_core.models.registry import model_config
from ropedreamer_core.models.rssm import RSSM
from ropedreamer_core.sim import MotionConfig, RopeSceneConfig, RopeSimulator
from ropedreamer_core.training.trainer import Split


def write_checkpoint(path, data_dir, n_segments=10, seed=0):
    """An untrained tiny model (initial weights of ``seed``) with the dataset's own normalisation."""
    torch.manual_seed(seed)
    model = RSSM(model_config("rssm-tiny", n_segments=n_segments)).eval()
    if n_segments == 10:
        split = Split.of(load_dataset(data_dir), "train")
        normalizer = ModelIO.fit(model.config, split.points, split.actions, window=24).normalizer
    else:
        d = model.config.state_dim
        normalizer = Normalizer(torch.zeros(d), torch.ones(d), torch.full((2,), 0.05))
    save_checkpoint(
        path, "rssm-tiny", model, ModelIO(model.config, normalizer), {"manifest_hash": "0" * 16}, {"epoch": 0}
    )


def test_paired_differences_take_their_standard_error_over_trajectories_not_rollouts():
    from ropedreamer_core.evaluation.metrics import paired_difference_mm

    reference = np.zeros((5, 2))
    rmse = np.array([[1.0, 2.0], [3.0, 2.0], [2.0, 2.0], [5.0, 1.0], [7.0, 3.0]])
    groups = np.array([4, 4, 4, 9, 9])  # trajectory means: [2, 2] and [6, 2]
    mean, error = paired_difference_mm(rmse, reference, groups)
    assert mean.tolist() == pytest.approx([4.0, 2.0])  # over trajectory means, not rollouts (3.6 at step 1)
    assert error.tolist() == pytest.approx([np.std([2, 6], ddof=1) / np.sqrt(2), 0.0])  # over trajectory means
    assert np.isnan(paired_difference_mm(rmse[:3], reference[:3], groups[:3])[1]).all()


def test_topology_matches_compare_gauss_codes_state_by_state():
    straight = np.column_stack([np.arange(7.0), np.zeros(7), np.zeros(7)])
    xy = [(0, 0), (2, 0), (3, 1), (2, 2), (1.5, 1), (1.5, -1), (4, -1)]
    loop_over = np.column_stack([xy, [1, 1, 0.5, 0, 0, 0, 0]]).astype(float)
    loop_under = loop_over * [1, 1, -1]
    truth = np.stack([[straight, loop_over, loop_over], [loop_under, straight, loop_over]])
    forecast = np.stack([[straight, loop_over, loop_under], [loop_under, loop_over, straight]])
    assert topology_matches(forecast, truth).tolist() == [[True, True, False], [True, False, False]]


@pytest.mark.slow
def test_evaluate_writes_a_report_for_every_checkpoint(long_dataset_dir, tmp_path, capsys):
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        write_checkpoint(tmp_path / name / "best.pt", long_dataset_dir)
    out = tmp_path / "report"
    args = ["evaluate", "--data", str(long_dataset_dir), "--out", str(out), "--checkpoints"]
    assert main(args + [str(tmp_path / "a" / "best.pt"), str(tmp_path / "b" / "best.pt")]) == 0
    printed = capsys.readouterr().out
    assert "holds 1 rollouts, fewer than the 500" in printed and "| rssm-tiny (a) |" in printed
    report = json.loads((out / "report.json").read_text())
    assert report["rollouts"] == 1 and report["horizon"] == 50
    a, b = report["models"]["rssm-tiny (a)"], report["models"]["rssm-tiny (b)"]
    assert a["rmse_mm_mean"] == b["rmse_mm_mean"]  # the same weights give the same forecasts
    paired = report["paired"]
    assert paired["against"] == "rssm-tiny (a)" and paired["trajectories"] == 1
    assert paired["rows"]["rssm-tiny (b)"] == {"difference_mm": [0.0] * 4, "standard_error_mm": [None] * 4}
    # the one rollout, recomputed: the test trajectory's states 0-4 observed, 5-54 forecast
    states, actions = load_dataset(long_dataset_dir).subset("test")
    forecaster = load_checkpoint(tmp_path / "a" / "best.pt").forecaster()
    latent = forecaster.observe(states[:1, :5], actions[:1, :4])
    forecast = forecaster.forecast(latent, actions[:1, 4:54]).numpy()[0]
    assert np.allclose(a["rmse_mm_mean"], rmse_mm(forecast, states[0, 5:55]), atol=2e-3)
    assert all(0.0 <= x <= 1.0 for x in a["topology_accuracy"])
    assert len(a["link_error_mm_mean"]) == 50 and max(a["link_error_mm_mean"]) < 1e-3  # the chain keeps its links
    still = report["reference"]["no change (last observed state)"]
    assert np.allclose(still["rmse_mm_mean"], rmse_mm(states[0, 4], states[0, 5:55]), atol=2e-3)  # state 4 held
    assert still["rmse_mm_mean"][0] > 5  # the rope does move (about 50 mm at the held point)
    assert "| no change (last observed state) |" in (out / "report.md").read_text()
    assert {p.name for p in out.iterdir()} >= {
        "report.json",
        "report.md",
        "rmse_per_step.png",
        "topology_per_step.png",
        "overlay_t20.png",
    }


def test_the_paired_table_differences_each_model_from_the_first_over_their_trajectories(long_dataset_dir, tmp_path):
    import re

    for name, seed in (("a", 0), ("b", 1)):
        (tmp_path / name).mkdir()
        write_checkpoint(tmp_path / name / "best.pt", long_dataset_dir, seed=seed)
    paths = [str(tmp_path / name / "best.pt") for name in ("a", "b")]
    report = evaluate(long_dataset_dir, paths, tmp_path / "r", split="all")  # 3 trajectories, a rollout each
    a, b = (report["models"][f"rssm-tiny ({name})"]["rmse_mm_mean"] for name in ("a", "b"))
    paired = report["paired"]
    assert paired["against"] == "rssm-tiny (a)" and paired["trajectories"] == 3
    row = paired["rows"]["rssm-tiny (b)"]
    assert row["difference_mm"] == pytest.approx([b[s - 1] - a[s - 1] for s in paired["steps"]], abs=0.01)
    assert all(error > 0 for error in row["standard_error_mm"])
    markdown = (tmp_path / "r" / "report.md").read_text()
    assert "Paired against rssm-tiny (a)" in markdown
    assert re.search(r"\| rssm-tiny \(b\) \| [+-]\d+\.\d ± \d+\.\d \|", markdown)
    with pytest.raises(ValueError, match="is given twice"):
        evaluate(long_dataset_dir, [paths[0], paths[0]], tmp_path / "twice", split="all")


def test_evaluate_refuses_a_checkpoint_for_another_rope(long_dataset_dir, tmp_path, capsys):
    write_checkpoint(tmp_path / "l70.pt", long_dataset_dir, n_segments=70)
    args = [
        "evaluate",
        "--data",
        str(long_dataset_dir),
        "--out",
        str(tmp_path / "r"),
        "--checkpoints",
        str(tmp_path / "l70.pt"),
    ]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "is for a rope of 70 segments of 10 mm, not 10 segments" in err and err.count("\n") == 1


@pytest.mark.slow
def test_the_physics_reference_resimulates_each_rollout_from_its_last_observed_state(long_dataset_dir, tmp_path):
    """The project's own simulator from the recorded state: far closer than holding the state at
    step 1 (the scene is only chaotic over many actions), and refused for data it did not make."""
    write_checkpoint(tmp_path / "m.pt", long_dataset_dir)
    counted = []
    report = evaluate(
        long_dataset_dir,
        [str(tmp_path / "m.pt")],
        tmp_path / "report",
        physics=True,
        physics_progress=lambda done, total: counted.append((done, total)),
    )
    assert counted == [(1, 1)]
    physics, still = report["reference"][PHYSICS], report["reference"][NO_CHANGE]
    assert physics["rollouts"] == 1 and physics["unstable"] == 0 and physics["seconds_per_forecast"] > 0
    assert physics["rmse_mm_mean"][0] < 0.25 * still["rmse_mm_mean"][0]
    assert "| physics (re-simulated from the last observed state) |" in (tmp_path / "report" / "report.md").read_text()
    manifest = json.loads((long_dataset_dir / "manifest.json").read_text())
    del manifest["spec"]["scene"]
    assert scene_of(manifest) is None


def test_physics_forecasts_in_worker_processes_equal_the_serial_ones_and_count_each_rollout():
    """Two worker processes give the serial states, in order; progress counts every rollout."""
    scene, motion = RopeSceneConfig(n_segments=10), MotionConfig()
    sim = RopeSimulator(scene, motion)
    sim.grasp(4)
    start = sim.points()
    plans = np.array([[[4, 0.05, 0.0], [4, 0.0, 0.05]], [[4, -0.05, 0.0], [4, 0.0, -0.05]]])
    starts = np.stack([start, start])
    serial, _, _ = physics_forecasts(scene, motion, starts, plans)
    counted = []
    pooled, seconds, unstable = physics_forecasts(
        scene, motion, starts, plans, workers=2, progress=lambda done, total: counted.append((done, total))
    )
    assert counted == [(1, 2), (2, 2)] and unstable == 0 and seconds > 0
    np.testing.assert_array_equal(pooled, serial)
    assert serial.shape == (2, 2, 10, 3) and np.linalg.norm(serial[0, 0, 4] - serial[1, 0, 4]) > 0.05


@pytest.mark.slow
def test_evaluate_reversed_numbers_every_rope_from_its_other_end(long_dataset_dir, tmp_path):
    """The same rollouts on the renumbered ropes: the "no change" reference recomputed from
    reverse_chain's ropes, and the report says which way round it was read."""
    import torch

    from ropedreamer_core.evaluation.report import evaluate
    from ropedreamer_core.models.frames import reverse_chain

    write_checkpoint(tmp_path / "best.pt", long_dataset_dir)
    reports = {
        way: evaluate(long_dataset_dir, [str(tmp_path / "best.pt")], tmp_path / way, reversed_=way == "reversed")
        for way in ("forward", "reversed")
    }
    states, actions = load_dataset(long_dataset_dir).subset("test")
    turned, _ = reverse_chain(torch.from_numpy(states), torch.from_numpy(actions), torch.ones(len(states), dtype=bool))
    turned = turned.numpy()
    still = {way: r["reference"]["no change (last observed state)"]["rmse_mm_mean"] for way, r in reports.items()}
    assert np.allclose(still["reversed"], rmse_mm(turned[0, 4], turned[0, 5:55]), atol=2e-3)
    assert not np.allclose(still["reversed"], still["forward"], atol=2e-3)  # point 0 moves unlike point L-1's end
    assert reports["reversed"]["reversed"] and not reports["forward"]["reversed"]
    assert "every rope numbered from its other end" in (tmp_path / "reversed" / "report.md").read_text()
    forward, backward = (next(iter(r["models"].values()))["rmse_mm_mean"] for r in reports.values())
    assert forward != backward  # an untrained model is not indifferent to the numbering


@pytest.mark.slow
def test_evaluate_with_noise_levels_tables_each_noisy_rmse_over_the_clean_one(long_dataset_dir, tmp_path):
    from ropedreamer_core.evaluation.report import noisy_copy

    write_checkpoint(tmp_path / "best.pt", long_dataset_dir)
    report = evaluate(long_dataset_dir, [str(tmp_path / "best.pt")], tmp_path / "noise", noise_mm=(2.0, 20.0))
    model = next(iter(report["models"].values()))
    rows = model["noise"]
    assert [row["sigma_mm"] for row in rows] == [2.0, 20.0]
    for row in rows:
        clean = [model["rmse_mm_mean"][s - 1] for s in row["steps"]]
        assert row["ratio"] == pytest.approx([r / c for r, c in zip(row["rmse_mm"], clean)], rel=2e-3)
    assert rows[0]["rmse_mm"] != rows[1]["rmse_mm"] and all(r != 1.0 for r in rows[1]["ratio"])
    text = (tmp_path / "noise" / "report.md").read_text()
    assert "Sensor noise on the warm-up ropes" in text and "| 20 |" in text
    states = load_dataset(long_dataset_dir).states
    noisy = noisy_copy(states, 2.0)
    assert np.array_equal(noisy, noisy_copy(states, 2.0)) and not np.array_equal(noisy, noisy_copy(states, 2.0, seed=1))
    assert 1e3 * float((noisy - states).std()) == pytest.approx(2.0, rel=0.05)
