"""Window frames: exact round trips, and forecasts that move with the rope (equivariance)."""

from __future__ import annotations

import math

import pytest
import torch

from ropedreamer_core.models.forecaster import Forecaster
from ropedreamer_core.models.frames import actions_to_frame, points_from_frame, points_to_frame, window_frame
from ropedreamer_core.models.io import ModelIO
from ropedreamer_core.models.normalization import Normalizer
from ropedreamer_core.models.registry import model_config
from ropedreamer_core.models.rssm import RSSM


def ropes(batch=3, steps=4, n=10):
    g = torch.Generator().manual_seed(0)
    angles = torch.cumsum(0.3 * torch.randn(batch, steps, n - 1, generator=g), dim=-1)
    links = 0.01 * torch.stack([torch.cos(angles), torch.sin(angles), torch.zeros_like(angles)], dim=-1)
    start = torch.randn(batch, steps, 1, 3, generator=g) * torch.tensor([0.2, 0.2, 0.0])
    return torch.cat([start, start + torch.cumsum(links, dim=-2)], dim=-2)


def test_canonical_frame_puts_the_first_state_at_the_origin_pointing_along_x():
    points = ropes()
    frame = window_frame(points[:, 0], "canonical")
    inside = points_to_frame(points, frame)
    assert torch.allclose(inside[:, 0, 0, :2], torch.zeros(3, 2), atol=1e-6)
    end_to_end = inside[:, 0, -1, :2]
    assert torch.allclose(end_to_end[:, 1], torch.zeros(3), atol=1e-6) and (end_to_end[:, 0] > 0).all()
    assert torch.allclose(points_from_frame(inside, frame), points, atol=1e-6)
    assert torch.equal(points_to_frame(points, window_frame(points[:, 0], "world")), points)


def rotate(points_or_actions: torch.Tensor, yaw: float, shift=(0.0, 0.0)) -> torch.Tensor:
    c, s = math.cos(yaw), math.sin(yaw)
    x, y = points_or_actions[..., -2], points_or_actions[..., -1]
    return x * c - y * s + shift[0], x * s + y * c + shift[1]


@pytest.mark.parametrize(("frame", "yaw", "shift"), [("canonical", 1.1, (0.3, -0.2)), ("local", 0.0, (0.3, -0.2))])
def test_forecasts_move_with_the_rope(frame, yaw, shift):
    torch.manual_seed(0)
    model = RSSM(model_config("rssm-tiny", n_segments=10, frame=frame))
    d = model.config.state_dim
    forecaster = Forecaster(
        model, ModelIO(model.config, Normalizer(torch.zeros(d), torch.ones(d), torch.full((2,), 0.05)))
    )
    points = ropes()
    actions = torch.tensor([[2.0, 0.05, 0.0], [2.0, 0.0, 0.05], [2.0, -0.03, 0.04]]).expand(3, 3, 3)
    plan = torch.tensor([[2.0, 0.04, 0.03]]).expand(3, 5, 3)

    def moved(p):
        x, y = rotate(p[..., :2], yaw, shift)
        return torch.stack([x, y, p[..., 2]], dim=-1)

    def turned(a):
        x, y = rotate(a[..., 1:], yaw)
        return torch.stack([a[..., 0], x, y], dim=-1)

    original = forecaster.predict(points, actions, plan)
    transformed = forecaster.predict(moved(points), turned(actions), turned(plan))
    assert torch.allclose(transformed, moved(original), atol=2e-5)
    poses = forecaster.forecast_poses(forecaster.observe(points, actions), plan)
    assert torch.allclose(poses[0], original, atol=1e-6)
    # orientations: each point's +x axis runs along its link in the world
    from ropedreamer_core.kinematics import quat_x_axis

    axis = quat_x_axis(poses[1][..., :-1, :])
    links = (original[..., 1:, :] - original[..., :-1, :]) / 0.01
    assert torch.allclose(axis, links, atol=1e-4)


def test_actions_rotate_into_the_frame_and_unknown_frames_are_refused():
    frame = window_frame(ropes()[:, 0], "canonical")
    actions = torch.tensor([[[4.0, 0.05, 0.0]]]).expand(3, 1, 3)
    inside = actions_to_frame(actions, frame)
    assert torch.equal(inside[..., 0], actions[..., 0])
    assert torch.allclose(torch.linalg.vector_norm(inside[..., 1:], dim=-1), torch.full((3, 1), 0.05))
    with pytest.raises(ValueError, match="unknown frame 'sideways'"):
        window_frame(ropes()[:, 0], "sideways")


def test_mirror_reflects_only_the_chosen_windows_and_twice_is_the_identity():
    from ropedreamer_core.models.frames import mirror_y

    g = torch.Generator().manual_seed(0)
    points, actions = torch.randn(3, 4, 10, 3, generator=g), torch.randn(3, 3, 3, generator=g)
    which = torch.tensor([True, False, True])
    p, a = mirror_y(points, actions, which)
    assert torch.equal(p[1], points[1]) and torch.equal(a[1], actions[1])
    assert torch.equal(p[0, ..., 1], -points[0, ..., 1]) and torch.equal(p[0, ..., ::2], points[0, ..., ::2])
    assert torch.equal(a[2, :, 2], -actions[2, :, 2]) and torch.equal(a[2, :, :2], actions[2, :, :2])
    p2, a2 = mirror_y(p, a, which)
    assert torch.equal(p2, points) and torch.equal(a2, actions)


def test_reversal_renumbers_the_chosen_windows_from_the_other_end_and_keeps_the_links():
    from ropedreamer_core.models.frames import reverse_chain

    points = ropes(batch=3, steps=5)  # (B, T, L, 3), exact links
    n = points.shape[-2]
    actions = torch.tensor([[[3.0, 0.01, -0.02]] * (points.shape[1] - 1)] * points.shape[0])
    which = torch.tensor([True] + [False] * (points.shape[0] - 1))
    p, a = reverse_chain(points, actions, which)
    assert torch.equal(p[1:], points[1:]) and torch.equal(a[1:], actions[1:])
    # point i of the reversed rope is point L-i of the original; point 0 continues the last link
    assert torch.equal(p[0, :, 1:], points[0, :, 1:].flip(-2))
    assert torch.allclose(p[0, :, 0], 2 * points[0, :, -1] - points[0, :, -2])
    links = torch.linalg.vector_norm(p.diff(dim=-2), dim=-1)
    assert torch.allclose(links, torch.full_like(links, 0.01), atol=1e-6)
    assert torch.equal(a[0, :, 0], torch.full_like(a[0, :, 0], n - 1 - 3.0))
    assert torch.equal(a[0, :, 1:], actions[0, :, 1:])
    # twice gives the original back, but for point 0 (re-estimated from the links)
    p2, a2 = reverse_chain(p, a, which)
    assert torch.allclose(p2[..., 1:, :], points[..., 1:, :]) and torch.equal(a2, actions)
