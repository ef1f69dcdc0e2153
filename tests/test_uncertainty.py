"""Sampled forecasts and their calibration: shapes, seeds, spread statistics, checkpoint round trip."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropedreamer_core.cli import main
from ropedreamer_core.evaluation.metrics import coverage, spearman
from ropedreamer_core.models.checkpoint import CheckpointError, load_checkpoint, save_checkpoint, with_calibration
from ropedreamer_core.models.forecaster import Forecaster
from ropedreamer_core.models.io import ModelIO
from ropedreamer_core.models.normalization import Normalizer
from ropedreamer_core.models.registry import build_model, model_config
from ropedreamer_core.uncertainty import (
    QUANTILES,
    Calibration,
    forecast_radius_m,
    rms_spread_m,
    spread_band,
    spread_bands,
    spread_of,
)


def _forecaster(name: str) -> Forecaster:
    torch.manual_seed(0)
    model = build_model(model_config(name, n_segments=10)).eval()
    return Forecaster(model, ModelIO(model.config, Normalizer.isotropic(model.config.state_dim, 0.05)))


def _window(n_states: int = 5):
    rope = torch.zeros(1, n_states, 10, 3)
    rope[..., 0] = torch.arange(10) * 0.01
    actions = torch.tensor([[4.0, 0.02, 0.01]]).repeat(1, n_states - 1, 1)
    return rope, actions


@pytest.mark.parametrize("name", ["rssm-tiny", "rssm-res-tiny"])
def test_samples_are_drawn_from_the_prior_seeded_and_shaped_batch_major(name):
    forecaster = _forecaster(name)
    rope, actions = _window()
    belief = forecaster.observe(rope.repeat(2, 1, 1, 1), actions.repeat(2, 1, 1))
    plan = torch.tensor([[4.0, 0.03, 0.0]]).repeat(2, 6, 1)
    draw = lambda seed: forecaster.forecast_samples(belief, plan, 5, torch.Generator().manual_seed(seed))  # noqa: E731
    samples = draw(1)
    assert samples.shape == (2, 5, 6, 10, 3)
    assert torch.equal(samples, draw(1)) and not torch.equal(samples, draw(2))
    assert not torch.allclose(samples[0, 0], samples[0, 1])  # each sample draws its own z
    assert not torch.allclose(samples[0], samples[1])  # every rollout of the batch draws its own
    links = torch.linalg.vector_norm(samples[..., 1:, :] - samples[..., :-1, :], dim=-1)
    assert torch.allclose(links, torch.full_like(links, 0.01), atol=1e-5)


@pytest.mark.parametrize("name", ["rssm-det-tiny", "ganet-tiny"])
def test_models_without_a_stochastic_prior_refuse_to_sample(name):
    forecaster = _forecaster(name)
    rope, actions = _window(forecaster.model.config.min_window if name == "ganet-tiny" else 5)
    belief = forecaster.observe(rope, actions)
    assert not forecaster.samples
    with pytest.raises(ValueError, match="has no stochastic prior"):
        forecaster.forecast_samples(belief, torch.tensor([[[4.0, 0.03, 0.0]]]), 4)


def test_radii_of_gaussian_samples_are_their_distance_quantiles_and_calibration_fits_them():
    rng = np.random.default_rng(0)
    sigma = 0.002
    samples = sigma * rng.standard_normal((40, 400, 3, 5, 3))  # (B, n, H, L, 3)
    spread = spread_of(samples)
    # the distance of a 3-D isotropic Gaussian from its centre: median 1.538 sigma, 90% 2.500 sigma
    assert np.median(spread.radius[:, 4]) == pytest.approx(1.538 * sigma, rel=0.05)
    assert np.median(spread.radius[:, 8]) == pytest.approx(2.500 * sigma, rel=0.05)
    assert rms_spread_m(samples).mean() == pytest.approx(np.sqrt(3) * sigma, rel=0.03)
    truth = 2.0 * sigma * rng.standard_normal((40, 3, 5, 3))  # twice as spread as the samples
    raw = coverage(spread.mean, spread.radius, truth)
    assert raw.shape == (9, 3) and raw[8].mean() < 0.5  # overconfident
    calibration = Calibration.fit(spread, truth)
    assert calibration.scale[8].mean() == pytest.approx(2.0, rel=0.15)
    fitted = calibration.apply(spread)
    assert coverage(fitted.mean, fitted.radius, truth)[[4, 8]] == pytest.approx(
        np.array([[0.5] * 3, [0.9] * 3]), abs=0.02
    )
    again = Calibration.from_dict(calibration.to_dict())
    assert again.quantiles == calibration.quantiles and np.allclose(again.scale, calibration.scale, atol=1e-6)


def test_spearman_ranks():
    a = np.arange(20.0)
    assert spearman(a, a**3) == pytest.approx(1.0) and spearman(a, -a) == pytest.approx(-1.0)


def test_a_calibrated_checkpoint_carries_its_calibration_and_a_broken_one_is_refused(tmp_path):
    forecaster = _forecaster("rssm-tiny")
    save_checkpoint(tmp_path / "m.pt", "rssm-tiny", forecaster.model, forecaster.io, {"manifest_hash": "0" * 16}, {})
    assert load_checkpoint(tmp_path / "m.pt").calibration is None
    calibration = Calibration((0.5, 0.9), np.array([[1.5, 2.0], [3.0, 4.0]]))
    with_calibration(tmp_path / "m.pt", tmp_path / "c.pt", calibration)
    loaded = load_checkpoint(tmp_path / "c.pt").calibration
    assert loaded.quantiles == (0.5, 0.9) and np.array_equal(loaded.scale, calibration.scale)
    payload = torch.load(tmp_path / "c.pt", weights_only=True)
    payload["calibration"] = {"quantiles": [0.5], "scale": [[1.0], [2.0]]}
    torch.save(payload, tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match="its calibration is unreadable"):
        load_checkpoint(tmp_path / "bad.pt")


@pytest.mark.slow
def test_calibrate_fits_on_validation_and_evaluate_reports_coverage_before_and_after(
    long_dataset_dir, tmp_path, capsys
):
    from tests.test_report import write_checkpoint

    write_checkpoint(tmp_path / "m.pt", long_dataset_dir)
    args = ["calibrate", "--checkpoint", str(tmp_path / "m.pt"), "--data", str(long_dataset_dir)]
    assert main(args + ["--out", str(tmp_path / "c.pt"), "--split", "test"]) == 1
    assert "not the test split" in capsys.readouterr().err
    assert main(args + ["--out", str(tmp_path / "c.pt"), "--samples", "8"]) == 0
    assert "| calibrated |" in capsys.readouterr().out
    assert load_checkpoint(tmp_path / "c.pt").calibration.scale.shape == (9, 50)
    out = tmp_path / "report"
    assert (
        main(
            [
                "evaluate",
                "--data",
                str(long_dataset_dir),
                "--checkpoints",
                str(tmp_path / "c.pt"),
                "--out",
                str(out),
                "--samples",
                "8",
            ]
        )
        == 0
    )
    import json

    record = next(iter(json.loads((out / "report.json").read_text())["models"].values()))["uncertainty"]
    assert record["samples"] == 8 and len(record["coverage"]) == 9 and len(record["coverage_calibrated"][0]) == 50
    assert [p.name for p in out.glob("reliability_*.png")] == [f"reliability_{tmp_path.name}.png"]
    assert [p.name for p in out.glob("spread_band_*.png")] == [f"spread_band_{tmp_path.name}.png"]
    assert "calibrated |" in (out / "report.md").read_text()


def test_the_published_radius_is_the_calibrated_90_percent_radius_and_steps_past_the_fit_take_the_last():
    forecaster = _forecaster("rssm-res-tiny")
    rope, actions = _window()
    belief = forecaster.observe(rope, actions)
    plan = np.tile([4.0, 0.03, 0.0], (6, 1))
    radius = lambda calibration: forecast_radius_m(  # noqa: E731
        forecaster, belief, plan, 8, calibration, generator=torch.Generator().manual_seed(3)
    )
    raw = radius(None)
    assert raw.shape == (6, 10) and (np.delete(raw, 4, axis=1) > 0).all()
    assert (raw[:, 4] == 0).all()  # the held point goes where the action puts it, in every sample
    scale = np.ones((len(QUANTILES), 4))
    scale[QUANTILES.index(0.9)] = [2.0, 3.0, 4.0, 5.0]  # fitted over 4 steps, the plan has 6
    calibrated = radius(Calibration(QUANTILES, scale))
    np.testing.assert_allclose(calibrated, raw * np.array([2.0, 3.0, 4.0, 5.0, 5.0, 5.0])[:, None], rtol=1e-6)
    with pytest.raises(ValueError, match="not one of"):
        forecast_radius_m(forecaster, belief, plan, 8, None, quantile=0.95)


def test_a_spread_band_lies_its_radius_to_either_side_of_the_rope_in_the_table_plane():
    rope = np.column_stack([0.01 * np.arange(5), np.zeros(5), np.full(5, 0.05)])  # straight along x
    radius = np.array([0.001, 0.002, 0.003, 0.004, 0.005])
    triangles = spread_band(rope, radius).reshape(4, 6, 3)  # two triangles per link
    left, right = triangles[:, 0], triangles[:, 1]  # each link's first corners: its start point's sides
    np.testing.assert_allclose(left, rope[:4] + np.column_stack([np.zeros(4), radius[:4], np.zeros(4)]))
    np.testing.assert_allclose(right, rope[:4] - np.column_stack([np.zeros(4), radius[:4], np.zeros(4)]))
    turned = rope[:, [1, 0, 2]]  # the same rope along y: the band turns with it
    np.testing.assert_allclose(np.abs(spread_band(turned, radius)[0] - turned[0]), [0.001, 0.0, 0.0], atol=1e-12)
    bands = spread_bands(np.repeat(rope[None], 23, 0), np.repeat(radius[None], 23, 0))
    assert sorted(bands) == [9, 19, 22]  # every 10th step and the last
    with pytest.raises(ValueError, match="radii"):
        spread_bands(np.repeat(rope[None], 3, 0), radius)
