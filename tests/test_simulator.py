"""The rope scene and the pick-and-place simulator: physical invariants in every recorded state."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from geometry import segment_distances

from ropedreamer_core.sim import MotionConfig, RopeSceneConfig, RopeSimulator, SimulationUnstable
from ropedreamer_core.sim.protocol import run_trajectory, sample_trajectory_plan

LINK_M = 0.010
RADIUS_M = 0.005


def test_scene_has_the_papers_parameters():
    sim = RopeSimulator()
    model = sim.model
    capsules = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    assert len(capsules) == 70
    assert np.allclose(model.geom_size[capsules, 0], RADIUS_M)  # 10 mm thick
    assert np.allclose(model.geom_size[capsules, 1], LINK_M / 2)  # 10 mm long between joint points
    assert np.allclose(model.geom_friction[capsules, 0], 0.8)
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    assert model.geom_friction[floor, 0] == pytest.approx(1.0)
    balls = model.jnt_type == mujoco.mjtJoint.mjJNT_BALL
    assert balls.sum() == 69
    assert np.allclose(model.jnt_stiffness[balls], 0.005)
    assert np.allclose(model.dof_damping[model.jnt_dofadr[balls]], 0.05)
    assert model.nexclude == 68  # i/i+2 pairs
    segment_mass = model.body_mass[sim._body_ids]
    assert np.allclose(segment_mass, 1000 * (np.pi * RADIUS_M**2 * LINK_M + 4 / 3 * np.pi * RADIUS_M**3))


@pytest.mark.parametrize("n_segments", [3, 10, 71])
def test_rest_state_is_a_straight_rope_of_equidistant_points(n_segments):
    sim = RopeSimulator(RopeSceneConfig(n_segments=n_segments, link_length_m=0.02))
    points = sim.points()
    assert points.shape == (n_segments, 3)
    assert np.allclose(np.linalg.norm(np.diff(points, axis=0), axis=1), 0.02, atol=1e-12)
    assert np.allclose(points[:, 1:], [0.0, RADIUS_M])


@pytest.mark.slow
def test_every_recorded_state_keeps_link_length_and_does_not_interpenetrate(short_trajectory):
    _, trajectory = short_trajectory
    states = trajectory.states.astype(np.float64)
    assert states.shape == (16, 70, 3)
    links = np.linalg.norm(np.diff(states, axis=1), axis=-1)
    assert np.abs(links - LINK_M).max() < 1e-5  # +-0.01 mm
    # capsule axes: point i to point i+1 (the last capsule's end is one link further along)
    ends = np.concatenate([states[:, 1:], 2 * states[:, -1:] - states[:, -2:-1]], axis=1)
    i, j = np.triu_indices(70, k=2)
    for state, end in zip(states, ends):
        gap = segment_distances(state[i], end[i], state[j], end[j])
        assert gap.min() > 2 * RADIUS_M - 1e-3, f"capsules {i[gap.argmin()]}/{j[gap.argmin()]} interpenetrate"
    assert states[..., 2].min() > RADIUS_M - 2e-3  # resting on, not sinking through, the table


def test_held_segment_moves_by_the_action(short_trajectory):
    plan, trajectory = short_trajectory
    g = plan.grasp_segment
    moved = trajectory.states[1:, g, :2] - trajectory.states[:-1, g, :2]
    assert np.abs(moved - plan.actions[:, 1:]).max() < 1e-3  # within 1 mm of (dx, dy)
    lift = trajectory.states[:, g, 2] - RADIUS_M
    assert np.allclose(lift, 0.05, atol=2e-3)  # held 50 mm up the whole trajectory


def test_same_plan_gives_identical_states():
    plan = sample_trajectory_plan(np.random.default_rng(7), 70, 3)
    first = run_trajectory(RopeSimulator(), plan)
    second = run_trajectory(RopeSimulator(), plan)
    assert np.array_equal(first.states, second.states)


def test_put_down_reading_releases_the_rope_on_the_table():
    sim = RopeSimulator(motion=MotionConfig(hold=False))
    sim.apply_action(20, 0.05, 0.0)
    assert sim.held_segment is None
    points = sim.points()
    assert points[:, 2].max() < RADIUS_M + 5e-3  # back on the table (it was lifted 50 mm)
    assert points[20, 0] - sim.scene.link_length_m * 20 == pytest.approx(-0.35 + 0.05, abs=3e-3)


def test_action_on_another_segment_regrasps():
    sim = RopeSimulator()
    sim.apply_action(5, 0.0, 0.05)
    sim.apply_action(60, 0.0, -0.05)
    assert sim.held_segment == 60
    points = sim.points()
    assert points[5, 2] < RADIUS_M + 2e-3  # put back down
    assert points[60, 2] == pytest.approx(RADIUS_M + 0.05, abs=2e-3)


def test_physics_state_round_trip_reproduces_the_next_action():
    sim = RopeSimulator()
    sim.apply_action(30, 0.03, 0.04)
    saved = sim.physics_state()
    sim.apply_action(30, -0.05, 0.0)
    expected = sim.points()
    sim.set_physics_state(saved)
    sim.apply_action(30, -0.05, 0.0)
    assert np.array_equal(sim.points(), expected)


def test_explosion_is_detected():
    sim = RopeSimulator()
    sim.data.qvel[:] = np.nan
    with pytest.raises(SimulationUnstable, match="non-finite"):
        sim.settle()
    sim.reset()
    sim.data.qvel[:3] = [50.0, 0.0, 0.0]  # m/s: the rope is flung off the table
    with pytest.raises(SimulationUnstable, match="m/s|workspace"):
        sim.settle()


@pytest.mark.parametrize(
    "segment, dx, dy, message",
    [(70, 0.0, 0.0, "segment"), (-1, 0.0, 0.0, "segment"), (2.5, 0.0, 0.0, "segment"), (3, np.nan, 0.0, "finite")],
)
def test_bad_actions_are_refused(segment, dx, dy, message):
    with pytest.raises(ValueError, match=message):
        RopeSimulator().apply_action(segment, dx, dy)


def test_bad_scene_configs_are_refused():
    with pytest.raises(ValueError, match="at least 3"):
        RopeSceneConfig(n_segments=2)
    with pytest.raises(ValueError, match="link_length_m"):
        RopeSceneConfig(link_length_m=0.0)
    with pytest.raises(ValueError, match="speed_m_s"):
        MotionConfig(speed_m_s=-1.0)


def test_the_scene_is_mirror_symmetric_as_the_mirror_augmentation_assumes():
    """y -> -y of the actions gives the y -> -y of the states: exactly on a short rope; on the
    paper's rope within the solver's own error after one action (bench-sim: 1.3 mm mean, 2.5 max)."""
    from ropedreamer_core.sim.protocol import TrajectoryPlan

    for n_segments, actions, tolerance_m in ((10, 6, 1e-9), (70, 1, 2.5e-3)):
        sim = RopeSimulator(RopeSceneConfig(n_segments=n_segments))
        plan = sample_trajectory_plan(np.random.default_rng(5), n_segments, actions)
        original = run_trajectory(sim, plan).states
        mirrored = run_trajectory(sim, TrajectoryPlan(plan.grasp_segment, plan.actions * [1, 1, -1])).states
        assert np.abs(original[..., 1]).max() > 0.02  # the rope did leave the x axis
        assert np.linalg.norm(original - mirrored * [1, -1, 1], axis=-1).max() < tolerance_m


def test_a_recorded_state_can_be_set_and_resimulated(short_trajectory):
    """set_rope puts the rope where a recorded state says (held where it is) and the recorded next
    action then gives the recorded next state within a few mm (velocities and twist are not
    recorded; the settled rope barely depends on them)."""
    plan, trajectory = short_trajectory
    sim = RopeSimulator()
    sim.set_rope(trajectory.states[6], plan.grasp_segment)
    assert sim.held_segment == plan.grasp_segment
    assert np.abs(sim.points() - trajectory.states[6]).max() < 1e-3
    segment, dx, dy = plan.actions[6]
    sim.apply_action(int(segment), float(dx), float(dy))
    assert np.sqrt(np.square(sim.points() - trajectory.states[7]).sum(-1).mean()) < 6e-3
    with pytest.raises(ValueError, match=r"expected \(70, 3\) points"):
        sim.set_rope(trajectory.states[6][:10], 0)


def test_bench_sim_compares_variants_on_the_same_actions_against_the_reference():
    """The converged reference run as a variant deviates by exactly 0 (same numerics, same
    states); every variant moves the 50 mm of an action in 0.125 s (0.4 m/s: 25 steps of 5 ms,
    125 of the reference's 1 ms) and its profile accounts for all of its wall time."""
    from ropedreamer_core.sim.bench import REFERENCE_SETTLE_M_S, benchmark_simulator

    scene = RopeSceneConfig(n_segments=10)
    variants = {
        "default": (scene, MotionConfig()),
        "reference": (scene.converged_reference(), MotionConfig(settle_speed_m_s=REFERENCE_SETTLE_M_S)),
        "universal": (RopeSceneConfig(n_segments=10, joints="universal"), MotionConfig()),
    }
    results = benchmark_simulator(n_actions=3, seed=2, variants=variants)
    assert results["reference"].deviation_m.tolist() == [0.0, 0.0, 0.0]
    assert 0 < results["universal"].deviation_m.max() < 0.02  # from its own pose, against the ball rope
    assert 0 < results["default"].deviation_m.max() < 0.02  # a short rope: up to ~1 cm
    for name, result in results.items():
        assert result.motion_steps.tolist() == [round(0.125 / variants[name][0].timestep_s)] * 3
        assert (result.settle_steps > 0).all()
        summary = result.summary()
        shares = [summary[f"share_{k}"] for k in ("position", "velocity", "actuation", "constraint", "advance")]
        assert sum(shares) + summary["share_python"] == pytest.approx(1.0)
        assert summary["share_constraint"] > 0.1 and summary["share_python"] > 0


@pytest.fixture(scope="module")
def universal_after_actions():
    """A universal-joint rope (no twist) after 6 random held actions, and the plan."""
    sim = RopeSimulator(RopeSceneConfig(joints="universal"))
    plan = sample_trajectory_plan(np.random.default_rng(3), 70, 6)
    return sim, plan, run_trajectory(sim, plan).states


def test_universal_joints_bend_without_twist_and_keep_the_ropes_invariants(universal_after_actions):
    """Two hinges (z, then y) with the ball joint's stiffness and damping per joint: 2 of its 3
    degrees of freedom, links still exactly one length apart, the held point moved by each action."""
    sim, plan, states = universal_after_actions
    model = sim.model
    hinges = model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
    assert hinges.sum() == 2 * 69 and (model.jnt_type == mujoco.mjtJoint.mjJNT_BALL).sum() == 0
    assert model.nv == 6 + 2 * 69  # the ball rope has 6 + 3 * 69
    assert np.allclose(model.jnt_stiffness[hinges], 0.005) and np.allclose(model.dof_damping[6:], 0.05)
    links = np.linalg.norm(np.diff(states, axis=1), axis=-1)
    assert np.abs(links - LINK_M).max() < 1e-5
    g = plan.grasp_segment
    moved = states[1:, g, :2] - states[:-1, g, :2]
    assert np.abs(moved - plan.actions[:, 1:]).max() < 1e-3


def test_a_rope_takes_another_scenes_pose_exactly_and_a_recorded_state_with_universal_joints(
    universal_after_actions,
):
    """match_pose gives the ball rope the universal one's points and grasp (the bench's reference
    start); set_rope places a universal rope on recorded points (within the settling it does)."""
    universal, plan, states = universal_after_actions
    mujoco.mj_kinematics(universal.model, universal.data)  # its frames at its qpos (as match_pose takes them)
    ball = RopeSimulator()
    ball.match_pose(universal)
    assert np.abs(ball.points() - universal.points()).max() < 1e-12
    assert ball.held_segment == plan.grasp_segment
    again = RopeSimulator(RopeSceneConfig(joints="universal"))
    again.match_pose(universal)  # hinge angles solved from the frames: the same frames back
    assert np.abs(again.data.xquat - universal.data.xquat).max() < 1e-12
    placed = RopeSimulator(RopeSceneConfig(joints="universal"))
    placed.set_rope(states[-1], plan.grasp_segment)
    assert np.abs(placed.points() - states[-1]).max() < 1e-3
    with pytest.raises(ValueError, match="a rope of 10 segments"):
        ball.match_pose(RopeSimulator(RopeSceneConfig(n_segments=10)))


def test_the_joints_enter_a_manifest_only_when_they_are_not_the_papers():
    """Manifests written before the field existed keep their hash (and resume)."""
    from ropedreamer_core.data.generate import GenerationSpec

    paper = GenerationSpec(4).to_dict()["scene"]
    assert "joints" not in paper and RopeSceneConfig(**paper) == RopeSceneConfig()
    universal = GenerationSpec(4, scene=RopeSceneConfig(joints="universal")).to_dict()["scene"]
    assert universal["joints"] == "universal" and RopeSceneConfig(**universal).joints == "universal"
    with pytest.raises(ValueError, match="joints must be one of ball, universal"):
        RopeSceneConfig(joints="hinge")


@pytest.mark.slow
def test_a_rope_read_from_its_other_end_moves_as_the_reversal_augmentation_assumes():
    """Grasping segment L-1-u of the rope turned end for end (a half turn about z: the reset rope
    is straight and centred) gives, read backwards, the trajectory of grasping u, as closely as
    the solver's own error allows (its tree is rooted at the middle segment, which reversal moves
    by one): measured 1.1-1.8 mm mean after one action and 1.4-2.5 mm after three, where 12
    instead of 10 solver iterations move the same trajectories by 0.2-2.6 mm. The unrecorded end
    point, continued from the last link, is within 0.15 mm of the simulator's on the bent ropes."""
    import torch

    from ropedreamer_core.kinematics import quat_x_axis
    from ropedreamer_core.models.frames import reverse_chain
    from ropedreamer_core.sim.protocol import TrajectoryPlan

    n = 70
    sim = RopeSimulator(RopeSceneConfig(n_segments=n))
    for seed in (5, 8):
        plan = sample_trajectory_plan(np.random.default_rng(seed), n, 3)
        original = run_trajectory(sim, plan).states
        turned_plan = TrajectoryPlan(n - 1 - plan.grasp_segment, plan.actions * [-1, -1, -1] + [n - 1, 0, 0])
        turned = run_trajectory(sim, turned_plan)
        states, actions = reverse_chain(
            torch.from_numpy(turned.states)[None] * torch.tensor([-1.0, -1.0, 1.0]),  # (x, y, z)
            torch.from_numpy(turned.actions)[None] * torch.tensor([1.0, -1.0, -1.0]),  # (segment, dx, dy)
            torch.tensor([True]),
        )
        assert np.array_equal(actions[0].numpy(), plan.actions.astype(np.float32))
        assert np.abs(original[..., 1]).max() > 0.02  # the rope did leave the x axis
        mean_distance = np.linalg.norm(states[0].numpy() - original, axis=-1).mean(-1)
        assert mean_distance[1] < 2.5e-3 and mean_distance.max() < 3e-3
    # the end point a reversed window starts from, on the bent rope the last trajectory left
    last_axis = quat_x_axis(torch.from_numpy(sim.orientations()[-1])).numpy()
    end = sim.points()[-1] + sim.scene.link_length_m * last_axis
    points = sim.points()
    assert np.abs(points[:, 2] - points[0, 2]).max() > 0.02  # lifted and bent, not straight
    assert np.linalg.norm(2 * points[-1] - points[-2] - end) < 1.5e-4
