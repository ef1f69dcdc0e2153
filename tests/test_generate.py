"""Dataset generation: determinism across worker counts, resume after a kill, discards, format."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from ropedreamer_core.data import shards as shards_module
from ropedreamer_core.data.dataset import load_dataset
from ropedreamer_core.data.generate import GenerationSpec, generate_dataset
from ropedreamer_core.sim import RopeSceneConfig, SimulationUnstable

SMALL = GenerationSpec(n_trajectories=4, n_actions=3, seed=11, shard_size=1, scene=RopeSceneConfig(n_segments=10))


@pytest.fixture(scope="module")
def reference_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    generate_dataset(SMALL, out, workers=1)
    return load_dataset(out)


def test_format_shapes_split_and_manifest(reference_dataset):
    ds = reference_dataset
    assert ds.states.shape == (4, 4, 10, 3) and ds.states.dtype == np.float32
    assert ds.actions.shape == (4, 3, 3) and ds.actions.dtype == np.float32
    assert ds.n_segments == 10 and ds.link_length_m == pytest.approx(0.01)
    split = {name: ds.split(name).tolist() for name in ("train", "val", "test")}
    assert sorted(sum(split.values(), [])) == [0, 1, 2, 3]
    assert [len(split[k]) for k in ("train", "val", "test")] == [2, 1, 1]
    m = ds.manifest
    assert m["complete"] and m["versions"]["mujoco"] == "3.3.7"
    assert m["spec"]["seed"] == 11 and m["spec"]["scene"]["n_segments"] == 10
    # every action translates the held segment 50 mm, same segment within a trajectory
    assert np.allclose(np.linalg.norm(ds.actions[..., 1:], axis=-1), 0.05, atol=1e-6)
    assert np.all(ds.actions[:, :, 0] == ds.actions[:, :1, 0])


def test_same_seed_gives_identical_arrays_for_any_worker_count(tmp_path, reference_dataset):
    generate_dataset(SMALL, tmp_path, workers=2)
    parallel = load_dataset(tmp_path)
    assert np.array_equal(parallel.states, reference_dataset.states)
    assert np.array_equal(parallel.actions, reference_dataset.actions)
    assert parallel.manifest["split"] == reference_dataset.manifest["split"]


def test_other_seed_gives_other_data(tmp_path, reference_dataset):
    generate_dataset(dataclasses.replace(SMALL, seed=12), tmp_path)
    assert not np.array_equal(load_dataset(tmp_path).actions, reference_dataset.actions)


def test_killed_run_resumes_and_keeps_finished_shards(tmp_path, reference_dataset):
    def kill_after_two(done, total):
        if done >= 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        generate_dataset(SMALL, tmp_path, progress=kill_after_two)
    with pytest.raises(ValueError, match="unfinished"):
        load_dataset(tmp_path)
    kept = {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("shard_*[0-9].npz")}
    assert len(kept) == 2
    seen = []
    generate_dataset(SMALL, tmp_path, progress=lambda done, total: seen.append(done))
    assert seen[0] == 2 and seen[-1] == 4  # resumed at 2 of 4
    assert {p: tmp_path.joinpath(p).stat().st_mtime_ns for p in kept} == kept
    resumed = load_dataset(tmp_path)
    assert np.array_equal(resumed.states, reference_dataset.states)


def test_changed_settings_do_not_mix_into_an_existing_directory(tmp_path):
    generate_dataset(dataclasses.replace(SMALL, n_trajectories=1), tmp_path)
    with pytest.raises(ValueError, match="other settings.*seed"):
        generate_dataset(dataclasses.replace(SMALL, n_trajectories=1, seed=5), tmp_path)


def test_unstable_trajectory_is_discarded_logged_and_regenerated(tmp_path, monkeypatch, reference_dataset):
    real = shards_module.run_trajectory
    calls = []

    def explode_first(sim, plan):
        calls.append(1)
        if len(calls) == 1:
            raise SimulationUnstable("test explosion")
        return real(sim, plan)

    monkeypatch.setattr(shards_module, "run_trajectory", explode_first)
    manifest = generate_dataset(dataclasses.replace(SMALL, n_trajectories=1), tmp_path)
    assert manifest["discarded"] == [{"trajectory": 0, "attempt": 0, "reason": "test explosion"}]
    regenerated = load_dataset(tmp_path)
    assert not np.array_equal(regenerated.actions[0], reference_dataset.actions[0])  # attempt 1's plan
    assert np.all(np.isfinite(regenerated.states))


def test_manifest_is_plain_json(reference_dataset, tmp_path):
    text = json.dumps(reference_dataset.manifest)
    assert "shard_00003.npz" in text


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(n_trajectories=0), "n_trajectories must be at least 1, got 0"),
        (dict(n_trajectories=2, n_actions=0), "n_actions must be at least 1, got 0"),
        (dict(n_trajectories=2, shard_size=0), "shard_size must be at least 1, got 0"),
    ],
)
def test_bad_specs_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        GenerationSpec(**kwargs)
