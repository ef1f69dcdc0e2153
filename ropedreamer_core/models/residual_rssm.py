"""RopeDreamer-Res: the RSSM with every forecast step decoded as a change of the previous rope.

Beyond the paper (``rssm-res-<size>``; the paper's model stays ``rssm-<size>``). The latent
dynamics are the RSSM's (:mod:`ropedreamer_core.models.rssm`: GRU, prior, posterior, the
reconstruction decoder and its loss); what changes is how a forecast leaves the latent:

    s^_{t+1} = project(s^_t + Delta(h_{t+1}, z_{t+1}, e(s^_t)),  held point -> held_t + (dx_t, dy_t, 0))

- ``s^_t`` is the previous rope: the last observed state at the first forecast step, the model's
  own forecast after that; ``e`` is the state encoder the posterior uses.
- States are the rope points (``points`` representation) in ``isotropic`` normalisation, so the
  rope and the action displacement share one unit (:mod:`ropedreamer_core.models.normalization`).
- :func:`project_onto_rope` keeps the direction of every link of the candidate rope, sets its length
  to the link length, and rebuilds the rope outward from the held point, which it puts exactly
  where the action moved it. Links never stretch and the grasp is exact by construction; the
  network only has to learn how the rest of the rope follows.

So the first forecast step starts from the observed rope instead of the latent's reconstruction of
it, which is where the paper's model loses most at step 1. The posterior reconstruction decoder is
kept (the KL and recon terms train the latent as in the paper) and reported as such.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import torch
import torch.nn.functional as F

from ropedreamer_core.models.base import ModelConfig
from ropedreamer_core.models.layers import mlp
from ropedreamer_core.models.rssm import RSSM, Gaussian, Latent, RSSMConfig


@dataclasses.dataclass(frozen=True)
class ResidualRSSMConfig(RSSMConfig):
    """RSSM sizes with the residual prediction decoder; points in isotropic normalisation."""

    representation: str = "points"
    normalization: str = "isotropic"
    delta_modes: int = 16
    """The change of the rope is a sum of this many smooth modes along it (cosines, per axis; at
    most one per point), so one step cannot kink the rope point by point; 0 lets every point
    move freely."""

    @property
    def n_modes(self) -> int:
        """Modes of the change actually used (0: every point free)."""
        return min(self.delta_modes, self.n_segments)

    grasp_width: float = 6.0
    """Width [segments] of the bump that carries the commanded displacement from the held point to
    its neighbours in the candidate rope (0: none, the held point is only placed by the projection)."""

    def __post_init__(self) -> None:
        ModelConfig.__post_init__(self)
        if self.grasp_width < 0:
            raise ValueError(f"grasp_width must be 0 or positive, got {self.grasp_width}")
        if self.representation != "points" or self.normalization != "isotropic":
            raise ValueError("RopeDreamer-Res works on rope points in isotropic normalisation")
        if self.delta_modes < 0:
            raise ValueError(f"delta_modes must be 0 or positive, got {self.delta_modes}")

    @property
    def link_length(self) -> float:
        """The link length in normalised units."""
        return self.link_length_m / self.length_scale_m


class ResidualLatent(NamedTuple):
    """The RSSM's ``h (B, d_rnn)`` and ``z (B, d_z)`` plus the rope ``state (B, 3 L)`` they belong to."""

    h: torch.Tensor
    z: torch.Tensor
    state: torch.Tensor


class ResidualFiltered(NamedTuple):
    """:class:`~ropedreamer_core.models.rssm.Filtered` plus the observed ``states (B, T, 3 L)``."""

    h: torch.Tensor
    z: torch.Tensor
    prior: Gaussian
    posterior: Gaussian
    states: torch.Tensor

    def last(self) -> ResidualLatent:
        return ResidualLatent(self.h[:, -1], self.z[:, -1], self.states[:, -1])


def cosine_modes(n_points: int, n_modes: int) -> torch.Tensor:
    """``(n_points, n_modes)`` orthonormal DCT-II basis along the rope (mode k has k half waves)."""
    i = torch.arange(n_points, dtype=torch.float64)[:, None] + 0.5
    k = torch.arange(n_modes, dtype=torch.float64)[None]
    basis = torch.cos(torch.pi * i * k / n_points)
    return (basis / torch.linalg.vector_norm(basis, dim=0)).float()


def project_onto_rope(candidate: torch.Tensor, held: torch.Tensor, anchor: torch.Tensor, link: float) -> torch.Tensor:
    """The rope closest in link directions to ``candidate (B, L, 3)`` whose links are ``link``
    long and whose point ``held (B,)`` lies at ``anchor (B, 3)``: ``(B, L, 3)``."""
    links = candidate[:, 1:] - candidate[:, :-1]
    links = link * links / torch.linalg.vector_norm(links, dim=-1, keepdim=True).clamp_min(1e-6 * link)
    offsets = F.pad(links.cumsum(1), (0, 0, 1, 0))  # offsets[i] = sum of the links before point i
    at_held = offsets.gather(1, held.view(-1, 1, 1).expand(-1, 1, 3))
    return offsets - at_held + anchor.unsqueeze(1)


class ResidualRSSM(RSSM):
    """RopeDreamer-Res (see the module docstring)."""

    config: ResidualRSSMConfig

    def __init__(self, config: ResidualRSSMConfig):
        super().__init__(config)
        c = config
        out = 3 * c.n_modes if c.n_modes else c.state_dim
        self.pred_decoder = mlp(c.d_rnn + c.d_z + c.d_embed, c.d_hidden, out, n_hidden=3)
        self.register_buffer("modes", cosine_modes(c.n_segments, c.n_modes) if c.n_modes else None, persistent=False)
        with torch.no_grad():  # start close to "the rope follows the held point rigidly"
            self.pred_decoder[-1].weight.mul_(0.01)
            self.pred_decoder[-1].bias.zero_()

    def observe(self, states: torch.Tensor, actions: torch.Tensor, start: Latent | None = None) -> ResidualFiltered:
        """:meth:`RSSM.observe`, keeping the observed states for the residual forecast."""
        return ResidualFiltered(*super().observe(states, actions, start), states)

    def beliefs_at(self, filtered: ResidualFiltered, states: torch.Tensor, steps: list[int]) -> ResidualLatent:
        return ResidualLatent(*super().beliefs_at(filtered, states, steps), states[:, steps].flatten(0, 1))

    def step_state(self, h: torch.Tensor, z: torch.Tensor, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The next rope ``(B, 3 L)`` after ``state (B, 3 L)`` and ``action (B, 3)``, from the
        latent ``h, z`` of the next step."""
        change = self.pred_decoder(torch.cat([h, z, self.state_encoder(state)], dim=-1))
        return self.place(change, state, action)

    def place(self, change: torch.Tensor, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The next rope ``(B, 3 L)`` from the decoder's ``change (B, 3 K)`` (mode coefficients;
        ``(B, 3 L)`` per point without modes): the change of ``state``, the grasp bump, and the
        projection onto a rope whose held point moved by the action's (dx, dy)."""
        points = state.unflatten(-1, (-1, 3))
        delta = change.unflatten(-1, (-1, 3))
        if self.modes is not None:
            delta = self.modes.to(delta.dtype) @ delta  # (L, K) @ (B, K, 3) -> (B, L, 3)
        held = action[:, 0].long()
        at_held = held.view(-1, 1, 1).expand(-1, 1, 3)
        shift = F.pad(action[:, 1:], (0, 1))  # (B, 3): the commanded displacement, none in z
        anchor = points.gather(1, at_held).squeeze(1) + shift
        if self.config.grasp_width:  # the held point and its neighbours follow the gripper in the candidate
            offset = torch.arange(points.shape[1], device=points.device) - held[:, None]
            bump = (
                torch.exp(-0.5 * (offset / self.config.grasp_width).square()).to(delta.dtype).unsqueeze(-1)
            )  # (B, L, 1)
            delta = delta + bump * (shift - delta.gather(1, at_held).squeeze(1)).unsqueeze(1)
        return project_onto_rope(points + delta, held, anchor, self.config.link_length).flatten(-2)

    def decode_pred(self, h: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Not defined here: a forecast step is a change of the previous rope (:meth:`step_state`)."""
        raise TypeError("RopeDreamer-Res decodes a forecast step from the previous rope: use step_state or rollout")

    def rollout(
        self,
        start: ResidualLatent,
        actions: torch.Tensor,
        sample: bool = False,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Predicted states ``(B, H, 3 L)`` of an open-loop rollout of ``actions (B, H, 3)`` from
        ``start`` (z follows the prior mean, or draws from the prior with ``sample``; each step is a
        change of the previous rope)."""
        gates = self.action_gates(actions)
        latent, state, states = Latent(start.h, start.z), start.state, []
        for t in range(actions.shape[1]):
            h = self.transition(latent, gates[:, t])
            latent = Latent(h, self.prior_z(h, sample, generator))
            state = self.step_state(latent.h, latent.z, state, actions[:, t])
            states.append(state)
        return torch.stack(states, dim=1)
