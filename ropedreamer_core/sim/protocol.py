"""The dataset's trajectory protocol (paper section V-A, held reading; docs/simulation.md).

A trajectory: reset to a straight rope, grasp a random segment and lift it ``lift_height_m``
(the settled rope is s0), then T random actions. Each action translates the *held* segment by
``step_m`` in XY with a heading uniform in [0, 2 pi); the segment index of every action is the
held segment, so it is fixed per trajectory and random across trajectories.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ropedreamer_core.sim.simulator import RopeSimulator

ACTION_STEP_M = 0.05
"""Length of every action's XY translation in the paper [m]."""


@dataclasses.dataclass(frozen=True)
class TrajectoryPlan:
    """Grasped segment and the ``(T, 3)`` actions ``[segment, dx_m, dy_m]`` of one trajectory."""

    grasp_segment: int
    actions: np.ndarray


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """``states (T+1, L, 3)`` float32 [m] and ``actions (T, 3)`` float32 ``[segment, dx_m, dy_m]``;
    action t takes state t to state t+1."""

    states: np.ndarray
    actions: np.ndarray


def sample_trajectory_plan(
    rng: np.random.Generator, n_segments: int, n_actions: int, step_m: float = ACTION_STEP_M
) -> TrajectoryPlan:
    """Random grasped segment and ``n_actions`` headings uniform in [0, 2 pi)."""
    segment = int(rng.integers(n_segments))
    heading = rng.uniform(0.0, 2.0 * np.pi, size=n_actions)
    actions = np.stack(
        [np.full(n_actions, segment, dtype=np.float64), step_m * np.cos(heading), step_m * np.sin(heading)],
        axis=1,
    )
    return TrajectoryPlan(segment, actions)


def run_trajectory(sim: RopeSimulator, plan: TrajectoryPlan) -> Trajectory:
    """Execute ``plan`` from a reset; raises :class:`SimulationUnstable` if the physics fails."""
    sim.reset()
    sim.grasp(plan.grasp_segment)
    states = [sim.points()]
    for segment, dx, dy in plan.actions:
        sim.apply_action(int(segment), float(dx), float(dy))
        states.append(sim.points())
    return Trajectory(states=np.asarray(states, dtype=np.float32), actions=plan.actions.astype(np.float32))
