"""Rope-level forecasting with a trained model: rope points and raw actions in, rope points out.

This is the interface a control loop, the evaluation and the ROS predictor use. Frame,
representation and normalisation belong to its :class:`~ropedreamer_core.models.io.ModelIO`, the
same object the trainer fed the model through, so callers never see normalised state vectors.
Any model with ``observe(states, actions).last()`` and ``rollout(belief, actions)`` fits: the
RSSMs and the one-step baselines.

``path="fast"`` forecasts through :mod:`ropedreamer_core.models.fast` (the native batch-1 kernel,
folded weights, bf16 for large batches; within 0.5 mm of the reference); ``path="eager"`` (the
default) through the model's own PyTorch modules in fp32, the reference the evaluation reports.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from ropedreamer_core.models.fast import fast_path
from ropedreamer_core.models.frames import WindowFrame
from ropedreamer_core.models.io import ModelIO, as_tensor


class Belief(NamedTuple):
    """What the warm-up leaves: the model's ``latent`` (an RSSM ``Latent``, a baseline's
    ``History``) and the ``frame`` it works in (:mod:`ropedreamer_core.models.frames`)."""

    latent: NamedTuple
    frame: WindowFrame

    def expand(self, n: int) -> "Belief":
        """This batch-1 belief for ``n`` plans at once (views, no copies)."""
        grow = lambda x: x.expand(n, *x.shape[1:])  # noqa: E731
        return Belief(type(self.latent)(*map(grow, self.latent)), WindowFrame(*map(grow, self.frame)))


class Forecaster:
    """A trained model with its :class:`ModelIO`, for a rope of ``n_segments`` points.

    Points are ``(..., L, 3)`` [m]; actions ``(..., 3)`` rows ``[segment, dx_m, dy_m]``.
    ``path`` is ``"eager"`` or ``"fast"`` (module docstring); the fast path is built and run once
    here, so the first real forecast does not pay for it.
    """

    PATHS = ("eager", "fast")

    def __init__(self, model: torch.nn.Module, io: ModelIO, path: str = "eager"):
        if io.config != model.config:
            raise ValueError("the model and its ModelIO were built for different configs")
        if path not in self.PATHS:
            raise ValueError(f"path must be one of {', '.join(self.PATHS)}, got {path!r}")
        self.model = model.eval()
        self.device = next(model.parameters()).device
        self.io = io.to(self.device)
        self.n_segments = model.config.n_segments
        self.link_length_m = model.config.link_length_m
        self.path = path
        self._fast = fast_path(self.model) if path == "fast" else None
        if self._fast is not None:
            self.warm_up()

    @property
    def description(self) -> str:
        """The path forecasts take, in words (for logs)."""
        return "eager PyTorch (fp32)" if self._fast is None else self._fast.description

    def warm_up(self, batch: int = 1) -> None:
        """Run one forecast of ``batch`` plans, so that the first real one of that size does not
        pay for start-up work (the fast path compiles each new large batch size once)."""
        straight = torch.zeros(batch, 2, self.n_segments, 3, device=self.device)
        straight[..., 0] = torch.arange(self.n_segments, device=self.device) * self.link_length_m
        still = torch.zeros(batch, 1, 3, device=self.device)
        self.predict(straight, still, still.expand(batch, 2, 3))

    @torch.no_grad()
    def observe(self, points, actions) -> Belief:
        """Warm-up: filter ``points (B, W, L, 3)`` and the ``actions (B, W-1, 3)`` between them
        into the belief at the last observed step."""
        states, moves, frame = self.io.encode(points, actions)
        return Belief(self.model.observe(states, moves).last(), frame)

    @torch.no_grad()
    def reconstruct(self, points, actions) -> torch.Tensor:
        """The posterior's reconstruction of the observed rope, ``(B, W, L, 3)`` [m] (models with
        a reconstruction decoder, the RSSMs): how much of the state the latent holds."""
        states, moves, frame = self.io.encode(points, actions)
        filtered = self.model.observe(states, moves)
        return self.io.decode(self.model.decode_recon(filtered.h, filtered.z), frame)

    def _rollout(self, belief: Belief, plan, steps: list[int] | None = None) -> torch.Tensor:
        """Predicted normalised state vectors ``(B, H, D)`` in the belief's frame (``(B, S, D)``
        at ``steps`` only, when given)."""
        actions = self.io.encode_actions(plan, belief.frame)
        if self._fast is not None:
            return self._fast.rollout(belief.latent, actions, steps)
        states = self.model.rollout(belief.latent, actions)
        return states if steps is None else states[:, steps]

    @torch.no_grad()
    def forecast(self, belief: Belief, plan, steps: list[int] | None = None) -> torch.Tensor:
        """Open-loop forecast of ``plan (B, H, 3)`` after the warm-up: points ``(B, H, L, 3)`` [m].

        ``steps`` (indices into the plan's H steps, e.g. ``[-1]`` for the last) decodes only those:
        ``(B, len(steps), L, 3)``; the fast path of the paper's RSSM skips decoding the others."""
        return self.io.decode(self._rollout(belief, plan, steps), belief.frame)

    @property
    def samples(self) -> bool:
        """Whether the model has a prior to draw forecasts from (the stochastic RSSMs)."""
        config = self.model.config
        return hasattr(self.model, "prior_z") and bool(getattr(config, "stochastic", False))

    @torch.no_grad()
    def forecast_samples(self, belief: Belief, plan, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """``n`` forecasts of ``plan (B, H, 3)`` drawn from the model's prior: points ``(B, n, H, L, 3)``
        [m], batch-major. Every sample starts from the same belief and draws its own z at each step
        (``generator`` seeds them); through the model's PyTorch modules (the fast path forecasts the
        prior's mean only). ``ValueError`` for a model without a prior."""
        if not self.samples:
            raise ValueError(f"{type(self.model).__name__} has no stochastic prior to draw forecasts from")
        if n < 1:
            raise ValueError(f"n must be at least 1, got {n}")
        batch = belief.frame.yaw.shape[0]
        repeat = lambda x: x.repeat_interleave(n, dim=0)  # noqa: E731
        many = Belief(type(belief.latent)(*map(repeat, belief.latent)), WindowFrame(*map(repeat, belief.frame)))
        actions = self.io.encode_actions(repeat(as_tensor(plan, self.device)), many.frame)
        states = self.model.rollout(many.latent, actions, sample=True, generator=generator)
        points = self.io.decode(states, many.frame)
        return points.reshape(batch, n, *points.shape[1:])

    @torch.no_grad()
    def forecast_poses(self, belief: Belief, plan) -> tuple[torch.Tensor, torch.Tensor]:
        """Forecast points ``(B, H, L, 3)`` [m] and orientations ``(B, H, L, 4)`` (w, x, y, z):
        point i carries the frame of the link from point i to i+1 (the last point the last link's)."""
        return self.io.decode_poses(self._rollout(belief, plan), belief.frame)

    def predict(self, points, actions, plan) -> torch.Tensor:
        """:meth:`observe` the warm-up history, then :meth:`forecast` ``plan`` after it.

        The first planned action is the one applied to the last observed state.
        """
        return self.forecast(self.observe(points, actions), plan)
