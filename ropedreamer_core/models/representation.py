"""How a model sees a rope state: as a quaternionic chain or as raw points.

- ``chain``: the state vector ``[p0 (3), q1 (4), ..., q(L-1) (4)]`` of
  :mod:`ropedreamer_core.kinematics` (size 3 + 4 (L - 1)); decoding is forward kinematics, so link
  lengths never change. RopeDreamer and the "GA-Net XS / Quat" ablation use it.
- ``points``: the L rope points flattened, ``(..., 3 L)`` [m]; decoding is a reshape, so nothing
  keeps the links at their length. The GA-Net and IN-BiLSTM baselines use it, as in their papers.

Both are also viewed per segment (:func:`to_tokens`): L tokens of ``token_size`` features, token
i describing point i (``points``) or link i with token 0 carrying ``p0`` (``chain``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ropedreamer_core import kinematics

REPRESENTATIONS = ("chain", "points")


def _check(kind: str) -> None:
    if kind not in REPRESENTATIONS:
        raise ValueError(f"unknown representation {kind!r}; choose one of {', '.join(REPRESENTATIONS)}")


def vector_size(kind: str, n_points: int) -> int:
    """Length of the vector of a rope of ``n_points`` points in representation ``kind``."""
    _check(kind)
    return kinematics.state_size(n_points) if kind == "chain" else 3 * n_points


def token_size(kind: str) -> int:
    """Features per segment token: 4 (a quaternion, or p0 padded) or 3 (a point)."""
    _check(kind)
    return 4 if kind == "chain" else 3


def to_vectors(points: torch.Tensor, kind: str) -> torch.Tensor:
    """Rope points ``(..., L, 3)`` [m] -> vectors ``(..., vector_size)``."""
    _check(kind)
    return kinematics.encode(points) if kind == "chain" else points.flatten(-2)


def to_points(vectors: torch.Tensor, kind: str, link_length_m: float) -> torch.Tensor:
    """Vectors ``(..., vector_size)`` -> rope points ``(..., L, 3)`` [m]."""
    _check(kind)
    return kinematics.decode(vectors, link_length_m) if kind == "chain" else vectors.unflatten(-1, (-1, 3))


def to_poses(vectors: torch.Tensor, kind: str, link_length_m: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Rope points ``(..., L, 3)`` [m] and the frames of the links ``(..., L-1, 4)`` (w, x, y, z),
    frame i with its +x axis from point i to point i+1 (:func:`kinematics.decode_with_frames`;
    for ``points`` the minimal rotation of world +x onto the link direction)."""
    _check(kind)
    if kind == "chain":
        return kinematics.decode_with_frames(vectors, link_length_m)
    points = to_points(vectors, kind, link_length_m)
    links = points[..., 1:, :] - points[..., :-1, :]
    return points, kinematics.swing_from_x(
        links / torch.linalg.vector_norm(links, dim=-1, keepdim=True).clamp_min(1e-12)
    )


def to_tokens(vectors: torch.Tensor, kind: str) -> torch.Tensor:
    """Vectors ``(..., vector_size)`` -> segment tokens ``(..., L, token_size)``."""
    _check(kind)
    if kind == "points":
        return vectors.unflatten(-1, (-1, 3))
    base = F.pad(vectors[..., :3], (0, 1)).unsqueeze(-2)
    return torch.cat([base, vectors[..., 3:].unflatten(-1, (-1, 4))], dim=-2)


def from_tokens(tokens: torch.Tensor, kind: str) -> torch.Tensor:
    """Inverse of :func:`to_tokens` (the padding feature of a chain's token 0 is dropped)."""
    _check(kind)
    if kind == "points":
        return tokens.flatten(-2)
    return torch.cat([tokens[..., 0, :3], tokens[..., 1:, :].flatten(-2)], dim=-1)
