"""Quaternionic kinematic chain (paper section IV-A): rope points <-> ``[p0, q1 ... q(L-1)]``.

A rope of L points has L-1 links; link i (1-based, as in the paper) joins point i-1 to point i.
Every link carries a frame F_i whose local +x axis is the link direction; F_0 is the world frame
(the fixed reference axis is world +x). The state vector is

    s = [p0 (3), q1 (4), ..., q(L-1) (4)]        size 3 + 4 (L - 1)

with q_i the rotation from frame F_{i-1} to frame F_i, expressed in F_{i-1} (F_i = F_{i-1} q_i).
Each q_i is the *minimal* (swing-only, no twist about +x) rotation taking +x to the link direction
seen in F_{i-1}, so the encoding of a rope is unique; quaternions are (w, x, y, z) with w >= 0.
A link folded exactly back (180 degrees) has no unique minimal rotation; it is encoded as the
half turn about the parent frame's +z axis.

Forward kinematics normalises every input quaternion first, so any network output decodes to a
rope whose links are exactly ``link_length_m`` long (to float precision). All functions are
batched over leading dimensions ``(...)`` and differentiable; numpy arrays are accepted too and
give numpy arrays back.
"""

from __future__ import annotations

import numpy as np
import torch

_EPS = 1e-12
_FOLD_EPS = 1e-6


def state_size(n_points: int) -> int:
    """Length of the state vector of a rope of ``n_points`` points."""
    return 3 + 4 * (n_points - 1)


def n_points_of(state_dim: int) -> int:
    """Inverse of :func:`state_size`; raises ``ValueError`` for sizes no rope has."""
    if state_dim < 7 or (state_dim - 3) % 4:
        raise ValueError(f"{state_dim} is not 3 + 4 (L - 1) for any rope length L >= 2")
    return (state_dim - 3) // 4 + 1


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``a b`` of quaternions ``(..., 4)`` (w, x, y, z)."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dim=-1,
    )


def quat_conjugate(q: torch.Tensor) -> torch.Tensor:
    return q * q.new_tensor([1.0, -1.0, -1.0, -1.0])


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * torch.linalg.cross(u, v, dim=-1)
    return v + w * t + torch.linalg.cross(u, t, dim=-1)


def quat_x_axis(q: torch.Tensor) -> torch.Tensor:
    """Image of +x under unit quaternions ``q (..., 4)``: the first rotation-matrix column."""
    w, x, y, z = q.unbind(-1)
    return torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], dim=-1)


def swing_from_x(v: torch.Tensor) -> torch.Tensor:
    """Minimal rotation (w >= 0, no twist about +x) taking +x to unit vectors ``v (..., 3)``."""
    vx, vy, vz = v.unbind(-1)
    q = torch.stack([1.0 + vx, torch.zeros_like(vx), -vz, vy], dim=-1)
    norm = torch.linalg.vector_norm(q, dim=-1, keepdim=True)
    folded = norm < _FOLD_EPS
    half_turn_z = q.new_tensor([0.0, 0.0, 0.0, 1.0]).expand_as(q)
    return torch.where(folded, half_turn_z, q / torch.where(folded, torch.ones_like(norm), norm))


def cumulative_product(q: torch.Tensor) -> torch.Tensor:
    """Prefix products ``q_1, q_1 q_2, ..., q_1 ... q_n`` along dim -2 of ``q (..., n, 4)``.

    Hillis-Steele scan: ceil(log2 n) batched products instead of n sequential ones.
    """
    out = q
    shift = 1
    n = q.shape[-2]
    while shift < n:
        head = out[..., :shift, :]
        tail = quat_multiply(out[..., :-shift, :], out[..., shift:, :])
        out = torch.cat([head, tail], dim=-2)
        shift *= 2
    return out


def _as_tensor(x):
    if isinstance(x, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float64)), True
    return x, False


def encode(points, link_length_m: float | None = None):
    """Rope points ``(..., L, 3)`` [m] -> state vectors ``(..., 3 + 4(L-1))``.

    ``link_length_m`` is not needed to encode (directions only); when given, the links are checked
    to have that length within 1 % and ``ValueError`` names the worst one otherwise.
    """
    pts, was_numpy = _as_tensor(points)
    if pts.ndim < 2 or pts.shape[-1] != 3 or pts.shape[-2] < 2:
        raise ValueError(f"points must have shape (..., L, 3) with L >= 2, got {tuple(pts.shape)}")
    links = pts[..., 1:, :] - pts[..., :-1, :]
    lengths = torch.linalg.vector_norm(links, dim=-1, keepdim=True)
    if link_length_m is not None:
        error = (lengths / link_length_m - 1.0).abs()
        if bool((error > 0.01).any()):
            raise ValueError(
                f"links deviate from the link length {link_length_m} m by up to {100 * float(error.max()):.1f} %"
            )
    directions = links / lengths.clamp_min(_EPS)
    # F_i = F_{i-1} q_i is sequential in the *encoder* (the local direction depends on F_{i-1})
    frame = directions.new_tensor([1.0, 0.0, 0.0, 0.0]).expand(*directions.shape[:-2], 4)
    quats = []
    for i in range(directions.shape[-2]):
        local = quat_rotate(quat_conjugate(frame), directions[..., i, :])
        q = swing_from_x(local)
        quats.append(q)
        frame = quat_multiply(frame, q)
    state = torch.cat([pts[..., 0, :], torch.stack(quats, dim=-2).flatten(-2)], dim=-1)
    return state.numpy() if was_numpy else state


def decode_with_frames(state, link_length_m: float):
    """Forward kinematics with the link frames: ``(points (..., L, 3) [m], frames (..., L-1, 4))``.

    ``frames[..., i, :]`` is the world orientation (w, x, y, z) of link i+1, whose +x axis runs
    from point i to point i+1. Numpy in, numpy out.
    """
    s, was_numpy = _as_tensor(state)
    n_points = n_points_of(s.shape[-1])
    p0 = s[..., :3]
    q = s[..., 3:].unflatten(-1, (n_points - 1, 4))
    q = q / torch.linalg.vector_norm(q, dim=-1, keepdim=True).clamp_min(_EPS)
    frames = cumulative_product(q)
    frames = frames / torch.linalg.vector_norm(frames, dim=-1, keepdim=True)
    steps = link_length_m * quat_x_axis(frames)
    points = torch.cat([p0.unsqueeze(-2), p0.unsqueeze(-2) + torch.cumsum(steps, dim=-2)], dim=-2)
    return (points.numpy(), frames.numpy()) if was_numpy else (points, frames)


def decode(state, link_length_m: float):
    """State vectors ``(..., 3 + 4(L-1))`` -> rope points ``(..., L, 3)`` [m] by forward kinematics.

    Quaternions need not be unit (they are normalised); every decoded link is exactly
    ``link_length_m`` long.
    """
    return decode_with_frames(state, link_length_m)[0]
