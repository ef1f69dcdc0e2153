"""Rope-level forecasting with a trained RSSM: rope points and raw actions in, rope points out.

This is the interface a control loop, the evaluation and the ROS predictor use. It owns the
normalisation and the kinematic chain, so callers never see normalised state vectors.
"""

from __future__ import annotations

import numpy as np
import torch

from ropedreamer_core import kinematics
from ropedreamer_core.models.normalization import Normalizer
from ropedreamer_core.models.rssm import RSSM, Latent


def as_tensor(x, device: torch.device, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x) if not torch.is_tensor(x) else x, dtype=dtype, device=device)


class Forecaster:
    """A trained model with its normalisation, for a rope of ``n_segments`` points.

    Points are ``(..., L, 3)`` [m]; actions ``(..., 3)`` rows ``[segment, dx_m, dy_m]``.
    """

    def __init__(self, model: RSSM, normalizer: Normalizer):
        self.model = model.eval()
        self.device = next(model.parameters()).device
        self.normalizer = normalizer.to(self.device)
        self.n_segments = model.config.n_segments
        self.link_length_m = model.config.link_length_m

    # ------------------------------------------------------------ conversions
    def states_from_points(self, points) -> torch.Tensor:
        """Normalised state vectors ``(..., D)`` of rope points ``(..., L, 3)``."""
        points = as_tensor(points, self.device)
        if points.shape[-2:] != (self.n_segments, 3):
            raise ValueError(f"the model is for ropes of {self.n_segments} points, got points of shape {tuple(points.shape)}")
        return self.normalizer.normalize_state(kinematics.encode(points))

    def points_from_states(self, states: torch.Tensor) -> torch.Tensor:
        """Rope points ``(..., L, 3)`` [m] of normalised state vectors ``(..., D)``."""
        return kinematics.decode(self.normalizer.denormalize_state(states), self.link_length_m)

    def normalize_actions(self, actions) -> torch.Tensor:
        """``(..., 3)`` raw actions -> model actions (segment kept, displacement normalised)."""
        actions = as_tensor(actions, self.device)
        if actions.shape[-1] != 3:
            raise ValueError(f"actions must be rows [segment, dx, dy], got shape {tuple(actions.shape)}")
        segment = actions[..., :1]
        if bool(((segment < 0) | (segment >= self.n_segments) | (segment != segment.round())).any()):
            raise ValueError(f"segment indices must be integers in [0, {self.n_segments - 1}]")
        return torch.cat([segment, self.normalizer.normalize_displacement(actions[..., 1:])], dim=-1)

    # -------------------------------------------------------------- forecasts
    @torch.no_grad()
    def observe(self, points, actions) -> Latent:
        """Warm-up: filter ``points (B, W, L, 3)`` and the ``actions (B, W-1, 3)`` between them
        into the latent state at the last observed step."""
        return self.model.observe(self.states_from_points(points), self.normalize_actions(actions)).last()

    @torch.no_grad()
    def forecast(self, latent: Latent, plan, decode: bool = True) -> torch.Tensor:
        """Open-loop forecast of ``plan (B, H, 3)`` from ``latent``: points ``(B, H, L, 3)`` [m]
        (normalised state vectors ``(B, H, D)`` with ``decode=False``)."""
        states = self.model.rollout(latent, self.normalize_actions(plan))
        return self.points_from_states(states) if decode else states

    @torch.no_grad()
    def forecast_poses(self, latent: Latent, plan) -> tuple[torch.Tensor, torch.Tensor]:
        """Forecast points ``(B, H, L, 3)`` [m] and orientations ``(B, H, L, 4)`` (w, x, y, z):
        point i carries the frame of the link from point i to i+1 (the last point the last link's)."""
        states = self.model.rollout(latent, self.normalize_actions(plan))
        points, frames = kinematics.decode_with_frames(self.normalizer.denormalize_state(states), self.link_length_m)
        return points, torch.cat([frames, frames[..., -1:, :]], dim=-2)

    def predict(self, points, actions, plan) -> torch.Tensor:
        """:meth:`observe` the warm-up history, then :meth:`forecast` ``plan`` after it.

        The first planned action is the one applied to the last observed state.
        """
        return self.forecast(self.observe(points, actions), plan)
