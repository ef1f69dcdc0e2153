"""``ropedreamer learning-curve``: one run per size on a prefix of the training split, one report, a fit."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from ropedreamer_core.models.checkpoint import load_checkpoint
from ropedreamer_core.pipelines.learning_curve import fit_power_law, run_learning_curve

pytestmark = pytest.mark.slow  # simulation, training or several processes per test (make test-fast leaves them out)


def test_power_law_fit_recovers_its_parameters():
    sizes = np.array([50.0, 100.0, 200.0, 400.0])
    a, b = fit_power_law(sizes, 300.0 * sizes**-0.4)
    assert a == pytest.approx(300.0) and b == pytest.approx(-0.4)


def test_learning_curve_trains_each_size_on_its_prefix_and_fits(curve_dataset_dir, tmp_path):
    settings = dict(window=12, batch_size=2, pred_horizon=4, precision="fp32")
    record = run_learning_curve(
        curve_dataset_dir, tmp_path, (1, 3), model="rssm-res-tiny", epochs=1, extrapolate_to=100, settings=settings
    )
    for n in (1, 3):
        training = load_checkpoint(tmp_path / "runs" / f"n{n}" / "best.pt").training
        assert training["config"]["train_trajectories"] == n and training["config"]["model"] == "rssm-res-tiny"
    assert record["sizes"] == [1, 3] and set(record["curves"]) == {
        "rmse t=1 [mm]",
        "rmse t=10 [mm]",
        "rmse t=50 [mm]",
        "posterior recon t=0 [mm]",
    }
    report = json.loads((tmp_path / "report" / "report.json").read_text())
    first = next(iter(report["models"].values()))
    assert record["curves"]["rmse t=10 [mm]"][0] == first["rmse_mm_mean"][9]
    fit = record["fits"]["rmse t=1 [mm]"]
    values = record["curves"]["rmse t=1 [mm]"]
    assert fit["at_100"] == pytest.approx(values[0] * (values[1] / values[0]) ** (np.log(100) / np.log(3)), rel=1e-6)
    assert (tmp_path / "learning_curve.png").stat().st_size > 0 and "fit a·N^b" in (tmp_path / "curve.md").read_text()
    with pytest.raises(ValueError, match="at least two increasing"):
        run_learning_curve(curve_dataset_dir, tmp_path / "bad", (3, 1))


def test_a_finished_run_of_the_same_recipe_stands_for_its_size_and_another_is_refused(curve_dataset_dir, tmp_path):
    recipe = dict(model="rssm-res-tiny", extrapolate_to=100, settings=dict(window=12, batch_size=2, pred_horizon=4))
    first = run_learning_curve(curve_dataset_dir, tmp_path / "a", (1, 3), epochs=1, **recipe)
    run_3 = str(tmp_path / "a" / "runs" / "n3" / "best.pt")
    again = run_learning_curve(curve_dataset_dir, tmp_path / "b", (1, 3), epochs=1, reuse={3: run_3}, **recipe)
    assert not (tmp_path / "b" / "runs" / "n3").exists()  # not trained again
    assert again["reused"] == {"3": run_3} and again["curves"] == first["curves"]
    # a run saved before a setting existed (here: reverse) is that setting's default
    older = tmp_path / "older.pt"
    payload = torch.load(run_3, weights_only=True)
    del payload["training"]["config"]["reverse"]
    torch.save(payload, older)
    assert (
        run_learning_curve(curve_dataset_dir, tmp_path / "e", (1, 3), epochs=1, reuse={3: str(older)}, **recipe)[
            "curves"
        ]
        == first["curves"]
    )
    with pytest.raises(ValueError, match="train_trajectories 3 instead of 1"):
        run_learning_curve(curve_dataset_dir, tmp_path / "c", (1, 3), epochs=1, reuse={1: run_3}, **recipe)
    with pytest.raises(ValueError, match="epochs 1 instead of 2"):
        run_learning_curve(curve_dataset_dir, tmp_path / "d", (1, 3), epochs=2, reuse={3: run_3}, **recipe)
    assert not (tmp_path / "d" / "runs").exists()  # refused before any training
