"""Validation of what arrives from outside (ROS topics, files): action plans and rope states.

Each check raises ``ValueError`` with one line naming the problem, so a node can log it and go
on serving.
"""

from __future__ import annotations

import hashlib
import re

import numpy as np

from ropedreamer_core.messages.codec import PLAN_ID

_NAMED_PLAN = re.compile(rf"plan ({PLAN_ID})")


def plan_id(dims: list | None, plan: np.ndarray) -> str:
    """The identity of a plan: the name a planner gave it (first layout label ``plan <id>``), else
    ``h`` + 12 hex digits of a hash of its rows, so the sim and the predictor, which receive the
    same bytes, agree without being told. Identical unnamed plans share an id; the state each
    started from tells them apart."""
    match = _NAMED_PLAN.fullmatch(dims[0][0]) if dims else None
    if match:
        return match.group(1)
    return "h" + hashlib.sha1(np.ascontiguousarray(plan, dtype="<f8").tobytes()).hexdigest()[:12]


def parse_action_plan(
    values: np.ndarray,
    n_segments: int,
    max_step_m: float,
    dims: list | None = None,
    max_actions: int | None = None,
    held_segment: int | None = None,
) -> np.ndarray:
    """Flat ``values`` (rows ``[segment, dx_m, dy_m]``) -> a checked ``(N, 3)`` float64 plan.

    ``dims`` is the Float64MultiArray layout; when given with two dimensions it must say
    ``[N, 3]``. Refused: empty plans, a count that is not a multiple of 3, more than
    ``max_actions`` actions, NaN/inf, segments that are not integers in [0, n_segments) or (when
    ``held_segment`` is given) not the held one, displacements longer than ``max_step_m``.
    """
    values = np.asarray(values, dtype=np.float64).ravel()
    if values.size == 0:
        raise ValueError("empty action plan")
    if values.size % 3:
        raise ValueError(f"an action plan is rows [segment, dx, dy]: got {values.size} values, not a multiple of 3")
    if max_actions is not None and values.size // 3 > max_actions:
        raise ValueError(f"a plan of {values.size // 3} actions is longer than the limit of {max_actions}")
    if dims and len(dims) >= 2 and (dims[0][1] * dims[1][1] != values.size or dims[1][1] != 3):
        raise ValueError(
            f"layout says {dims[0][1]} x {dims[1][1]} but the plan holds {values.size} values in rows of 3"
        )
    plan = values.reshape(-1, 3)
    if not np.isfinite(plan).all():
        row = int(np.argwhere(~np.isfinite(plan))[0, 0])
        raise ValueError(f"action {row} holds NaN or inf")
    segment = plan[:, 0]
    bad = (segment != np.round(segment)) | (segment < 0) | (segment >= n_segments)
    if bad.any():
        row = int(np.argmax(bad))
        raise ValueError(f"action {row}: segment {segment[row]:g} is not an integer in [0, {n_segments - 1}]")
    if held_segment is not None and (segment != held_segment).any():
        row = int(np.argmax(segment != held_segment))
        raise ValueError(
            f"action {row} moves segment {segment[row]:g}, but the gripper holds segment {held_segment} "
            "(see rope/held_segment)"
        )
    step = np.hypot(plan[:, 1], plan[:, 2])
    if (step > max_step_m).any():
        row = int(np.argmax(step))
        raise ValueError(
            f"action {row}: displacement {1e3 * step[row]:.0f} mm exceeds the limit of {1e3 * max_step_m:.0f} mm"
        )
    return plan


def check_rope_state(positions: np.ndarray, n_points: int, link_length_m: float, tolerance: float = 0.1) -> np.ndarray:
    """``(L, 3)`` [m] rope points, checked: L = ``n_points``, finite, every link within
    ``tolerance`` (relative) of ``link_length_m``. Returns float64 points."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape != (n_points, 3):
        raise ValueError(f"a rope state needs {n_points} points, got {positions.shape[0] if positions.ndim else 0}")
    if not np.isfinite(positions).all():
        raise ValueError("rope state holds NaN or inf positions")
    links = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    worst = int(np.argmax(np.abs(links / link_length_m - 1.0))) if links.size else 0
    if links.size and abs(links[worst] / link_length_m - 1.0) > tolerance:
        raise ValueError(
            f"link {worst} is {1e3 * links[worst]:.1f} mm long, "
            f"not {1e3 * link_length_m:g} mm (+-{100 * tolerance:.0f}%)"
        )
    return positions
