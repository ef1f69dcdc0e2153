"""The one owner of a model's input and output: window frame, representation, normalisation and
link length.

The trainer and the :class:`~ropedreamer_core.models.forecaster.Forecaster` both go through a
:class:`ModelIO`, and a checkpoint stores what rebuilds it (the model config and the normaliser),
so a model is fed at inference exactly as it was in training.

Shapes: points ``(B, W, L, 3)`` [m] in the world frame, actions ``(B, W-1, 3)`` rows
``[segment, dx_m, dy_m]``; model side: normalised state vectors ``(B, W, D)`` and normalised
actions ``(B, W-1, 3)`` in the window frame of each window's first state.

Observed ropes with sensor noise are replaced by the nearest smooth exact chain before anything else
(:func:`~ropedreamer_core.denoise.fit_chains`): exact chains, as the simulator and the perception
front end's resampler give them, pass unchanged.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ropedreamer_core import kinematics
from ropedreamer_core.denoise import fit_chains
from ropedreamer_core.models.base import ErrorFn, ModelConfig, state_error
from ropedreamer_core.models.frames import (
    WindowFrame,
    actions_to_frame,
    points_from_frame,
    points_to_frame,
    window_frame,
)
from ropedreamer_core.models.normalization import Normalizer
from ropedreamer_core.models.representation import to_points, to_poses, to_vectors


def as_tensor(x, device: torch.device, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    return torch.as_tensor(x, dtype=dtype, device=device)


class ModelIO:
    """World rope points and raw actions <-> what a model of ``config`` sees.

    ``denoise``: fit smooth exact chains to noisy observed ropes
    (:func:`~ropedreamer_core.denoise.fit_chains`); off only to measure what that gains."""

    def __init__(self, config: ModelConfig, normalizer: Normalizer, denoise: bool = True):
        if normalizer.state_mean.shape != (config.state_dim,):
            raise ValueError(
                f"normalisation statistics of size {tuple(normalizer.state_mean.shape)} do not fit "
                f"{config.state_dim}-number states of a {config.n_segments}-segment rope"
            )
        self.config = config
        self.normalizer = normalizer
        self.denoise = denoise

    @classmethod
    def fit(cls, config: ModelConfig, points: torch.Tensor, actions: torch.Tensor, window: int) -> "ModelIO":
        """Statistics of training trajectories ``points (N, T+1, L, 3)``, ``actions (N, T, 3)``
        seen as non-overlapping windows of ``window`` states from state 0."""
        if config.normalization == "isotropic":
            return cls(config, Normalizer.isotropic(config.state_dim, config.length_scale_m))
        n_states = points.shape[1]
        starts = torch.arange(0, n_states - window + 1, window)
        steps = starts[:, None] + torch.arange(window)
        windows = points[:, steps].flatten(0, 1)  # (N * windows, window, L, 3)
        moves = actions[:, steps[:, :-1]].flatten(0, 1)
        frame = window_frame(windows[:, 0], config.frame)
        vectors = to_vectors(points_to_frame(windows, frame), config.representation)
        return cls(config, Normalizer.fit(vectors, actions_to_frame(moves, frame)))

    def to(self, device: torch.device | str) -> "ModelIO":
        return ModelIO(self.config, self.normalizer.to(device), self.denoise)

    @property
    def device(self) -> torch.device:
        return self.normalizer.state_mean.device

    # ----------------------------------------------------------------- inputs
    def check_points(self, points) -> torch.Tensor:
        points = as_tensor(points, self.device)
        if points.shape[-2:] != (self.config.n_segments, 3):
            raise ValueError(
                f"the model is for ropes of {self.config.n_segments} points, got points of shape {tuple(points.shape)}"
            )
        if not bool(torch.isfinite(points).all()):
            raise ValueError("rope points hold NaN or inf")
        return points

    def frame(self, first_points: torch.Tensor) -> WindowFrame:
        """The window frame of windows whose first states are ``first_points (B, L, 3)`` [m]."""
        return window_frame(first_points, self.config.frame)

    def encode_states(self, points: torch.Tensor, frame: WindowFrame) -> torch.Tensor:
        """World points ``(B, ..., L, 3)`` [m] -> normalised state vectors ``(B, ..., D)`` in ``frame``."""
        return self.normalizer.normalize_state(to_vectors(points_to_frame(points, frame), self.config.representation))

    def encode_actions(self, actions, frame: WindowFrame) -> torch.Tensor:
        """Raw world actions ``(B, T, 3)`` -> model actions (in ``frame``, displacement normalised);
        raises ``ValueError`` for rows that are not ``[segment, dx, dy]`` with a valid segment."""
        actions = as_tensor(actions, self.device)
        if actions.shape[-1] != 3:
            raise ValueError(f"actions must be rows [segment, dx, dy], got shape {tuple(actions.shape)}")
        segment = actions[..., :1]
        if bool(((segment < 0) | (segment >= self.config.n_segments) | (segment != segment.round())).any()):
            raise ValueError(f"segment indices must be integers in [0, {self.config.n_segments - 1}]")
        return self.normalizer.normalize_actions(actions_to_frame(actions, frame))

    def encode(self, points, actions) -> tuple[torch.Tensor, torch.Tensor, WindowFrame]:
        """Windows ``points (B, W, L, 3)`` and ``actions (B, W-1, 3)`` as the model sees them:
        ``states (B, W, D)``, ``actions (B, W-1, 3)`` and the frame of each window (noisy ropes
        fitted by exact chains first)."""
        points = self.check_points(points)
        if self.denoise:
            points = fit_chains(points, self.config.link_length_m)
        frame = self.frame(points[:, 0])
        return self.encode_states(points, frame), self.encode_actions(actions, frame), frame

    # ---------------------------------------------------------------- outputs
    def frame_points(self, states: torch.Tensor) -> torch.Tensor:
        """Normalised state vectors ``(..., D)`` -> rope points ``(..., L, 3)`` [m] in their window frame."""
        return to_points(
            self.normalizer.denormalize_state(states), self.config.representation, self.config.link_length_m
        )

    def decode(self, states: torch.Tensor, frame: WindowFrame) -> torch.Tensor:
        """Normalised state vectors ``(B, ..., D)`` -> world points ``(B, ..., L, 3)`` [m]."""
        return points_from_frame(self.frame_points(states), frame)

    def decode_poses(self, states: torch.Tensor, frame: WindowFrame) -> tuple[torch.Tensor, torch.Tensor]:
        """World points ``(B, H, L, 3)`` [m] and orientations ``(B, H, L, 4)`` (w, x, y, z) of
        ``states (B, H, D)``: point i carries the frame of the link from point i to i+1 (the last
        point the last link's)."""
        c = self.config
        points, frames = to_poses(self.normalizer.denormalize_state(states), c.representation, c.link_length_m)
        half = 0.5 * frame.yaw.reshape(-1, 1, 1)
        yaw = torch.cat([torch.cos(half), torch.zeros_like(half), torch.zeros_like(half), torch.sin(half)], dim=-1)
        frames = kinematics.quat_multiply(yaw.unsqueeze(-2).expand_as(frames), frames)  # back to world yaw
        return points_from_frame(points, frame), torch.cat([frames, frames[..., -1:, :]], dim=-2)

    # ------------------------------------------------------------------ loss
    def error(self) -> ErrorFn:
        """The training error of ``config.loss_space``: ``positions`` is ``0.5 * sum |dp / link|^2``
        over the rope points (after forward kinematics for a chain), plus the weighted link
        direction term of ``direction_loss_weight``; ``state`` the state-vector error
        :func:`~ropedreamer_core.models.base.state_error`."""
        if self.config.loss_space == "state":
            return state_error
        link, weight = self.config.link_length_m, self.config.direction_loss_weight

        def positions_error(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
            predicted, true = self.frame_points(prediction.float()), self.frame_points(target.float())
            error = 0.5 * ((predicted - true) / link).square().sum((-1, -2))
            if weight:
                directions = lambda p: F.normalize(p.diff(dim=-2), dim=-1)  # noqa: E731
                error = error + weight * 0.5 * (directions(predicted) - directions(true)).square().sum((-1, -2))
            return error

        return positions_error
