"""Shared fixtures: one short simulated trajectory of the default 70-segment scene, small datasets,
the README's quick-start code blocks."""

from __future__ import annotations

import re
from pathlib import Path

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


def _generate_small(tmp_path_factory, name: str, n_trajectories: int, n_actions: int, seed: int):
    """A dataset of a 10-segment rope in a fresh temporary directory."""
    from ropedreamer_core.data.generate import GenerationSpec, generate_dataset
    from ropedreamer_core.sim import RopeSceneConfig

    out = tmp_path_factory.mktemp(name)
    spec = GenerationSpec(
        n_trajectories, n_actions, seed, shard_size=n_trajectories, scene=RopeSceneConfig(n_segments=10)
    )
    generate_dataset(spec, out)
    return out


@pytest.fixture(scope="session")
def tiny_dataset_dir(tmp_path_factory):
    """A 5-trajectory x 20-action dataset of a 10-segment rope (split 3/1/1)."""
    return _generate_small(tmp_path_factory, "tiny10", 5, 20, seed=1)


@pytest.fixture(scope="session")
def long_dataset_dir(tmp_path_factory):
    """3 trajectories x 60 actions of a 10-segment rope: long enough for 5 + 50 step rollouts."""
    return _generate_small(tmp_path_factory, "long10", 3, 60, seed=4)


@pytest.fixture(scope="session")
def curve_dataset_dir(tmp_path_factory):
    """5 trajectories x 55 actions of a 10-segment rope: 3 to train on, each long enough for a rollout."""
    return _generate_small(tmp_path_factory, "curve10", 5, 55, seed=6)


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    """The test models are tiny: one thread is faster than two and leaves a core to the rest."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def quick_start():
    """``quick_start(title)``: the code block under the README's ``## Quick start: <title>``, as written."""
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()

    def block(title: str) -> str:
        section = re.search(rf"^## Quick start: {title}\n(.*?)(?=^## )", readme, re.S | re.M)
        assert section, f"the README has no section 'Quick start: {title}'"
        code = re.search(r"^```\w+\n(.*?)^```", section.group(1), re.S | re.M)
        assert code, f"'Quick start: {title}' has no code block"
        return code.group(1)

    return block
