"""tools/generate_split.py: one split of a spec, simulated alone, equals that split of the full generation."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from ropedreamer_core.data.dataset import load_dataset
from ropedreamer_core.data.generate import GenerationSpec, generate_dataset
from ropedreamer_core.sim import RopeSceneConfig

TOOL = Path(__file__).parents[1] / "tools" / "generate_split.py"


def _generate_split(out: Path, *flags: str) -> subprocess.CompletedProcess:
    args = [sys.executable, str(TOOL), "--segments", "10", "--out", str(out), *flags]
    return subprocess.run(args, capture_output=True, text=True, timeout=300)


def test_the_split_alone_is_that_split_of_the_whole_generation(tiny_dataset_dir, tmp_path):
    whole = load_dataset(tiny_dataset_dir)  # 5 trajectories x 20 actions, seed 1
    done = _generate_split(tmp_path / "val", "--trajectories", "5", "--actions", "20", "--seed", "1", "--split", "val")
    assert done.returncode == 0, done.stderr
    alone = load_dataset(tmp_path / "val")
    original = alone.manifest["subset"]["trajectories"]
    assert original == whole.split("val").tolist()
    assert alone.split("val").tolist() == list(range(len(original))) and alone.split("test").size == 0
    assert np.array_equal(alone.states, whole.states[original])
    assert np.array_equal(alone.actions, whole.actions[original])
    again = _generate_split(tmp_path / "val", "--trajectories", "5", "--actions", "20", "--seed", "1")
    assert again.returncode != 0 and "already holds a dataset" in again.stderr


def test_a_randomised_split_keeps_each_trajectorys_physics_draw(tmp_path):
    spec = GenerationSpec(10, 3, seed=2, randomize=True, scene=RopeSceneConfig(n_segments=10))
    generate_dataset(spec, tmp_path / "whole")
    whole = load_dataset(tmp_path / "whole")
    done = _generate_split(
        tmp_path / "test", "--trajectories", "10", "--actions", "3", "--seed", "2", "--randomize", "--workers", "2"
    )
    assert done.returncode == 0, done.stderr
    alone = load_dataset(tmp_path / "test")
    original = alone.manifest["subset"]["trajectories"]
    assert original == whole.split("test").tolist() and alone.manifest["subset"]["source_spec"]["randomize"]
    assert np.array_equal(alone.states, whole.states[original])
    assert [entry["trajectory"] for entry in alone.manifest["physics"]] == list(range(len(original)))
    draws = {entry["trajectory"]: entry for entry in whole.manifest["physics"]}
    for position, index in enumerate(original):
        expected = {k: v for k, v in draws[index].items() if k != "trajectory"}
        assert {k: v for k, v in alone.manifest["physics"][position].items() if k != "trajectory"} == expected
