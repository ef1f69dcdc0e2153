"""The quaternionic kinematic chain: exact round trips, exact link lengths, degenerate ropes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropedreamer_core import kinematics


def random_chain(rng: np.random.Generator, batch: int, n_points: int, link_m: float, bend: float) -> np.ndarray:
    """Random ropes ``(batch, n_points, 3)``: each link turns from the last by up to ``bend`` rad."""
    direction = rng.normal(size=(batch, 3))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    links = [direction]
    for _ in range(n_points - 2):
        kick = rng.normal(size=(batch, 3))
        kick -= (kick * direction).sum(-1, keepdims=True) * direction
        kick /= np.linalg.norm(kick, axis=-1, keepdims=True)
        angle = rng.uniform(0.0, bend, size=(batch, 1))
        direction = np.cos(angle) * direction + np.sin(angle) * kick
        links.append(direction)
    steps = link_m * np.stack(links, axis=1)
    start = rng.normal(scale=0.2, size=(batch, 1, 3))
    return np.concatenate([start, start + np.cumsum(steps, axis=1)], axis=1)


@pytest.mark.parametrize(("n_points", "link_m"), [(10, 0.01), (70, 0.01), (200, 0.01), (70, 0.025), (10, 1.0)])
def test_round_trip_of_random_chains_is_exact(n_points, link_m):
    points = random_chain(np.random.default_rng(n_points), 64, n_points, link_m, bend=2.5)
    state = kinematics.encode(points, link_length_m=link_m)
    assert state.shape == (64, kinematics.state_size(n_points))
    back = kinematics.decode(state, link_m)
    assert np.abs(back - points).max() <= 1e-12 * max(1.0, np.abs(points).max())  # float64: measured 2e-16 to 1.4e-14
    quats = state[:, 3:].reshape(64, n_points - 1, 4)
    assert np.allclose(np.linalg.norm(quats, axis=-1), 1.0, atol=1e-12)
    assert (quats[..., 0] >= 0).all()  # sign-canonical


def test_round_trip_of_simulated_states_is_within_1e_12_m():
    from ropedreamer_core.sim import RopeSimulator
    from ropedreamer_core.sim.protocol import sample_trajectory_plan

    sim = RopeSimulator()
    plan = sample_trajectory_plan(np.random.default_rng(3), sim.scene.n_segments, 3)
    sim.grasp(plan.grasp_segment)
    states = [sim.points()]  # float64, as the simulator computes them (the datasets store float32)
    for segment, dx, dy in plan.actions:
        sim.apply_action(int(segment), dx, dy)
        states.append(sim.points())
    back = kinematics.decode(kinematics.encode(np.stack(states), link_length_m=0.01), 0.01)
    assert np.abs(back - np.stack(states)).max() <= 1e-12  # measured 3e-16


def test_float32_torch_round_trip_stays_below_1e_5_m(short_trajectory):
    _, trajectory = short_trajectory
    points = torch.from_numpy(trajectory.states)  # float32, as the models see them
    back = kinematics.decode(kinematics.encode(points), 0.01)
    assert back.dtype == torch.float32
    assert (back - points).abs().max().item() <= 1e-5


def test_minimal_rotations_have_no_twist_about_the_parent_link():
    points = random_chain(np.random.default_rng(1), 16, 30, 0.01, bend=1.0)
    quats = kinematics.encode(points)[:, 3:].reshape(16, 29, 4)
    assert np.abs(quats[..., 1]).max() < 1e-12  # the x (link axis) component of a swing is zero


@pytest.mark.parametrize(("dtype", "rtol"), [(torch.float64, 1e-12), (torch.float32, 1e-4)])
def test_any_network_output_decodes_to_exact_link_lengths(dtype, rtol):
    raw = torch.randn(32, kinematics.state_size(70), dtype=dtype) * 3.0  # not unit, any sign
    raw[:, :3] *= 0.1  # a base position on a table, in metres
    points = kinematics.decode(raw, 0.01)
    lengths = torch.linalg.vector_norm(points[:, 1:] - points[:, :-1], dim=-1)
    assert torch.allclose(lengths, torch.full_like(lengths, 0.01), rtol=rtol, atol=0)
    assert torch.equal(points[:, 0], raw[:, :3])


def test_decoding_is_differentiable_everywhere_a_network_can_land():
    raw = torch.randn(8, kinematics.state_size(10), requires_grad=True)
    kinematics.decode(raw, 0.01).square().sum().backward()
    assert torch.isfinite(raw.grad).all() and raw.grad.abs().sum() > 0


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_straight_rope_along_any_axis(axis, sign):
    points = np.zeros((20, 3))
    points[:, axis] = sign * 0.01 * np.arange(20)
    state = torch.from_numpy(kinematics.encode(points)).requires_grad_(True)
    back = kinematics.decode(state, 0.01)
    back.sum().backward()
    assert np.abs(back.detach().numpy() - points).max() < 1e-12
    assert torch.isfinite(state.grad).all()
    # all links after the first are the identity rotation
    assert np.allclose(state.detach().numpy()[3 + 4 :].reshape(-1, 4), [1, 0, 0, 0])


def test_fully_folded_rope_round_trips_without_nan():
    points = np.zeros((9, 3))
    points[:5, 0] = 0.01 * np.arange(5)
    points[5:, 0] = 0.01 * np.arange(3, -1, -1)  # folds back onto itself at point 4
    points[5:, 1] = 1e-13
    state = kinematics.encode(points)
    assert np.isfinite(state).all()
    assert np.abs(kinematics.decode(state, 0.01) - points).max() < 1e-9


def test_encode_refuses_points_that_are_not_a_chain_of_the_link_length():
    with pytest.raises(ValueError, match="link length"):
        kinematics.encode(np.array([[0, 0, 0], [0.01, 0, 0], [0.03, 0, 0]]), link_length_m=0.01)
    with pytest.raises(ValueError, match=r"\(\.\.\., L, 3\)"):
        kinematics.encode(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="3 \\+ 4"):
        kinematics.decode(np.zeros(8), 0.01)
