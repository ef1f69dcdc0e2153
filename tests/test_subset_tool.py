"""tools/subset_dataset.py: chosen trajectories of a finished or unfinished dataset as a test split."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from ropedreamer_core.data.dataset import load_dataset

TOOL = Path(__file__).parents[1] / "tools" / "subset_dataset.py"


def _subset(source: Path, out: Path, *takes: str, role: str = "test") -> subprocess.CompletedProcess:
    args = [sys.executable, str(TOOL), str(source), str(out), f"--as={role}"] + [f"--take={t}" for t in takes]
    return subprocess.run(args, capture_output=True, text=True, timeout=120)


def test_the_picked_trajectories_become_the_test_split(tiny_dataset_dir, tmp_path):
    source = load_dataset(tiny_dataset_dir)
    done = _subset(tiny_dataset_dir, tmp_path / "sub", "test", "train:1:3")
    assert done.returncode == 0, done.stderr
    chosen = sorted([*source.split("test"), *source.split("train")[1:3]])
    subset = load_dataset(tmp_path / "sub")
    assert subset.manifest["subset"]["trajectories"] == chosen
    assert subset.split("test").tolist() == list(range(len(chosen))) and subset.split("train").size == 0
    assert np.array_equal(subset.states, source.states[chosen])
    assert np.array_equal(subset.actions, source.actions[chosen])


def test_an_unfinished_generation_gives_the_trajectories_it_has(tiny_dataset_dir, tmp_path):
    unfinished = tmp_path / "unfinished"
    shutil.copytree(tiny_dataset_dir, unfinished)
    manifest = json.loads((unfinished / "manifest.json").read_text())
    (unfinished / "manifest.json").write_text(json.dumps({**manifest, "complete": False}))
    done = _subset(unfinished, tmp_path / "sub", "val")
    assert done.returncode == 0, done.stderr
    assert load_dataset(tmp_path / "sub").manifest["subset"]["trajectories"] == manifest["split"]["val"]
    refused = _subset(unfinished, tmp_path / "other", "everything")
    assert refused.returncode != 0 and "--take must be train, val or test" in refused.stderr


def test_own_keeps_each_trajectory_in_the_split_the_source_gives_it(tiny_dataset_dir, tmp_path):
    source = load_dataset(tiny_dataset_dir)
    done = _subset(tiny_dataset_dir, tmp_path / "own", "train:0:2", "val", "test", role="own")
    assert done.returncode == 0, done.stderr
    subset = load_dataset(tmp_path / "own")
    original = np.asarray(subset.manifest["subset"]["trajectories"])
    for name in ("train", "val", "test"):
        kept = original[subset.split(name)]
        assert set(kept.tolist()) <= set(source.split(name).tolist())
        assert np.array_equal(subset.states[subset.split(name)], source.states[kept])
    assert len(subset.split("train")) == len(source.split("train")[:2])
    assert len(subset.split("val")) == len(source.split("val")) and len(subset.split("test")) == len(
        source.split("test")
    )


def test_a_randomised_sources_physics_draws_come_along(tmp_path):
    from ropedreamer_core.data.generate import GenerationSpec, generate_dataset
    from ropedreamer_core.sim import RopeSceneConfig

    generate_dataset(GenerationSpec(6, 2, seed=3, randomize=True, scene=RopeSceneConfig(n_segments=10)), tmp_path / "r")
    source = load_dataset(tmp_path / "r")
    done = _subset(tmp_path / "r", tmp_path / "sub", "train:1:3")
    assert done.returncode == 0, done.stderr
    subset = load_dataset(tmp_path / "sub")
    assert [entry["trajectory"] for entry in subset.manifest["physics"]] == [0, 1]  # the subset's own numbers
    draws = {entry.pop("trajectory"): entry for entry in source.manifest["physics"]}
    kept = [{k: v for k, v in entry.items() if k != "trajectory"} for entry in subset.manifest["physics"]]
    assert kept == [draws[index] for index in subset.manifest["subset"]["trajectories"]]
