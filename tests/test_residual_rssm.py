"""RopeDreamer-Res (``rssm-res-*``): exact links and grasp, residual semantics, and the model I/O
it relies on (isotropic normalisation, one ModelIO for trainer and forecaster)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropedreamer_core.models.forecaster import Forecaster
from ropedreamer_core.models.io import ModelIO
from ropedreamer_core.models.normalization import Normalizer
from ropedreamer_core.models.registry import build_model, model_config
from ropedreamer_core.models.residual_rssm import project_onto_rope

SEGMENTS = 10
LINK_M = 0.01


def model_and_io(**overrides):
    torch.manual_seed(0)
    config = model_config("rssm-res-tiny", n_segments=SEGMENTS, link_length_m=LINK_M, **overrides)
    return build_model(config).eval(), ModelIO(config, Normalizer.isotropic(config.state_dim, config.length_scale_m))


def bent_ropes(batch: int, generator: torch.Generator) -> torch.Tensor:
    """``(batch, 5, L, 3)`` ropes of exact link length lying in random bends on the table [m]."""
    turns = 0.4 * torch.randn(batch, 5, SEGMENTS - 1, generator=generator)
    heading = turns.cumsum(-1)
    links = LINK_M * torch.stack([heading.cos(), heading.sin(), torch.zeros_like(heading)], dim=-1)
    origin = torch.tensor([0.2, -0.1, 0.05])
    return origin + torch.cat([torch.zeros(batch, 5, 1, 3), links.cumsum(-2)], dim=-2)


def test_projection_gives_exact_links_and_the_held_point_at_its_anchor():
    g = torch.Generator().manual_seed(0)
    candidate = torch.randn(4, SEGMENTS, 3, generator=g)
    held = torch.tensor([0, 3, 9, 5])
    anchor = torch.randn(4, 3, generator=g)
    rope = project_onto_rope(candidate, held, anchor, 0.2)
    torch.testing.assert_close(torch.linalg.vector_norm(rope.diff(dim=1), dim=-1), torch.full((4, SEGMENTS - 1), 0.2))
    torch.testing.assert_close(rope[torch.arange(4), held], anchor)
    directions = lambda p: torch.nn.functional.normalize(p.diff(dim=1), dim=-1)  # noqa: E731
    torch.testing.assert_close(directions(rope), directions(candidate))
    # a rope that already fits is left as it is
    torch.testing.assert_close(project_onto_rope(rope, held, anchor, 0.2), rope)


def test_a_zero_decoder_moves_the_rope_rigidly_with_the_commanded_held_point():
    """With its change decoder zeroed (and no grasp bump) the model predicts the last rope
    translated by each action: the residual is relative to the previous rope, and the grasp is
    exact in the world frame."""
    model, io = model_and_io(grasp_width=0.0)
    torch.nn.init.zeros_(model.pred_decoder[-1].weight)
    torch.nn.init.zeros_(model.pred_decoder[-1].bias)
    g = torch.Generator().manual_seed(1)
    points = bent_ropes(2, g)
    history = torch.tensor([[4.0, 0.03, 0.01]]).expand(2, 4, 3)
    plan = torch.cat([torch.full((2, 6, 1), 4.0), 0.04 * torch.randn(2, 6, 2, generator=g)], dim=-1)
    forecast = Forecaster(model, io).predict(points, history, plan)
    shift = torch.nn.functional.pad(plan[..., 1:].cumsum(1), (0, 1))  # (B, H, 3)
    torch.testing.assert_close(forecast, points[:, -1:] + shift[:, :, None], atol=2e-6, rtol=0)


def test_the_grasp_bump_drags_the_rope_instead_of_translating_it():
    """With the bump and a zero decoder the held point's neighbours follow the gripper and the far
    end lags behind: a pulled rope, not a rigid one."""
    model, io = model_and_io(grasp_width=2.0)
    torch.nn.init.zeros_(model.pred_decoder[-1].weight)
    torch.nn.init.zeros_(model.pred_decoder[-1].bias)
    points = bent_ropes(1, torch.Generator().manual_seed(4))
    history = torch.tensor([[0.0, 0.0, 0.0]]).expand(1, 4, 3)
    plan = torch.tensor([[[0.0, 0.03, 0.0]]])  # pull point 0 by 30 mm
    forecast = Forecaster(model, io).predict(points, history, plan)[0, 0]
    moved = torch.linalg.vector_norm(forecast - points[0, -1], dim=-1)
    assert moved[0] == pytest.approx(0.03, abs=1e-6)
    assert moved[-1] < 0.75 * moved[0]


def test_any_weights_give_exact_links_and_a_held_point_that_follows_the_plan():
    model, io = model_and_io()
    for p in model.parameters():  # far from the rigid start
        torch.nn.init.normal_(p, std=0.3)
    g = torch.Generator().manual_seed(2)
    points = bent_ropes(3, g)
    held = torch.tensor([0.0, 5.0, 9.0])
    history = torch.cat([held.view(3, 1, 1).expand(3, 4, 1), torch.zeros(3, 4, 2)], dim=-1)
    plan = torch.cat([held.view(3, 1, 1).expand(3, 8, 1), 0.05 * torch.randn(3, 8, 2, generator=g)], dim=-1)
    forecast = Forecaster(model, io).predict(points, history, plan)
    links = torch.linalg.vector_norm(forecast.diff(dim=2), dim=-1)
    torch.testing.assert_close(links, torch.full_like(links, LINK_M), atol=1e-6, rtol=0)
    rows = torch.arange(3)
    expected = points[rows, -1, held.long()][:, None] + torch.nn.functional.pad(plan[..., 1:].cumsum(1), (0, 1))
    torch.testing.assert_close(forecast[rows, :, held.long()], expected, atol=2e-6, rtol=0)
    assert (forecast[:, -1] - points[:, -1]).abs().max() > 0.01  # it does move


def test_isotropic_normalisation_gives_rope_and_action_one_unit():
    config = model_config("rssm-res-tiny", n_segments=SEGMENTS)
    io = ModelIO.fit(config, torch.randn(3, 30, SEGMENTS, 3), torch.randn(3, 29, 3), window=24)
    assert torch.equal(io.normalizer.state_mean, torch.zeros(3 * SEGMENTS))
    assert torch.equal(io.normalizer.state_std, torch.full((3 * SEGMENTS,), config.length_scale_m))
    assert torch.equal(io.normalizer.action_std, torch.full((2,), config.length_scale_m))
    with pytest.raises(ValueError, match="isotropic"):
        model_config("rssm-res-tiny", normalization="standard")


def test_model_io_refuses_statistics_and_models_it_does_not_fit():
    model, io = model_and_io()
    with pytest.raises(ValueError, match="do not fit"):
        ModelIO(model.config, Normalizer.isotropic(7, 0.05))
    other = model_config("rssm-res-tiny", n_segments=SEGMENTS, link_length_m=LINK_M, frame="local")
    with pytest.raises(ValueError, match="different configs"):
        Forecaster(model, ModelIO(other, io.normalizer))


def test_standard_statistics_come_from_the_framed_training_windows():
    """ModelIO.fit standardises the state vectors the model is fed: in the canonical frame every
    window's first point 0 is at the XY origin, so p0's x/y mean over first states is 0."""
    config = model_config("rssm-tiny", n_segments=SEGMENTS)
    g = torch.Generator().manual_seed(3)
    points = bent_ropes(4, g).repeat(1, 10, 1, 1)[:, :48]  # (4, 48, L, 3)
    io = ModelIO.fit(config, points, torch.randn(4, 47, 3, generator=g), window=24)
    windows = torch.cat([points[:, :24], points[:, 24:]])  # the two windows of each trajectory
    states, _, _ = io.encode(windows, torch.zeros(8, 23, 3))
    raw = io.normalizer.denormalize_state(states)
    torch.testing.assert_close(raw[:, 0, :2], torch.zeros(8, 2), atol=1e-6, rtol=0)
    flat = raw.reshape(-1, raw.shape[-1])
    torch.testing.assert_close(io.normalizer.state_mean, flat.mean(0), atol=1e-5, rtol=0)
    assert np.isfinite(io.normalizer.state_std.numpy()).all()
