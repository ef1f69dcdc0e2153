"""What a planner minimises: how far forecast ropes are from a goal rope.

The distance of a rope to the goal is the mean over its L points of the Euclidean distance to
the goal's point of the same index [m]. A candidate plan of H steps scores the best of its
forecast steps (the controller can stop there), plus ``action_weight`` [m] per action up to that
step (shorter ways win ties), plus ``topology_weight`` [m] when that rope's Gauss code
(:mod:`ropedreamer_core.topology`) differs from the goal's (knots and crossings matter).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from ropedreamer_core.topology import gauss_code


@dataclasses.dataclass(frozen=True)
class ShapeCost:
    """Plan scores (module docstring); both weights in metres, 0 turns a term off."""

    action_weight: float = 0.0
    topology_weight: float = 0.0

    @staticmethod
    def distance(points: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Mean point distance [m] of ropes ``points (..., L, 3)`` to ``goal (L, 3)``: ``(...)``."""
        return torch.linalg.vector_norm(points - goal, dim=-1).mean(-1)

    def of_rope(self, points: torch.Tensor, goal: torch.Tensor) -> float:
        """The score of staying: rope ``points (L, 3)`` [m] as it is, no action (distance and
        Gauss-code terms)."""
        score = float(self.distance(points, goal))
        if self.topology_weight and gauss_code(points.numpy()) != gauss_code(goal.numpy()):
            score += self.topology_weight
        return score

    def __call__(self, predicted: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Scores ``(N,)`` [m] and best steps ``(N,)`` (0-based) of forecasts ``predicted (N, H, L, 3)``."""
        steps = torch.arange(1, predicted.shape[1] + 1, dtype=predicted.dtype)
        per_step = self.distance(predicted, goal) + self.action_weight * steps
        scores, best = per_step.min(dim=1)
        if self.topology_weight:
            target = gauss_code(goal.numpy())
            finals = predicted[torch.arange(len(best)), best].numpy()
            mismatch = np.array([gauss_code(rope) != target for rope in finals], dtype=np.float32)
            scores = scores + self.topology_weight * torch.from_numpy(mismatch)
        return scores, best
