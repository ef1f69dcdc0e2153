"""Pick-and-place rope simulator on top of the MJCF scene.

A gripper (a mocap body) is welded to a grasped capsule and moved along straight lines with a
smooth (cubic smoothstep) speed profile; after every motion the rope settles until every recorded
point moves slower than ``settle_speed_m_s``, checked every ``settle_check_interval_s``, or the
``settle_timeout_s`` cap is reached.

Recorded state: the L joint points at the *start* of each capsule (the point shared with the
previous capsule; for segment 0 its free end), shape ``(L, 3)`` in metres. Consecutive points are
exactly one link length apart because the capsules are rigid and joined by ball joints. Segment
orientations are the capsules' world quaternions ``(L, 4)`` (w, x, y, z), local +x along the rope.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import mujoco
import numpy as np

from ropedreamer_core.sim.scene import (
    GRIPPER_BODY,
    UNIVERSAL_AXES,
    RopeSceneConfig,
    body_name,
    build_scene_xml,
    weld_name,
)

MAX_SPEED_M_S = 5.0
"""Any body faster than this is taken as a numerical explosion."""
WORKSPACE_HALF_WIDTH_M = 1.9
"""The floor plane is 2 m x 2 m around the origin; the rope must stay on it."""
_INSTABILITY_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)


class SimulationUnstable(RuntimeError):
    """The physics produced NaN, an explosion or left the workspace."""


@dataclasses.dataclass(frozen=True)
class MotionConfig:
    """How the gripper moves and when the rope counts as settled (metres, seconds).

    ``hold``: keep the grasped segment lifted between actions (the reading of the paper used for
    the dataset, docs/simulation.md); when False every action ends by lowering the segment to the table
    height it was picked from, releasing it and settling.
    """

    lift_height_m: float = 0.05
    speed_m_s: float = 0.4
    settle_speed_m_s: float = 0.01
    settle_check_interval_s: float = 0.01
    settle_timeout_s: float = 3.0
    hold: bool = True

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.type == "float" and not value > 0:
                raise ValueError(f"{field.name} must be positive, got {value}")


@dataclasses.dataclass
class StepCounter:
    """Physics steps spent, split by phase."""

    motion: int = 0
    settle: int = 0

    @property
    def total(self) -> int:
        return self.motion + self.settle


class RopeSimulator:
    """The paper's rope scene with pick-and-place actions ``(segment, dx, dy)``."""

    def __init__(self, scene: RopeSceneConfig | None = None, motion: MotionConfig | None = None):
        self.scene = scene or RopeSceneConfig()
        self.motion = motion or MotionConfig()
        self.model = mujoco.MjModel.from_xml_string(build_scene_xml(self.scene))
        self.data = mujoco.MjData(self.model)
        n = self.scene.n_segments
        self._body_ids = np.array(
            [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body_name(i)) for i in range(n)]
        )
        self._weld_ids = np.array(
            [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_EQUALITY, weld_name(i)) for i in range(n)]
        )
        gripper = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, GRIPPER_BODY)
        self._mocap_id = int(self.model.body_mocapid[gripper])
        self._half_link_m = self.scene.link_length_m / 2
        self.steps = StepCounter()
        self.held_segment: int | None = None
        self._pick_height_m = 0.0
        self.reset()

    # ----------------------------------------------------------------- read-outs
    def points(self) -> np.ndarray:
        """Recorded rope state: start point of every capsule, ``(L, 3)`` float64 [m]."""
        # centre minus half a link along the body's x axis (xmat's first column); no BLAS call,
        # whose idle OpenBLAS threads would spin on the cores the simulation needs
        axis = self.data.xmat[self._body_ids][:, 0::3]
        return self.data.xpos[self._body_ids] - self._half_link_m * axis

    def orientations(self) -> np.ndarray:
        """World orientation of every capsule, ``(L, 4)`` (w, x, y, z); local +x along the rope."""
        return self.data.xquat[self._body_ids].copy()

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    # ------------------------------------------------------------- state control
    def reset(self) -> None:
        """Straight rope at rest along +x centred at the origin, nothing grasped."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.eq_active[:] = 0
        self.held_segment = None
        self.steps = StepCounter()
        mujoco.mj_forward(self.model, self.data)

    def physics_state(self) -> np.ndarray:
        """Full simulation state (positions, velocities, mocap, active welds) as one vector."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        held = -1 if self.held_segment is None else self.held_segment
        return np.concatenate([state, [held, self._pick_height_m]])

    def set_physics_state(self, state: np.ndarray) -> None:
        """Restore a vector from :meth:`physics_state` (also across solver settings of one scene)."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        mujoco.mj_setState(self.model, self.data, np.asarray(state[:-2], dtype=np.float64), spec)
        held = int(state[-2])
        self.held_segment = None if held < 0 else held
        self._pick_height_m = float(state[-1])
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ actions
    def grasp(self, segment: int) -> None:
        """Weld the gripper to ``segment`` where it lies, lift it ``lift_height_m`` and settle."""
        self._check_segment(segment)
        if self.held_segment is not None:
            self.place()
        self._weld(segment)
        self._move_gripper(np.array([0.0, 0.0, self.motion.lift_height_m]))
        self.settle()

    def set_rope(self, points: np.ndarray, held_segment: int) -> None:
        """Put the rope at rest in the shape of recorded ``points (L, 3)`` [m], held by the gripper
        at ``held_segment`` where it is, and settle (to re-simulate from a recorded state).

        Each capsule points along its link with no twist; the last capsule, whose end point is not
        recorded, continues the last link."""
        points = np.asarray(points, dtype=np.float64)
        if points.shape != (self.scene.n_segments, 3):
            raise ValueError(f"expected ({self.scene.n_segments}, 3) points, got {points.shape}")
        self._check_segment(held_segment)
        links = np.diff(points, axis=0)
        directions = links / np.linalg.norm(links, axis=1, keepdims=True)
        directions = np.vstack([directions, directions[-1:]])
        root = self.scene.root_segment
        self._place(
            points[root] + 0.5 * self.scene.link_length_m * directions[root], [_swing_from_x(d) for d in directions]
        )
        self.steps = StepCounter()
        self._weld(held_segment)
        self._pick_height_m = self.scene.radius_m
        self.settle()

    def match_pose(self, other: "RopeSimulator") -> None:
        """Put the rope at rest in ``other``'s pose (same capsule frames; velocities zero) with the
        same grasp, without settling: to run a scene with other joints from the same state (the
        converged reference of ``bench-sim``). Into universal joints the capsules' twist is lost."""
        if other.scene.n_segments != self.scene.n_segments:
            raise ValueError(f"a rope of {other.scene.n_segments} segments, this one has {self.scene.n_segments}")
        current = copy.copy(other.data)  # frames of its qpos now (after a step xpos lags one step)
        mujoco.mj_kinematics(other.model, current)
        centre = current.xpos[other._body_ids[other.scene.root_segment]].copy()
        self._place(centre, list(current.xquat[other._body_ids].copy()))
        self.data.mocap_pos[:] = other.data.mocap_pos
        self.data.mocap_quat[:] = other.data.mocap_quat
        self.data.eq_active[:] = other.data.eq_active
        self.held_segment, self._pick_height_m = other.held_segment, other._pick_height_m
        self.steps = StepCounter()
        mujoco.mj_forward(self.model, self.data)

    def _place(self, root_centre_m: np.ndarray, frames: list[np.ndarray]) -> None:
        """Reset to the rope whose root capsule is centred at ``root_centre_m (3,)`` and whose capsules
        have the world ``frames`` (L quaternions (w, x, y, z), local +x along the capsule), nothing
        grasped. Ball joints take the frames exactly; universal joints, from the root outward,
        the frames that point each capsule along its frame's x axis without twist."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.eq_active[:] = 0
        root = self.scene.root_segment
        placed = {root: np.asarray(frames[root], dtype=np.float64)}
        address = self.model.jnt_qposadr[self.model.body_jntadr[self._body_ids[root]]]
        self.data.qpos[address : address + 3] = root_centre_m
        self.data.qpos[address + 3 : address + 7] = placed[root]
        outward = [*range(root + 1, self.scene.n_segments), *range(root - 1, -1, -1)]
        for i in outward:  # each after its parent (the neighbour towards the root)
            parent = placed[i - 1 if i > root else i + 1]
            relative = _quat_mul(_conjugate(parent), np.asarray(frames[i], dtype=np.float64))
            joint = self.model.body_jntadr[self._body_ids[i]]
            address = self.model.jnt_qposadr[joint]
            if self.scene.joints == "ball":  # the rotation from the parent's frame
                self.data.qpos[address : address + 4] = relative
                placed[i] = np.asarray(frames[i], dtype=np.float64)
            else:  # hinge angles about z, then y, that point the capsule along its frame's x
                # (yaw in (-pi, pi], pitch in [-pi/2, pi/2]: the same points, whichever angles made them)
                x = _rotate(relative, np.array([1.0, 0.0, 0.0]))
                yaw, pitch = math.atan2(x[1], x[0]), math.atan2(-x[2], math.hypot(x[0], x[1]))
                self.data.qpos[address] = yaw
                self.data.qpos[self.model.jnt_qposadr[joint + 1]] = pitch
                turn = _quat_mul(_axis_angle(UNIVERSAL_AXES[0], yaw), _axis_angle(UNIVERSAL_AXES[1], pitch))
                placed[i] = _quat_mul(parent, turn)
        mujoco.mj_forward(self.model, self.data)

    def _weld(self, segment: int) -> None:
        """Weld the gripper to ``segment``'s recorded point where it is now."""
        body = self._body_ids[segment]
        self.data.mocap_pos[self._mocap_id] = self.points()[segment]
        self.data.mocap_quat[self._mocap_id] = self.data.xquat[body]
        self.data.eq_active[self._weld_ids[segment]] = 1
        self.held_segment = segment
        self._pick_height_m = float(self.data.xpos[body][2])

    def place(self) -> None:
        """Lower the held segment to the height it was picked from, release it and settle."""
        if self.held_segment is None:
            return
        lower = self._pick_height_m - self.data.mocap_pos[self._mocap_id][2]
        self._move_gripper(np.array([0.0, 0.0, lower]))
        self.data.eq_active[self._weld_ids[self.held_segment]] = 0
        self.held_segment = None
        self.settle()

    def apply_action(self, segment: int, dx_m: float, dy_m: float) -> None:
        """Pick-and-place action: grasp ``segment`` (unless it is already held), translate it by
        ``(dx_m, dy_m)`` in XY, settle; without ``hold`` also put it down and release it."""
        if not (math.isfinite(dx_m) and math.isfinite(dy_m)):
            raise ValueError(f"displacement must be finite, got ({dx_m}, {dy_m})")
        self._check_segment(segment)
        if self.held_segment != segment:
            self.grasp(segment)
        self._move_gripper(np.array([dx_m, dy_m, 0.0]))
        self.settle()
        if not self.motion.hold:
            self.place()

    def settle(self) -> None:
        """Step until every point is slower than ``settle_speed_m_s`` or the time cap is hit."""
        interval = max(1, round(self.motion.settle_check_interval_s / self.model.opt.timestep))
        max_checks = max(1, math.ceil(self.motion.settle_timeout_s / (interval * self.model.opt.timestep)))
        threshold_m = self.motion.settle_speed_m_s * interval * self.model.opt.timestep
        before = self.points()
        for _ in range(max_checks):
            for _ in range(interval):
                mujoco.mj_step(self.model, self.data)
            self.steps.settle += interval
            self._check_stable()
            after = self.points()
            if np.max(np.abs(after - before)) < threshold_m:
                return
            before = after

    # ---------------------------------------------------------------- internals
    def _check_segment(self, segment: int) -> None:
        if not (0 <= segment < self.scene.n_segments) or int(segment) != segment:
            raise ValueError(f"segment must be an integer in [0, {self.scene.n_segments - 1}], got {segment}")

    def _move_gripper(self, delta_m: np.ndarray) -> None:
        """Move the gripper by ``delta_m`` [m] at mean speed ``speed_m_s`` with a smoothstep profile."""
        distance = float(np.linalg.norm(delta_m))
        if distance == 0.0:
            return
        dt = self.model.opt.timestep
        n_steps = max(1, math.ceil(distance / self.motion.speed_m_s / dt))
        start = self.data.mocap_pos[self._mocap_id].copy()
        for k in range(1, n_steps + 1):
            tau = k / n_steps
            self.data.mocap_pos[self._mocap_id] = start + delta_m * (tau * tau * (3.0 - 2.0 * tau))
            mujoco.mj_step(self.model, self.data)
        self.steps.motion += n_steps
        self._check_stable()

    def _check_stable(self) -> None:
        # MuJoCo resets the data by itself when it meets NaN/inf, leaving only a warning count
        for warning in _INSTABILITY_WARNINGS:
            if self.data.warning[warning].number > 0:
                raise SimulationUnstable(f"non-finite state ({warning.name}) at t={self.data.time:.3f} s")
        qpos, qvel = self.data.qpos, self.data.qvel
        if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel))):
            raise SimulationUnstable(f"non-finite state at t={self.data.time:.3f} s")
        speed = float(np.max(np.abs(self.data.cvel[self._body_ids, 3:])))
        if speed > MAX_SPEED_M_S:
            raise SimulationUnstable(
                f"body speed {speed:.2f} m/s above {MAX_SPEED_M_S} m/s at t={self.data.time:.3f} s"
            )
        points = self.points()
        if np.max(np.abs(points[:, :2])) > WORKSPACE_HALF_WIDTH_M or np.min(points[:, 2]) < -self.scene.radius_m:
            raise SimulationUnstable(f"rope left the workspace or fell through the table at t={self.data.time:.3f} s")


def _swing_from_x(direction: np.ndarray) -> np.ndarray:
    """The minimal rotation (w, x, y, z) taking +x onto the unit ``direction`` (3,)."""
    w = 1.0 + direction[0]
    if w < 1e-9:  # pointing back along -x: a half turn about z
        return np.array([0.0, 0.0, 0.0, 1.0])
    q = np.array([w, 0.0, -direction[2], direction[1]])
    return q / np.linalg.norm(q)


def _conjugate(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, v, q)
    return out


def _axis_angle(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_axisAngle2Quat(out, np.asarray(axis), angle)
    return out
