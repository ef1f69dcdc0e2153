"""One-step predictors (the baselines): ``s_{t+1} = f(s_{t-1}, s_t, u_t)``, rolled out open loop.

They expose the RSSM's interface (``observe`` / ``rollout`` / ``loss`` over plain tensors), so the
trainer, forecaster, evaluation and ROS predictor treat every model alike. Their "belief" is the
last two observed states: the previous one gives the velocity the paper's baselines take as input.

Shapes: ``B`` batch, ``T`` time, ``D`` the (normalised) state vector of the model's
representation; actions ``(..., 3)`` rows ``[segment, dx, dy]`` (segment index as a float,
normalised displacement). Subclasses implement :meth:`OneStepModel.segment_update`, a network over
the per-segment features built by :meth:`OneStepModel.segment_features`.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from ropedreamer_core.models.base import ErrorFn, ModelConfig, state_error
from ropedreamer_core.models.representation import from_tokens, to_tokens, token_size


@dataclasses.dataclass(frozen=True)
class OneStepConfig(ModelConfig):
    """Options shared by the one-step baselines."""

    representation: str = "points"
    delta: bool = True
    """Predict each segment's change (True) or its next value (False)."""

    @property
    def min_window(self) -> int:
        """A rollout starts after a (previous, current) pair: ``pred_horizon + 2`` states."""
        return self.pred_horizon + 2


class History(NamedTuple):
    """The states a one-step model needs: ``previous`` and ``current``, ``(B, D)`` each."""

    previous: torch.Tensor
    current: torch.Tensor


class Observed(NamedTuple):
    """Output of :meth:`OneStepModel.observe`: the observed ``states (B, T, D)``."""

    states: torch.Tensor

    def last(self) -> History:
        """The last two states (the last one twice after a single observed state: no velocity)."""
        return History(self.states[:, max(self.states.shape[1] - 2, 0)], self.states[:, -1])


class OneStepModel(nn.Module):
    """Base of the baselines: open-loop rollouts and the multi-step prediction loss."""

    config: OneStepConfig

    @property
    def features_per_segment(self) -> int:
        """Width of :meth:`segment_features`: token, its change since the last state, grasp flag, (dx, dy)."""
        return 2 * token_size(self.config.representation) + 3

    def segment_features(self, history: History, action: torch.Tensor) -> torch.Tensor:
        """``(B, L, features_per_segment)``: per segment its token, the token's change since the
        previous state, 1 where the action grasps it, and the action's (dx, dy) on every segment."""
        kind = self.config.representation
        current, previous = to_tokens(history.current, kind), to_tokens(history.previous, kind)
        grasped = F.one_hot(action[:, 0].long(), self.config.n_segments).to(current.dtype).unsqueeze(-1)
        displacement = action[:, None, 1:].expand(-1, current.shape[1], -1)
        return torch.cat([current, current - previous, grasped, displacement], dim=-1)

    def step(self, history: History, action: torch.Tensor) -> torch.Tensor:
        """Next state ``(B, D)`` from ``history`` and ``action (B, 3)``."""
        update = self.segment_update(history, action)
        if self.config.delta:
            update = update + to_tokens(history.current, self.config.representation)
        return from_tokens(update, self.config.representation)

    def segment_update(self, history: History, action: torch.Tensor) -> torch.Tensor:
        """The network's output per segment ``(B, L, token_size)``: the change of each token
        (``delta``) or its next value."""
        raise NotImplementedError

    # ------------------------------------------------------------------ API
    def observe(self, states: torch.Tensor, actions: torch.Tensor) -> Observed:
        """Keep ``states (B, T, D)``; ``actions (B, T-1, 3)`` are checked, not needed."""
        if actions.shape[:2] != (states.shape[0], states.shape[1] - 1):
            raise ValueError(
                f"{states.shape[1]} states need {states.shape[1] - 1} actions, "
                f"got actions of shape {tuple(actions.shape)}"
            )
        return Observed(states)

    def rollout(self, start: History, actions: torch.Tensor) -> torch.Tensor:
        """Predicted states ``(B, H, D)`` after ``actions (B, H, 3)``, each fed its own output."""
        history, states = start, []
        for t in range(actions.shape[1]):
            history = History(history.current, self.step(history, actions[:, t]))
            states.append(history.current)
        return torch.stack(states, dim=1)

    def loss(
        self, states: torch.Tensor, actions: torch.Tensor, error: ErrorFn = state_error
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """Mean ``error`` of open-loop rollouts of ``pred_horizon`` steps over windows
        ``states (B, W, D)``, ``actions (B, W-1, 3)``, started from the true (s_{t-1}, s_t) at
        t = 1, 1 + pred_stride, ... Returns the loss and its parts as floats."""
        c = self.config
        window = states.shape[1]
        if window < c.min_window:
            raise ValueError(f"windows of {window} states are shorter than pred_horizon + 2 = {c.min_window}")
        starts = list(range(1, window - c.pred_horizon, c.pred_stride))
        start = History(states[:, [t - 1 for t in starts]].flatten(0, 1), states[:, starts].flatten(0, 1))
        plan = torch.stack([actions[:, t : t + c.pred_horizon] for t in starts], dim=1).flatten(0, 1)
        target = torch.stack([states[:, t + 1 : t + 1 + c.pred_horizon] for t in starts], dim=1).flatten(0, 1)
        pred = error(self.rollout(start, plan), target).mean()
        return pred, {"loss": float(pred.detach()), "pred": float(pred.detach())}
