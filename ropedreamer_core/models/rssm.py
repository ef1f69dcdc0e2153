"""RopeDreamer: the Recurrent State Space Model of paper section IV-B, over plain tensors.

Shapes: ``B`` batch, ``T`` time, ``D = 3 + 4 (L - 1)`` the (normalised) state vector of
:mod:`ropedreamer_core.kinematics`. Actions are ``(..., 3)`` rows ``[segment, dx, dy]`` with the
segment index (0-based, stored as a float) and the normalised displacement.

Time convention (a trajectory holds states s_0..s_T and actions u_0..u_{T-1}, u_t takes s_t to
s_{t+1}):

    h_0 = 0,  h_t = GRU(h_{t-1}, [z_{t-1}, a_{t-1}])      a_t = embed(segment_t) + MLP(dx_t, dy_t)
    prior     p(z_t | h_t)           posterior q(z_t | h_t, e_t),  e_t = encoder(s_t)
    reconstruction decoder  (h_t, z_t)           -> s_t
    prediction decoder      (h_{t+1}, z_{t+1})   -> s_{t+1},  z_{t+1} from the prior (open loop)

Loss = L_recon + L_pred + beta * KL(q || p). The reconstruction terms are Gaussian negative
log-likelihoods with unit variance (``0.5 * squared error`` summed over the state vector, constant
dropped), the KL is summed over the latent dimensions; all are averaged over batch and time.
L_pred is trained over open-loop rollouts of ``pred_horizon`` steps started from the posterior
every ``pred_stride`` steps, because the evaluation forecasts 50 steps open loop.

Open-loop rollouts (``imagine``) follow the prior *mean*, so a forecast is deterministic.
With ``stochastic=False`` (the deterministic-state ablation) z is never sampled: posterior and
prior are point estimates and the KL term becomes ``0.5 * ||mu_q - mu_p||^2``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from ropedreamer_core.models.base import ErrorFn, ModelConfig, state_error
from ropedreamer_core.models.layers import mlp


@dataclasses.dataclass(frozen=True)
class RSSMConfig(ModelConfig):
    """Sizes (table I of the paper) and training-objective options of the RSSM."""

    d_embed: int = 1024
    d_action: int = 1024
    d_rnn: int = 512
    d_z: int = 64
    d_hidden: int = 512
    stochastic: bool = True
    min_std: float = 0.1
    beta: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.representation != "chain":
            raise ValueError(f"the RSSM works on the kinematic chain, not {self.representation!r}")


class Latent(NamedTuple):
    """Model state at one time step: ``h (B, d_rnn)`` deterministic, ``z (B, d_z)`` stochastic."""

    h: torch.Tensor
    z: torch.Tensor


class Gaussian(NamedTuple):
    """Diagonal Gaussian, ``mean`` and ``std`` of shape ``(..., d_z)``."""

    mean: torch.Tensor
    std: torch.Tensor


class Filtered(NamedTuple):
    """Output of :meth:`RSSM.observe` over ``T`` steps: all ``(B, T, ...)``."""

    h: torch.Tensor
    z: torch.Tensor
    prior: Gaussian
    posterior: Gaussian

    def last(self) -> Latent:
        return Latent(self.h[:, -1], self.z[:, -1])


class RSSM(nn.Module):
    """Recurrent State Space Model with link-aware action encoder and two state decoders."""

    def __init__(self, config: RSSMConfig):
        super().__init__()
        self.config = config
        c = config
        self.segment_embedding = nn.Embedding(c.n_segments, c.d_action)
        self.displacement_encoder = mlp(2, c.d_action, c.d_action, n_hidden=1)
        self.state_encoder = mlp(c.state_dim, c.d_hidden, c.d_embed, n_hidden=1)
        self.gru = nn.GRUCell(c.d_z + c.d_action, c.d_rnn)
        self.prior_net = mlp(c.d_rnn, c.d_hidden, 2 * c.d_z, n_hidden=2)
        self.posterior_net = mlp(c.d_rnn + c.d_embed, c.d_hidden, 2 * c.d_z, n_hidden=2)
        self.recon_decoder = mlp(c.d_rnn + c.d_z, c.d_hidden, c.state_dim, n_hidden=3)
        self.pred_decoder = mlp(c.d_rnn + c.d_z, c.d_hidden, c.state_dim, n_hidden=3)

    # ------------------------------------------------------------------ pieces
    def initial(self, batch: int) -> Latent:
        """h = 0 and z = 0 (only h_0 is used: the first step is filtered from h_0)."""
        p = self.gru.weight_hh
        return Latent(p.new_zeros(batch, self.config.d_rnn), p.new_zeros(batch, self.config.d_z))

    def encode_action(self, actions: torch.Tensor) -> torch.Tensor:
        """``(..., 3)`` -> ``(..., d_action)``."""
        return self.segment_embedding(actions[..., 0].long()) + self.displacement_encoder(actions[..., 1:])

    def _gaussian(self, raw: torch.Tensor) -> Gaussian:
        mean, std = raw.chunk(2, dim=-1)
        return Gaussian(mean, F.softplus(std) + self.config.min_std)

    def _sample(self, dist: Gaussian) -> torch.Tensor:
        if self.config.stochastic and self.training:
            return dist.mean + dist.std * torch.randn_like(dist.std)
        return dist.mean

    def action_gates(self, actions: torch.Tensor) -> torch.Tensor:
        """The action's share of the GRU input gates, ``(..., 3)`` -> ``(..., 3 d_rnn)``.

        The GRU input is ``[z, a]``, so its input transform splits into a z part (per step) and
        an action part; the action part of a whole sequence is computed here in one matmul, which
        halves the weights read per step of a rollout.
        """
        w_action = self.gru.weight_ih[:, self.config.d_z :]
        return F.linear(self.encode_action(actions), w_action, self.gru.bias_ih)

    def transition(self, latent: Latent, gates: torch.Tensor) -> torch.Tensor:
        """Next deterministic state ``h_{t+1} (B, d_rnn)`` from ``latent`` at t and the action's
        input gates ``(B, 3 d_rnn)`` (:meth:`action_gates`): exactly ``nn.GRUCell`` on ``[z, a]``."""
        gi = gates + F.linear(latent.z, self.gru.weight_ih[:, : self.config.d_z])
        gh = F.linear(latent.h, self.gru.weight_hh, self.gru.bias_hh)
        i_r, i_u, i_n = gi.chunk(3, dim=-1)
        h_r, h_u, h_n = gh.chunk(3, dim=-1)
        reset = torch.sigmoid(i_r + h_r)
        update = torch.sigmoid(i_u + h_u)
        candidate = torch.tanh(i_n + reset * h_n)
        return candidate + update * (latent.h - candidate)

    def prior(self, h: torch.Tensor) -> Gaussian:
        return self._gaussian(self.prior_net(h))

    def posterior(self, h: torch.Tensor, embedding: torch.Tensor) -> Gaussian:
        return self._gaussian(self.posterior_net(torch.cat([h, embedding], dim=-1)))

    def decode_recon(self, h: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """``(..., d_rnn), (..., d_z)`` -> state vectors ``(..., D)``."""
        return self.recon_decoder(torch.cat([h, z], dim=-1))

    def decode_pred(self, h: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """``(..., d_rnn), (..., d_z)`` -> predicted state vectors ``(..., D)``."""
        return self.pred_decoder(torch.cat([h, z], dim=-1))

    # ------------------------------------------------------------------ API
    def observe(self, states: torch.Tensor, actions: torch.Tensor, start: Latent | None = None) -> Filtered:
        """Filter ``states (B, T, D)`` and the ``actions (B, T-1, 3)`` between them.

        Without ``start`` the first state is filtered from h_0 = 0; with ``start`` (the latent
        of the step before ``states[:, 0]``), ``actions`` must be ``(B, T, 3)``, the first one
        leading from ``start`` to ``states[:, 0]``.
        """
        batch, steps = states.shape[:2]
        expected = steps if start is not None else steps - 1
        if actions.shape[:2] != (batch, expected):
            raise ValueError(f"{steps} states need {expected} actions, got actions of shape {tuple(actions.shape)}")
        embeddings = self.state_encoder(states)
        gates = self.action_gates(actions)
        latent = start
        hs, zs, priors, posteriors = [], [], [], []
        for t in range(steps):
            if latent is None:
                h = self.initial(batch).h
            else:
                h = self.transition(latent, gates[:, t - 1 if start is None else t])
            prior, posterior = self.prior(h), self.posterior(h, embeddings[:, t])
            latent = Latent(h, self._sample(posterior))
            hs.append(h)
            zs.append(latent.z)
            priors.append(prior)
            posteriors.append(posterior)
        stack = lambda xs: torch.stack(xs, dim=1)  # noqa: E731
        return Filtered(
            stack(hs),
            stack(zs),
            Gaussian(stack([p.mean for p in priors]), stack([p.std for p in priors])),
            Gaussian(stack([p.mean for p in posteriors]), stack([p.std for p in posteriors])),
        )

    def prior_z(self, h: torch.Tensor, sample: bool, generator: torch.Generator | None = None) -> torch.Tensor:
        """The open-loop z after ``h``: the prior's mean, or a draw from it (``sample``)."""
        prior = self.prior(h)
        if not sample:
            return prior.mean
        return prior.mean + prior.std * torch.randn(prior.std.shape, generator=generator, device=h.device)

    def imagine(
        self, start: Latent, actions: torch.Tensor, sample: bool = False, generator: torch.Generator | None = None
    ) -> Latent:
        """Open-loop rollout of ``actions (B, H, 3)`` from ``start``; returns ``h, z (B, H, ...)``
        for steps t+1..t+H (z = prior mean, or drawn from the prior with ``sample``)."""
        latent = start
        gates = self.action_gates(actions)
        hs, zs = [], []
        for t in range(actions.shape[1]):
            h = self.transition(latent, gates[:, t])
            latent = Latent(h, self.prior_z(h, sample, generator))
            hs.append(h)
            zs.append(latent.z)
        return Latent(torch.stack(hs, dim=1), torch.stack(zs, dim=1))

    def rollout(
        self, start: Latent, actions: torch.Tensor, sample: bool = False, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Predicted state vectors ``(B, H, D)`` of an open-loop rollout (see :meth:`imagine`)."""
        imagined = self.imagine(start, actions, sample, generator)
        return self.decode_pred(imagined.h, imagined.z)

    def beliefs_at(self, filtered: Filtered, states: torch.Tensor, steps: list[int]) -> Latent:
        """The filtered beliefs at ``steps`` of every window, flattened to ``(B * len(steps), ...)``
        (the starts of the prediction rollouts in :meth:`loss`)."""
        return Latent(filtered.h[:, steps].flatten(0, 1), filtered.z[:, steps].flatten(0, 1))

    def kl(self, posterior: Gaussian, prior: Gaussian) -> torch.Tensor:
        """KL(q || p) summed over latent dims, ``(...)`` (squared mean gap when deterministic)."""
        if not self.config.stochastic:
            return 0.5 * (posterior.mean - prior.mean).square().sum(-1)
        var_ratio = (posterior.std / prior.std).square()
        gap = ((posterior.mean - prior.mean) / prior.std).square()
        return 0.5 * (var_ratio + gap - 1.0 - var_ratio.log()).sum(-1)

    def loss(
        self,
        states: torch.Tensor,
        actions: torch.Tensor,
        error: ErrorFn = state_error,
        targets: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """Training loss on windows ``states (B, W, D)``, ``actions (B, W-1, 3)``.

        ``error(prediction, target)`` maps ``(..., D)`` pairs to ``(...)`` errors (default
        :func:`state_error`). ``targets (B, W, D)``: what the reconstructions and predictions are
        scored against when the observed ``states`` are noisy (observation-noise augmentation);
        default the states themselves. Returns the scalar loss and its parts as floats.
        """
        targets = states if targets is None else targets
        c = self.config
        window = states.shape[1]
        if window < c.min_window:
            raise ValueError(f"windows of {window} states are shorter than pred_horizon + 1 = {c.min_window}")
        filtered = self.observe(states, actions)
        recon = error(self.decode_recon(filtered.h, filtered.z), targets).mean()
        starts = list(range(0, window - c.pred_horizon, c.pred_stride))
        start = self.beliefs_at(filtered, states, starts)
        plan = torch.stack([actions[:, t : t + c.pred_horizon] for t in starts], dim=1).flatten(0, 1)
        target = torch.stack([targets[:, t + 1 : t + 1 + c.pred_horizon] for t in starts], dim=1).flatten(0, 1)
        pred = error(self.rollout(start, plan), target).mean()
        kl = self.kl(filtered.posterior, filtered.prior).mean()
        total = recon + pred + c.beta * kl
        parts = {"loss": total, "recon": recon, "pred": pred, "kl": kl}
        return total, {name: float(value.detach()) for name, value in parts.items()}
