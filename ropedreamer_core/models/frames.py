"""The frame a model sees rope windows in.

Rope physics on a table does not depend on where the rope lies or which way it points, so a
window of states (and the actions in it) can be expressed relative to its first state:

- ``world``: as recorded;
- ``local``: translated so that the first state's base point (point 0) is at the XY origin;
- ``canonical``: ``local`` and rotated about z so that the first state's end-to-end direction
  (point 0 to point L-1, in XY) is +x. Displacements ``(dx, dy)`` rotate with it.

Forecasts are mapped back to the world frame with the same transform.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

FRAMES = ("world", "local", "canonical")


class WindowFrame(NamedTuple):
    """Per window: ``origin_xy (B, 2)`` [m] and ``yaw (B,)`` [rad] of the frame in the world."""

    origin_xy: torch.Tensor
    yaw: torch.Tensor


def window_frame(first_points: torch.Tensor, kind: str) -> WindowFrame:
    """The frame of windows whose first states are ``first_points (B, L, 3)`` [m]."""
    if kind not in FRAMES:
        raise ValueError(f"unknown frame {kind!r}; choose one of {', '.join(FRAMES)}")
    batch = first_points.shape[0]
    origin = first_points[:, 0, :2] if kind != "world" else first_points.new_zeros(batch, 2)
    if kind == "canonical":
        end_to_end = first_points[:, -1, :2] - first_points[:, 0, :2]
        yaw = torch.atan2(end_to_end[:, 1], end_to_end[:, 0])
    else:
        yaw = first_points.new_zeros(batch)
    return WindowFrame(origin, yaw)


def _rotate_xy(xy: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Rotate ``xy (B, ..., 2)`` by ``yaw (B,)`` [rad] about z."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    shape = (-1,) + (1,) * (xy.ndim - 2)
    c, s = c.reshape(shape), s.reshape(shape)
    return torch.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], dim=-1)


def points_to_frame(points: torch.Tensor, frame: WindowFrame) -> torch.Tensor:
    """World points ``(B, ..., L, 3)`` [m] -> the window frame."""
    shape = (points.shape[0],) + (1,) * (points.ndim - 2) + (2,)
    xy = _rotate_xy(points[..., :2] - frame.origin_xy.reshape(shape), -frame.yaw)
    return torch.cat([xy, points[..., 2:]], dim=-1)


def points_from_frame(points: torch.Tensor, frame: WindowFrame) -> torch.Tensor:
    """Window-frame points ``(B, ..., L, 3)`` [m] -> the world."""
    shape = (points.shape[0],) + (1,) * (points.ndim - 2) + (2,)
    xy = _rotate_xy(points[..., :2], frame.yaw) + frame.origin_xy.reshape(shape)
    return torch.cat([xy, points[..., 2:]], dim=-1)


def actions_to_frame(actions: torch.Tensor, frame: WindowFrame) -> torch.Tensor:
    """Actions ``(B, T, 3)`` ``[segment, dx, dy]`` with the displacement rotated into the frame."""
    return torch.cat([actions[..., :1], _rotate_xy(actions[..., 1:], -frame.yaw)], dim=-1)


def mirror_y(points: torch.Tensor, actions: torch.Tensor, which: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Reflect windows y -> -y where ``which (B,)`` is true: ``points (B, ..., L, 3)`` [m] and
    ``actions (B, T, 3)`` ``[segment, dx, dy]`` (dy negated). The table scene is symmetric under
    this reflection, so a mirrored window is another valid trajectory (crossings change sign)."""
    sign = torch.where(which, -1.0, 1.0).to(points.dtype)
    points = torch.cat(
        [points[..., :1], points[..., 1:2] * sign.reshape((-1,) + (1,) * (points.ndim - 1)), points[..., 2:]], dim=-1
    )
    actions = torch.cat([actions[..., :2], actions[..., 2:] * sign.reshape((-1,) + (1,) * (actions.ndim - 1))], dim=-1)
    return points, actions


def reverse_chain(
    points: torch.Tensor, actions: torch.Tensor, which: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Number the rope from its other end where ``which (B,)`` is true: ``points (B, ..., L, 3)``
    [m] are capsule start points, so the reversed rope's are the last capsule's end point, then
    points L-1 down to 1; actions ``(B, T, 3)`` ``[segment, dx, dy]`` move segment L-1-segment.

    The end point is not recorded: it continues the last link (a free end carries no bending
    moment; within 0.15 mm of the simulator's end point on bent, held ropes). A uniform rope is
    the same rope read from either end, so a reversed window is another trajectory of the scene,
    up to the solver's own error (the simulator builds its tree from the middle;
    docs/training.md, "Training recipes")."""
    n = points.shape[-2]
    end = 2 * points[..., -1:, :] - points[..., -2:-1, :]
    flipped = torch.cat([end, points[..., 1:, :].flip(-2)], dim=-2)
    mask = which.reshape((-1,) + (1,) * (points.ndim - 1))
    points = torch.where(mask, flipped, points)
    segment = torch.where(which.reshape(-1, 1), (n - 1) - actions[..., 0], actions[..., 0])
    return points, torch.cat([segment.unsqueeze(-1), actions[..., 1:]], dim=-1)
