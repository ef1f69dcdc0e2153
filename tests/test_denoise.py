"""Smoothing noisy observed ropes: exact chains untouched, noise estimated and reduced, and the
model's ropes fitted by exact chains."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropedreamer_core import denoise
from ropedreamer_core.denoise import fit_chains, noise_estimate_m, smooth_ropes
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
    assert torch.equal(fit_chains(ropes, 0.01), ropes)
    assert torch.equal(fit_chains(ropes.float(), 0.01), ropes.float())


@pytest.mark.parametrize(
    "sigma_mm, low, high, gain", [(1.0, 0.8, 1.2, 1.8), (2.0, 0.8, 1.2, 2.1), (5.0, 0.7, 1.1, 2.35)]
)
def test_noise_is_estimated_and_smoothed_away(ropes, sigma_mm, low, high, gain):
    noisy = _noisy(ropes, sigma_mm)
    estimate_mm = 1e3 * float(noise_estimate_m(noisy).mean())
    assert low * sigma_mm <= estimate_mm <= high * sigma_mm
    raw, smoothed = _rmse_mm(noisy, ropes), _rmse_mm(smooth_ropes(noisy), ropes)
    assert smoothed * gain <= raw  # measured 2.0x, 2.3x, 2.5x (1.6x, 2.0x, 2.2x with a λ per mm² of noise)


def test_the_cross_validated_lambda_is_the_grids_least_score_and_grows_with_the_noise(ropes):
    rope = ropes[-1:]
    chosen = []
    for sigma_mm in (0.5, 2.0, 5.0):
        noisy = _noisy(rope, sigma_mm)
        n = noisy.shape[-2]
        penalty = torch.diff(torch.eye(n, dtype=torch.float64), n=2, dim=0)
        penalty = penalty.T @ penalty
        scores = []
        for lam in denoise.GCV_LAMBDAS:  # the score from the hat matrix itself
            hat = torch.linalg.inv(torch.eye(n, dtype=torch.float64) + lam * penalty)
            residual = (noisy[0] - hat @ noisy[0]).square().sum() / (3 * n)
            scores.append(float(residual / (1.0 - torch.trace(hat) / n) ** 2))
        lam = float(denoise.gcv_lambdas(noisy)[0])
        assert lam == float(denoise.GCV_LAMBDAS[int(np.argmin(scores))])
        chosen.append(lam)
    assert chosen[0] < chosen[1] < chosen[2]


@pytest.mark.parametrize("sigma_mm, gain", [(1.0, 1.05), (2.0, 1.1), (5.0, 1.12)])
def test_the_chain_fit_gives_exact_chains_nearer_the_rope_than_the_free_smoother(ropes, sigma_mm, gain):
    noisy = _noisy(ropes, sigma_mm)
    fitted = fit_chains(noisy, 0.01)
    links = torch.linalg.vector_norm(fitted.diff(dim=-2), dim=-1)
    torch.testing.assert_close(links, torch.full_like(links, 0.01), rtol=1e-9, atol=0.0)
    assert _rmse_mm(fitted, ropes) * gain <= _rmse_mm(smooth_ropes(noisy), ropes)  # measured 1.08x, 1.14x, 1.18x
    assert torch.equal(fit_chains(fitted, 0.01), fitted)  # an exact chain is left alone


def test_the_chain_fit_reaches_the_minimum_of_its_objective(ropes, monkeypatch):
    """Run long enough, the fit is where the objective's gradient over every chain of that link
    length is zero; CHAIN_ITERATIONS steps come within 0.1% of that minimum and 0.2 mm of its points."""
    noisy = _noisy(ropes[:4], 5.0, seed=2)
    lam = denoise.CHAIN_SMOOTHING_PER_MM2 * (1e3 * noise_estimate_m(noisy)) ** 2

    def objective(fitted: torch.Tensor) -> tuple[torch.Tensor, float]:
        links = (fitted.diff(dim=-2) / 0.01).requires_grad_(True)
        origin = (fitted[:, 0] / 0.01).requires_grad_(True)
        unit = torch.nn.functional.normalize(links, dim=-1)
        chain = torch.cat([origin[:, None], origin[:, None] + unit.cumsum(1)], dim=1)
        value = ((chain - noisy / 0.01) ** 2).sum((1, 2)) + lam * (unit.diff(dim=1) ** 2).sum((1, 2))
        gradient = torch.autograd.grad(value.sum(), [origin, links])
        return value.detach(), max(float(g.abs().max()) for g in gradient)

    fitted = fit_chains(noisy, 0.01)
    monkeypatch.setattr(denoise, "CHAIN_ITERATIONS", 30)
    converged = fit_chains(noisy, 0.01)
    (value, _), (minimum, gradient) = objective(fitted), objective(converged)
    assert gradient < 1e-6 * float(minimum.min())  # measured 4e-6 against ~45
    assert bool((value <= 1.001 * minimum).all())
    assert 1e3 * float((fitted - converged).norm(dim=-1).max()) < 0.2  # measured 0.15 mm


def test_a_gauss_newton_step_is_the_one_the_dense_jacobian_gives(monkeypatch):
    """The structured normal equations against autograd: one step from a start chain equals
    the least-squares step of the full residual (points and bends) in the links' tangent planes."""
    generator = torch.Generator().manual_seed(5)
    n, lam = 8, torch.tensor([0.7, 3.0], dtype=torch.float64)
    bends = torch.cumsum(0.3 * torch.randn(2, n - 1, generator=generator, dtype=torch.float64), dim=1)
    links = torch.stack([bends.cos(), bends.sin(), 0.2 * torch.ones_like(bends)], dim=-1)
    start = torch.cat(
        [torch.zeros(2, 1, 3, dtype=torch.float64), torch.nn.functional.normalize(links, dim=-1).cumsum(1)], 1
    )
    observed = start + 0.2 * torch.randn(2, n, 3, generator=generator, dtype=torch.float64)
    monkeypatch.setattr(denoise, "CHAIN_ITERATIONS", 1)
    stepped = denoise._gauss_newton_chains(observed, start, lam)
    for b in range(2):
        first = torch.nn.functional.normalize(start[b].diff(dim=0), dim=-1)  # (L-1, 3)
        planes = torch.linalg.svd(first[:, None, :], full_matrices=True).Vh[:, 1:, :]  # (L-1, 2, 3), ⟂ each link

        def chain(theta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            turned = torch.nn.functional.normalize(first + (theta[3:].reshape(n - 1, 1, 2) @ planes)[:, 0], dim=-1)
            origin = start[b, 0] + theta[:3]
            return torch.cat([origin[None], origin[None] + turned.cumsum(0)]), turned

        def residual(theta: torch.Tensor) -> torch.Tensor:
            points, turned = chain(theta)
            return torch.cat([(points - observed[b]).flatten(), lam[b].sqrt() * turned.diff(dim=0).flatten()])

        zero = torch.zeros(3 + 2 * (n - 1), dtype=torch.float64)
        jacobian = torch.autograd.functional.jacobian(residual, zero)
        step = torch.linalg.lstsq(jacobian, -residual(zero)[:, None]).solution[:, 0]
        torch.testing.assert_close(stepped[b], chain(step)[0], rtol=0.0, atol=1e-10)


def test_batches_smooth_each_rope_on_its_own(ropes):
    mixed = torch.stack([ropes[0], _noisy(ropes[1:2], 2.0)[0], _noisy(ropes[2:3], 5.0, seed=1)[0]])
    for smooth in (smooth_ropes, lambda points: fit_chains(points, 0.01)):
        together = smooth(mixed.reshape(1, 3, 70, 3)).reshape(3, 70, 3)
        alone = torch.stack([smooth(rope[None])[0] for rope in mixed])
        assert torch.allclose(together, alone, atol=1e-12)
        assert torch.equal(together[0], ropes[0])


def test_the_model_input_fits_chains_to_noisy_ropes_unless_told_not_to(ropes):
    config = model_config("rssm-tiny", n_segments=70)
    normalizer = Normalizer.isotropic(config.state_dim, 0.05)
    window = ropes[None, :5].float()
    noisy = _noisy(ropes[:5], 2.0)[None].float()
    still = torch.zeros(1, 4, 3)
    on, off = ModelIO(config, normalizer), ModelIO(config, normalizer, denoise=False)
    assert torch.equal(on.encode(window, still)[0], off.encode(window, still)[0])
    assert not torch.allclose(on.encode(noisy, still)[0], off.encode(noisy, still)[0])
    assert torch.allclose(on.encode(noisy, still)[0], off.encode(fit_chains(noisy, 0.01), still)[0])


def test_a_rope_with_5_mm_of_noise_is_resampled_not_refused(ropes):
    """The noise made the polyline ~60% longer than the rope, past the length check."""
    noisy = _noisy(ropes, 5.0).numpy()
    assert np.linalg.norm(np.diff(noisy[0], axis=0), axis=1).sum() > 1.4 * 0.69
    resampled = torch.from_numpy(np.stack([resample_rope(rope, 70, 0.01) for rope in noisy]))
    assert _rmse_mm(resampled, ropes) < 0.75 * _rmse_mm(torch.from_numpy(noisy), ropes)


def test_the_models_own_points_are_fitted_point_for_point_and_other_spacings_are_not(ropes):
    """70 noisy points one link apart are the model's points: resampled, they get the model
    input's chain fit. 70 points spaced from 0.5 to 1.5 link lengths would be put tens of mm off
    by that fit; the residual check sends them through the arc-length resampling instead."""
    noisy = _noisy(ropes[:4], 2.0).numpy()
    for rope in noisy:
        np.testing.assert_array_equal(resample_rope(rope, 70, 0.01), fit_chains(torch.from_numpy(rope), 0.01).numpy())
    along = np.concatenate([[0.0], np.cumsum(np.linspace(0.5, 1.5, 69))])
    along *= 69 / along[-1]  # in link lengths from end 0
    rng = np.random.default_rng(3)
    for clean in ropes[:4].numpy():
        spaced = np.stack([np.interp(along, np.arange(70), clean[:, axis]) for axis in range(3)], axis=1)
        spaced += 1e-3 * rng.standard_normal(spaced.shape)
        resampled = torch.from_numpy(resample_rope(spaced, 70, 0.01))
        fitted = fit_chains(torch.from_numpy(spaced), 0.01)
        truth = torch.from_numpy(clean)[None]
        assert _rmse_mm(resampled[None], truth) < 3.0 < 30.0 < _rmse_mm(fitted[None], truth)  # measured ~1 and ~73 mm


def test_seventy_clean_points_at_another_spacing_become_a_chain_of_the_models_links(ropes):
    """Too clean for the chain fit (no noise in their spacing) but 1.4% too far apart: they are
    resampled by arc length into exact 10 mm links, not passed on as they are."""
    clean = ropes[0].numpy()
    stretched = clean[0] + (clean - clean[0]) * 70 / 69  # the L-link rope of a tracker
    resampled = resample_rope(stretched, 70, 0.01)
    links = np.linalg.norm(np.diff(resampled, axis=0), axis=1)
    np.testing.assert_allclose(links, 0.01, rtol=1e-9)
    assert not np.allclose(resampled, stretched, atol=1e-3)


def test_seventy_noisy_points_that_include_the_far_capsule_end_are_resampled_not_squeezed(ropes):
    """A tracker's 70 points spanning 70 links: fitted point for point, the 70 links would be
    squeezed into 69; they go through the arc-length resampling, which drops the last link."""
    rng = np.random.default_rng(4)
    for clean in ropes[:4].numpy():
        whole = np.concatenate([clean, clean[-1:] + (clean[-1:] - clean[-2:-1])])  # 71 points, 70 links
        along = np.linspace(0.0, 70.0, 70)
        seen = np.stack([np.interp(along, np.arange(71), whole[:, axis]) for axis in range(3)], axis=1)
        seen += 1e-3 * rng.standard_normal(seen.shape)
        resampled = torch.from_numpy(resample_rope(seen, 70, 0.01))[None]
        squeezed = fit_chains(torch.from_numpy(seen), 0.01)[None]
        truth = torch.from_numpy(clean)[None]
        assert _rmse_mm(resampled, truth) < 0.7 * _rmse_mm(
            squeezed, truth
        )  # about 1.7 against 4.2 mm on held-out ropes
