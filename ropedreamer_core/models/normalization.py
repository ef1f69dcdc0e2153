"""Feature scaling of state vectors and action displacements, stored in checkpoints.

Two kinds (``ModelConfig.normalization``):

- ``standard``: every state feature standardised with its training mean and std; displacements
  scaled by their RMS (the paper's models);
- ``isotropic``: every length divided by one scale ``length_scale_m`` and nothing centred, for
  state vectors of rope points and for displacements alike. A model then sees the rope and the
  action in the same units, so "the held point moves by (dx, dy)" holds exactly in normalised
  coordinates (:class:`ropedreamer_core.models.residual_rssm.ResidualRSSM` relies on it).
"""

from __future__ import annotations

import dataclasses

import torch

STD_FLOOR = 1e-2
"""Smallest standard deviation used; keeps near-constant features (w of straight links) sane."""

NORMALIZATIONS = ("standard", "isotropic")


@dataclasses.dataclass
class Normalizer:
    """``state_mean/std (D,)`` for state vectors and ``action_std (2,)`` [m] for ``(dx, dy)``
    (displacements are scaled, not centred, so that zero stays zero)."""

    state_mean: torch.Tensor
    state_std: torch.Tensor
    action_std: torch.Tensor

    @classmethod
    def fit(cls, states: torch.Tensor, actions: torch.Tensor) -> "Normalizer":
        """``standard`` statistics of training state vectors ``(..., D)`` and actions ``(..., 3)``."""
        flat = states.reshape(-1, states.shape[-1]).double()
        displacement = actions.reshape(-1, 3)[:, 1:].double()
        return cls(
            state_mean=flat.mean(0).float(),
            state_std=flat.std(0).clamp_min(STD_FLOOR).float(),
            action_std=displacement.pow(2).mean(0).sqrt().clamp_min(1e-6).float(),
        )

    @classmethod
    def isotropic(cls, state_dim: int, length_scale_m: float) -> "Normalizer":
        """Every length divided by ``length_scale_m`` [m], nothing centred."""
        return cls(
            state_mean=torch.zeros(state_dim),
            state_std=torch.full((state_dim,), float(length_scale_m)),
            action_std=torch.full((2,), float(length_scale_m)),
        )

    def normalize_state(self, state: torch.Tensor) -> torch.Tensor:
        return (state - self.state_mean) / self.state_std

    def denormalize_state(self, state: torch.Tensor) -> torch.Tensor:
        return state * self.state_std + self.state_mean

    def normalize_displacement(self, displacement: torch.Tensor) -> torch.Tensor:
        return displacement / self.action_std

    def normalize_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """Actions ``(..., 3)`` ``[segment, dx_m, dy_m]`` -> segment kept, displacement scaled."""
        return torch.cat([actions[..., :1], self.normalize_displacement(actions[..., 1:])], dim=-1)

    def to(self, device: torch.device | str) -> "Normalizer":
        return Normalizer(**{f.name: getattr(self, f.name).to(device) for f in dataclasses.fields(self)})

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {f.name: getattr(self, f.name).cpu() for f in dataclasses.fields(self)}

    @classmethod
    def from_state_dict(cls, tensors: dict[str, torch.Tensor]) -> "Normalizer":
        return cls(**{f.name: tensors[f.name] for f in dataclasses.fields(cls)})
