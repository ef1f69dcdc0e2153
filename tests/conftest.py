"""Shared fixtures: one short simulated trajectory of the default 70-segment scene."""

from __future__ import annotations

import numpy as np
import pytest

from ropedreamer_core.sim import RopeSimulator
from ropedreamer_core.sim.protocol import run_trajectory, sample_trajectory_plan


@pytest.fixture(scope="session")
def short_trajectory():
    """(plan, trajectory) of 15 random held actions on the paper's rope, seed 3."""
    sim = RopeSimulator()
    plan = sample_trajectory_plan(np.random.default_rng(3), sim.scene.n_segments, 15)
    return plan, run_trajectory(sim, plan)
