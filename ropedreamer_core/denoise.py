"""Smoothing observed ropes whose points carry sensor noise, before the model sees them.

A rope from the simulator is an exact chain: every link is one link length long. A rope from a
perception system carries noise of a few millimetres, and the model's residual step starts from
the observed rope: unsmoothed, that noise goes straight into the forecast (σ = 5 mm per axis made
the first step 15× worse on the ds2000 test split, ``docs/noise.md``). This module estimates the noise of each rope from
the spread of its point spacing and smooths it by as much:

- noise estimate: points ``p_i = x_i + ε_i`` with ``ε ~ N(0, σ²)`` per axis, equally spaced along
  the rope, give spacings ``|p_{i+1} - p_i|`` whose standard deviation is ``√2 σ`` (for σ well
  below the spacing). An exact chain gives 0 and passes unchanged, bit for bit.
- smoothing: per axis, the Whittaker smoother ``x = argmin |x - p|² + λ |D² x|²`` (``D²`` the
  second difference along the rope), i.e. ``(I + λ D²ᵀD²) x = p``, with
  ``λ = SMOOTHING_PER_MM2 · (σ̂ / 1 mm)²``. The constant was chosen on the ds2000 validation
  split (docs/noise.md); a larger one blurs the rope's real bends, a smaller one leaves noise.

Trackers that space their points unevenly inflate the estimate (more smoothing than needed).
"""

from __future__ import annotations

import math

import torch

NOISE_FLOOR_M = 2e-4
"""Ropes whose estimated noise is below this [m] pass unchanged (exact chains: ~1e-6 m)."""
SMOOTHING_PER_MM2 = 0.4
"""λ of the Whittaker smoother per square millimetre of estimated noise."""


def noise_estimate_m(points: torch.Tensor) -> torch.Tensor:
    """Estimated noise σ [m] per axis of ropes ``(..., N, 3)`` [m] -> ``(...)``."""
    spacing = torch.linalg.vector_norm(points[..., 1:, :] - points[..., :-1, :], dim=-1)
    return spacing.std(dim=-1) / math.sqrt(2.0)


def _second_difference_penalty(n: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """``D²ᵀ D²`` ``(n, n)`` for the second difference ``D²`` of ``n`` points."""
    second = torch.diff(torch.eye(n, dtype=dtype, device=device), n=2, dim=0)
    return second.T @ second


def smooth_ropes(points: torch.Tensor) -> torch.Tensor:
    """Ropes ``(..., N, 3)`` [m] with their sensor noise smoothed (module docstring); ropes with
    an estimated noise under :data:`NOISE_FLOOR_M`, and ropes of fewer than 4 points, are
    returned as they are."""
    n = points.shape[-2]
    if n < 4:
        return points
    flat = points.reshape(-1, n, 3)
    sigma_mm = 1e3 * noise_estimate_m(flat)
    noisy = sigma_mm >= 1e3 * NOISE_FLOOR_M
    if not bool(noisy.any()):
        return points
    work = flat[noisy].double()
    lam = (SMOOTHING_PER_MM2 * sigma_mm[noisy].double() ** 2).reshape(-1, 1, 1)
    system = torch.eye(n, dtype=work.dtype, device=work.device) + lam * _second_difference_penalty(
        n, work.dtype, work.device
    )
    smoothed = flat.clone()
    smoothed[noisy] = torch.linalg.solve(system, work).to(points.dtype)
    return smoothed.reshape(points.shape)
