"""Smoothing noisy observed ropes: exact chains untouched, noise estimated and reduced."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropedreamer_core.denoise import noise_estimate_m, smooth_ropes
from ropedreamer_core.models.io import ModelIO
from ropedreamer_core.models.normalization import Normalizer
from ropedreamer_core.models.registry import model_config
from ropedreamer_core.perception import resample_rope


@pytest.fixture(scope="module")
def ropes(short_trajectory):
    """16 settled ropes of the paper's scene (exact 10 mm links), float64."""
    return torch.from_numpy(short_trajectory[1].states.astype(np.float64))


def _rmse_mm(a: torch.Tensor, b: torch.Tensor) -> float:
    return 1e3 * float(((a - b) ** 2).sum(-1).mean(-1).sqrt().mean())


def _noisy(ropes: torch.Tensor, sigma_mm: float, seed: int = 0) -> torch.Tensor:
    noise = torch.from_numpy(np.random.default_rng(seed).standard_normal(tuple(ropes.shape)))
    return ropes + 1e-3 * sigma_mm * noise


def test_exact_chains_pass_bit_for_bit(ropes):
    assert float(noise_estimate_m(ropes).max()) < 1e-7
    assert torch.equal(smooth_ropes(ropes), ropes)
    assert torch.equal(smooth_ropes(ropes.float()), ropes.float())


@pytest.mark.parametrize(
    "sigma_mm, low, high, gain", [(1.0, 0.8, 1.2, 1.5), (2.0, 0.8, 1.2, 1.8), (5.0, 0.7, 1.1, 2.0)]
)
def test_noise_is_estimated_and_smoothed_away(ropes, sigma_mm, low, high, gain):
    noisy = _noisy(ropes, sigma_mm)
    estimate_mm = 1e3 * float(noise_estimate_m(noisy).mean())
    assert low * sigma_mm <= estimate_mm <= high * sigma_mm
    raw, smoothed = _rmse_mm(noisy, ropes), _rmse_mm(smooth_ropes(noisy), ropes)
    assert smoothed * gain <= raw  # measured 1.6x, 2.0x, 2.2x


def test_batches_smooth_each_rope_on_its_own(ropes):
    mixed = torch.stack([ropes[0], _noisy(ropes[1:2], 2.0)[0], _noisy(ropes[2:3], 5.0, seed=1)[0]])
    together = smooth_ropes(mixed.reshape(1, 3, 70, 3)).reshape(3, 70, 3)
    alone = torch.stack([smooth_ropes(rope[None])[0] for rope in mixed])
    assert torch.allclose(together, alone, atol=1e-12)
    assert torch.equal(together[0], ropes[0])


def test_the_model_input_smooths_noisy_ropes_unless_told_not_to(ropes):
    config = model_config("rssm-tiny", n_segments=70)
    normalizer = Normalizer.isotropic(config.state_dim, 0.05)
    window = ropes[None, :5].float()
    noisy = _noisy(ropes[:5], 2.0)[None].float()
    still = torch.zeros(1, 4, 3)
    on, off = ModelIO(config, normalizer), ModelIO(config, normalizer, denoise=False)
    assert torch.equal(on.encode(window, still)[0], off.encode(window, still)[0])
    assert not torch.allclose(on.encode(noisy, still)[0], off.encode(noisy, still)[0])
    assert torch.allclose(on.encode(noisy, still)[0], off.encode(smooth_ropes(noisy), still)[0])


def test_a_rope_with_5_mm_of_noise_is_resampled_not_refused(ropes):
    """The noise made the polyline ~60% longer than the rope, past the length check."""
    noisy = _noisy(ropes, 5.0).numpy()
    assert np.linalg.norm(np.diff(noisy[0], axis=0), axis=1).sum() > 1.4 * 0.69
    resampled = torch.from_numpy(np.stack([resample_rope(rope, 70, 0.01) for rope in noisy]))
    assert _rmse_mm(resampled, ropes) < 0.75 * _rmse_mm(torch.from_numpy(noisy), ropes)
