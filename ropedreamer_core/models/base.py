"""What every dynamics model shares: rope, representation, window frame and training objective."""

from __future__ import annotations

import dataclasses
from typing import Callable

import torch

from ropedreamer_core.models.frames import FRAMES
from ropedreamer_core.models.normalization import NORMALIZATIONS
from ropedreamer_core.models.representation import REPRESENTATIONS, vector_size


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Fields common to all model configs (each family's config extends it with its sizes)."""

    n_segments: int = 70
    link_length_m: float = 0.01
    representation: str = "chain"
    """``chain`` or ``points`` (:mod:`ropedreamer_core.models.representation`)."""
    loss_space: str = "positions"
    """``positions``: errors of the rope points (after forward kinematics for a chain), in link
    lengths; ``state``: errors of the normalised model vector."""
    direction_loss_weight: float = 0.0
    """With ``positions``: add this weight times ``0.5 * sum |d^ - d|^2`` over the unit link
    directions, which penalises kinks that cost little position error (0: positions only)."""
    pred_horizon: int = 8
    """Open-loop steps of the prediction loss."""
    pred_stride: int = 4
    """A prediction rollout starts every ``pred_stride`` states of a training window."""
    frame: str = "canonical"
    """The frame windows are fed in: world, local or canonical (:mod:`ropedreamer_core.models.frames`);
    :class:`ropedreamer_core.models.io.ModelIO` maps forecasts back."""
    normalization: str = "standard"
    """``standard`` or ``isotropic`` (:mod:`ropedreamer_core.models.normalization`)."""
    length_scale_m: float = 0.05
    """The one length scale [m] of ``isotropic`` normalisation (unused by ``standard``)."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.type in ("int", int) and value <= 0:
                raise ValueError(f"{f.name} must be positive, got {value}")
        if self.frame not in FRAMES:
            raise ValueError(f"frame must be one of {', '.join(FRAMES)}, got {self.frame!r}")
        if self.representation not in REPRESENTATIONS:
            raise ValueError(f"representation must be one of {', '.join(REPRESENTATIONS)}, got {self.representation!r}")
        if self.normalization not in NORMALIZATIONS:
            raise ValueError(f"normalization must be one of {', '.join(NORMALIZATIONS)}, got {self.normalization!r}")
        if self.direction_loss_weight < 0:
            raise ValueError(f"direction_loss_weight must be 0 or positive, got {self.direction_loss_weight}")
        if not self.length_scale_m > 0:
            raise ValueError(f"length_scale_m must be positive, got {self.length_scale_m}")
        if self.loss_space not in ("state", "positions"):
            raise ValueError(f"loss_space must be 'state' or 'positions', got {self.loss_space!r}")

    @property
    def state_dim(self) -> int:
        """Length ``D`` of the model's state vector."""
        return vector_size(self.representation, self.n_segments)

    @property
    def min_window(self) -> int:
        """Fewest states a training window needs for one full prediction rollout."""
        return self.pred_horizon + 1


ErrorFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""``error(prediction, target)``: ``(..., D)`` pairs -> ``(...)`` errors."""


def state_error(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Default error: ``0.5 * sum of squares`` over the last dim, ``(...)``."""
    return 0.5 * (prediction - target).square().sum(-1)
