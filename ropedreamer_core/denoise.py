"""Smoothing observed ropes whose points carry sensor noise, before the model sees them.

A rope from the simulator is an exact chain: every link is one link length long. A rope from a
perception system carries noise of a few millimetres, and the model's residual step starts from
the observed rope: unsmoothed, that noise goes straight into the forecast (σ = 5 mm per axis made
the first step 15× worse, ``docs/noise.md``). This module estimates the noise of each rope from
the spread of its point spacing and smooths it:

- noise estimate: points ``p_i = x_i + ε_i`` with ``ε ~ N(0, σ²)`` per axis, equally spaced along
  the rope, give spacings ``|p_{i+1} - p_i|`` whose standard deviation is ``√2 σ`` (for σ well
  below the spacing). An exact chain gives 0 and passes unchanged, bit for bit.
- :func:`smooth_ropes`, for ropes of any point spacing (a tracker's): per axis, the Whittaker
  smoother ``x = argmin |x - p|² + λ |D² x|²`` (``D²`` the second difference along the rope),
  i.e. ``(I + λ D²ᵀD²) x = p``, with λ chosen per rope by generalised cross-validation
  (:func:`gcv_lambdas`). No noise estimate or spacing enters λ: a constant per mm² of estimated
  noise, chosen for points one link apart, over-smoothed a tracker's sparser points (second
  differences of points h apart grow as h²) and read the chords that cut the rope's bends, and
  uneven spacing, as noise (docs/noise.md).
- :func:`fit_chains`, for ropes of the model's points at its link length (what the model reads):
  the same objective over exact chains only, ``x_i = x_0 + ℓ Σ_{j<i} d_j`` with unit links
  ``d_j``, so ``|D² x|² = ℓ² Σ_j |d_{j+1} - d_j|²``, and ``λ = CHAIN_SMOOTHING_PER_MM2 · (σ̂ / 1 mm)²``.
  Knowing that point i lies i link lengths along the rope removes most of the noise along the
  rope, which the free smoother keeps, and gives the model the exact chain it was trained on
  (the residual step rebuilds its forecast link by link from the held point, so the free
  smoother's uneven links added up along the rope).

Both constants were chosen on tuning data, apart from the held-out figures (docs/noise.md); a
larger one blurs the rope's real bends, a smaller one leaves noise.
"""

from __future__ import annotations

import functools
import math

import torch
import torch.nn.functional as F

NOISE_FLOOR_M = 2e-4
"""Ropes whose estimated noise is below this [m] pass unchanged (exact chains: ~1e-6 m)."""
SMOOTHING_PER_MM2 = 0.4
"""λ of the Whittaker smoother that starts the chain fit, per square millimetre of estimated noise."""
GCV_LAMBDAS = torch.logspace(-4.0, 4.0, 81, dtype=torch.float64)
"""The λ that :func:`gcv_lambdas` chooses from: 10^-4 to 10^4, ten per decade."""
CHAIN_SMOOTHING_PER_MM2 = 0.8
"""λ of the chain fit per square millimetre of estimated noise."""
CHAIN_ITERATIONS = 3
"""Gauss-Newton steps of the chain fit from the Whittaker-smoothed rope: at σ = 5 mm the objective
is then within 0.1% of its minimum and no point more than 0.2 mm from where 30 steps put it."""


def noise_estimate_m(points: torch.Tensor) -> torch.Tensor:
    """Estimated noise σ [m] per axis of ropes ``(..., N, 3)`` [m] -> ``(...)``."""
    spacing = torch.linalg.vector_norm(points[..., 1:, :] - points[..., :-1, :], dim=-1)
    return spacing.std(dim=-1) / math.sqrt(2.0)


def _second_difference_penalty(n: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """``D²ᵀ D²`` ``(n, n)`` for the second difference ``D²`` of ``n`` points."""
    second = torch.diff(torch.eye(n, dtype=dtype, device=device), n=2, dim=0)
    return second.T @ second


@functools.lru_cache(maxsize=16)
def _penalty_eigen(n: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """Eigenvalues ``(n,)`` (clamped at 0) and eigenvectors ``(n, n)`` of ``D²ᵀ D²``, float64: the
    same for every rope of ``n`` points, so worked out once (the front end smooths every frame)."""
    eigenvalues, vectors = torch.linalg.eigh(_second_difference_penalty(n, torch.float64, device))
    return eigenvalues.clamp(min=0.0), vectors


def _whittaker(points: torch.Tensor, lam: torch.Tensor) -> torch.Tensor:
    """Ropes ``(B, N, 3)`` smoothed per axis with ``lam (B,)`` (module docstring)."""
    n = points.shape[-2]
    penalty = _second_difference_penalty(n, points.dtype, points.device)
    system = torch.eye(n, dtype=points.dtype, device=points.device) + lam.reshape(-1, 1, 1) * penalty
    return torch.linalg.solve(system, points)


def _noisy_ropes(points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None:
    """``(flat (B, N, 3), noisy (B,) bool, σ̂ (B,) [mm])`` of ropes ``(..., N, 3)`` [m], or None
    when no rope needs smoothing (fewer than 4 points, or every noise estimate under the floor)."""
    n = points.shape[-2]
    if n < 4:
        return None
    flat = points.reshape(-1, n, 3)
    sigma_mm = 1e3 * noise_estimate_m(flat)
    noisy = sigma_mm >= 1e3 * NOISE_FLOOR_M
    return (flat, noisy, sigma_mm) if bool(noisy.any()) else None


def gcv_lambdas(points: torch.Tensor) -> torch.Tensor:
    """The Whittaker λ of :data:`GCV_LAMBDAS` for each rope ``(B, N, 3)`` [m] -> ``(B,)``: the one
    with the least generalised cross-validation score ``(|x_λ - p|² / 3N) / (1 - tr(H_λ) / N)²``
    (Craven and Wahba, 1979) of the smoothed rope ``x_λ = H_λ p``, one λ for the three axes.

    The score estimates the error of predicting each point from the others: it grows when λ
    leaves noise and when it flattens real bends. With ``D²ᵀD² = V diag(s) Vᵀ``, ``H_λ`` has the
    eigenvalues ``1 / (1 + λ s_i)``, so every λ costs one product."""
    n = points.shape[-2]
    eigenvalues, vectors = _penalty_eigen(n, points.device)
    energy = torch.einsum("ij,bik->bjk", vectors, points.double()).square().sum(-1)  # (B, N) per eigenvector
    lambdas = GCV_LAMBDAS.to(points.device)
    kept = 1.0 / (1.0 + lambdas[:, None] * eigenvalues[None])  # (K, N): H_λ's eigenvalues
    residual = torch.einsum("kn,bn->bk", (1.0 - kept).square(), energy) / (3 * n)
    score = residual / (1.0 - kept.sum(-1) / n).square()[None]
    return lambdas[score.argmin(-1)]


def smooth_ropes(points: torch.Tensor) -> torch.Tensor:
    """Ropes ``(..., N, 3)`` [m] with their sensor noise smoothed by the Whittaker smoother, λ per
    rope by :func:`gcv_lambdas` (module docstring); ropes with an estimated noise under
    :data:`NOISE_FLOOR_M`, and ropes of fewer than 4 points, are returned as they are."""
    found = _noisy_ropes(points)
    if found is None:
        return points
    flat, noisy, _ = found
    smoothed = flat.clone()
    ropes = flat[noisy].double()
    smoothed[noisy] = _whittaker(ropes, gcv_lambdas(ropes)).to(points.dtype)
    return smoothed.reshape(points.shape)


def fit_chains(points: torch.Tensor, link_length_m: float) -> torch.Tensor:
    """Ropes ``(..., L, 3)`` [m] whose points lie one ``link_length_m`` apart along the rope,
    each replaced by the exact chain of that link length that minimises the Whittaker objective
    with λ from :data:`CHAIN_SMOOTHING_PER_MM2` (module docstring): links exactly
    ``link_length_m`` long. Ropes under the noise floor, and ropes of fewer than 4 points, are
    returned as they are."""
    found = _noisy_ropes(points)
    if found is None:
        return points
    flat, noisy, sigma_mm = found
    observed = flat[noisy].double() / link_length_m  # in link lengths from here on
    start = _whittaker(observed, SMOOTHING_PER_MM2 * sigma_mm[noisy].double() ** 2)
    chains = _gauss_newton_chains(observed, start, CHAIN_SMOOTHING_PER_MM2 * sigma_mm[noisy].double() ** 2)
    fitted = flat.clone()
    fitted[noisy] = (link_length_m * chains).to(points.dtype)
    return fitted.reshape(points.shape)


def _chain(origin: torch.Tensor, links: torch.Tensor) -> torch.Tensor:
    """Points ``(B, L, 3)`` of the chain from ``origin (B, 3)`` along ``links (B, L-1, 3)``."""
    return torch.cat([origin[:, None], origin[:, None] + links.cumsum(1)], dim=1)


def _tangent_planes(links: torch.Tensor) -> torch.Tensor:
    """``(..., 3, 2)``: two unit vectors orthogonal to each unit vector of ``links (..., 3)``."""
    up = torch.zeros_like(links)
    up[..., 2] = 1.0
    side = torch.zeros_like(links)
    side[..., 0] = 1.0
    helper = torch.where(links[..., 2:3].abs() < 0.9, up, side)  # not parallel to the link
    first = F.normalize(torch.linalg.cross(links, helper), dim=-1)
    return torch.stack([first, torch.linalg.cross(links, first)], dim=-1)


def _gauss_newton_chains(observed: torch.Tensor, start: torch.Tensor, lam: torch.Tensor) -> torch.Tensor:
    """The chain with unit links nearest ``observed (B, L, 3)`` under the bending weight ``lam (B,)``,
    from the rope ``start (B, L, 3)`` (all in link lengths), by :data:`CHAIN_ITERATIONS`
    Gauss-Newton steps.

    Each step moves the origin ``o`` and turns every link ``d_j`` within its tangent plane
    ``T_j (3, 2)``: point i moves by ``δo + Σ_{j<i} T_j δa_j``. The normal equations are built
    from that structure, not from the Jacobian: the points give ``(L - 1 - max(j, k)) T_jᵀ T_k``
    between links j and k and ``(L - 1 - j) T_j`` between link j and the origin, the bends a
    block-tridiagonal ``λ`` term."""
    batch, n, _ = observed.shape
    dtype, device = observed.dtype, observed.device
    index = torch.arange(n - 1, device=device)
    after = (n - 1 - torch.maximum(index[:, None], index[None])).to(dtype)[None]  # points past links j and k
    after_link = (n - 1 - index).to(dtype)[None]  # points past link j
    bends_at = (index >= 1).to(dtype) + (index <= n - 3).to(dtype)  # bends each link takes part in
    lam = lam.reshape(-1, 1, 1)
    links, origin = F.normalize(start.diff(dim=1), dim=-1), start[:, 0]
    for _ in range(CHAIN_ITERATIONS):
        planes = _tangent_planes(links)  # (B, L-1, 3, 2)
        residual = _chain(origin, links) - observed  # (B, L, 3)
        beyond = residual[:, 1:].flip(1).cumsum(1).flip(1)  # (B, L-1, 3): residuals past link j
        bends = F.pad(links.diff(dim=1), (0, 0, 1, 1))  # (B, L, 3): d_{j+1} - d_j, padded
        pull = beyond + lam * (bends[:, :-1] - bends[:, 1:])
        gradient = torch.cat([residual.sum(1), torch.einsum("bjcm,bjc->bjm", planes, pull).flatten(1)], dim=1)
        cross = torch.einsum("bjcm,bkcn->bjmkn", planes, planes)  # T_jᵀ T_k
        links_block = after[:, :, None, :, None] * cross
        diagonal = cross[:, index, :, index].transpose(0, 1)  # (B, L-1, 2, 2)
        links_block[:, index, :, index] += (lam[..., None] * bends_at[None, :, None, None] * diagonal).transpose(0, 1)
        neighbours = cross[:, index[:-1], :, index[1:]].transpose(0, 1)  # T_jᵀ T_{j+1}
        links_block[:, index[:-1], :, index[1:]] -= (lam[..., None] * neighbours).transpose(0, 1)
        links_block[:, index[1:], :, index[:-1]] -= (lam[..., None] * neighbours.transpose(-1, -2)).transpose(0, 1)
        with_origin = (after_link[:, :, None, None] * planes).transpose(1, 2).reshape(batch, 3, -1)
        normal = torch.cat(
            [
                torch.cat([n * torch.eye(3, dtype=dtype, device=device).expand(batch, 3, 3), with_origin], dim=2),
                torch.cat([with_origin.transpose(1, 2), links_block.reshape(batch, 2 * (n - 1), 2 * (n - 1))], dim=2),
            ],
            dim=1,
        )
        step, failed = torch.linalg.solve_ex(normal, -gradient[..., None])
        step = torch.where(failed.reshape(-1, 1) == 0, step[..., 0], 0.0)  # a degenerate rope keeps its start
        origin = origin + step[:, :3]
        turn = (planes @ step[:, 3:].reshape(batch, n - 1, 2, 1))[..., 0]
        links = F.normalize(links + turn, dim=-1)
    return _chain(origin, links)
