"""Dataset generation: determinism across worker counts, resume after a kill, discards, format."""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest

from ropedreamer_core.data import manifest as manifest_io
from ropedreamer_core.data import shards as shards_module
from ropedreamer_core.data.dataset import load_dataset
from ropedreamer_core.data.generate import GenerationSpec, generate_dataset
from ropedreamer_core.sim import RopeSceneConfig, RopeSimulator, SimulationUnstable
from ropedreamer_core.sim.protocol import run_trajectory, sample_trajectory_plan
from ropedreamer_core.sim.randomization import RANGES, apply_physics, draw_physics, parse_override, ranges_record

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


def test_the_paper_scenes_manifests_keep_their_hashes():
    # the shipped checkpoint's dataset (models/MODEL_CARD.md: manifest hash b692a83ec4e1fc5e)
    spec = GenerationSpec(n_trajectories=2000, seed=1)
    manifest = {
        "rope": manifest_io.rope_record(70, 0.01),
        "spec": spec.to_dict(),
        "shards": [manifest_io.shard_name(s) for s in range(200)],
        "split": manifest_io.split_indices(2000, 1),
    }
    assert "randomize" not in spec.to_dict()
    assert manifest_io.manifest_hash(manifest) == "b692a83ec4e1fc5e"


RANDOM = dataclasses.replace(SMALL, n_trajectories=3, n_actions=2, shard_size=2, randomize=True)


@pytest.fixture(scope="module")
def randomized_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("random")
    generate_dataset(RANDOM, out, workers=1)
    return out


def test_randomized_trajectories_record_the_physics_they_were_simulated_with(randomized_dataset):
    ds = load_dataset(randomized_dataset)
    draws = ds.manifest["physics"]
    assert [d["trajectory"] for d in draws] == [0, 1, 2]
    assert ds.manifest["spec"]["randomize"] == {"ranges": ranges_record()}
    for draw in draws:
        for r in RANGES:
            assert r.low <= draw[r.name] <= r.high
    assert len({d["scene.joint_stiffness"] for d in draws}) == 3  # one draw per trajectory
    # the shard holds the same draws, in its indices' order
    shard = manifest_io.read_shard(randomized_dataset / "shard_00001.npz")
    assert [{"trajectory": 2, **d} for d in json.loads(str(shard["physics"]))] == draws[2:]
    # trajectory 1 re-simulated with its recorded draw gives its recorded states
    recorded = {k: v for k, v in draws[1].items() if k != "trajectory"}
    scene, motion = apply_physics(RANDOM.scene, RANDOM.motion, recorded)
    rng = np.random.default_rng(np.random.SeedSequence([RANDOM.seed, 1, 0]))
    plan = sample_trajectory_plan(rng, 10, RANDOM.n_actions)
    again = run_trajectory(RopeSimulator(scene, motion), plan)
    assert np.array_equal(again.states, ds.states[1])


def test_randomized_dataset_replays_the_paper_datasets_plans_under_other_physics(randomized_dataset, reference_dataset):
    ds = load_dataset(randomized_dataset)
    assert np.array_equal(ds.actions, reference_dataset.actions[:3, :2])
    assert not np.allclose(ds.states[:, 1:], reference_dataset.states[:3, 1:3], atol=1e-3)
    assert draw_physics(RANDOM.seed, 1, 0) == draw_physics(RANDOM.seed, 1, 0) != draw_physics(RANDOM.seed, 1, 1)


def test_an_override_changes_one_field_of_the_whole_dataset(tmp_path):
    scene, motion = apply_physics(SMALL.scene, SMALL.motion, dict([parse_override("scene.floor_friction=0.4")]))
    assert scene.floor_friction == 0.4 and dataclasses.replace(scene, floor_friction=1.0) == SMALL.scene
    assert apply_physics(SMALL.scene, SMALL.motion, {"motion.lift_height_m": 0.03})[1].lift_height_m == 0.03
    assert parse_override("scene.iterations=30") == ("scene.iterations", 30)
    assert parse_override("scene.solver=Newton") == ("scene.solver", "Newton")


@pytest.mark.parametrize(
    "text, message",
    [
        ("floor_friction=0.4", "unknown physics field 'floor_friction'; one of: scene.n_segments"),
        ("scene.floor_friction", "expected PART.FIELD=VALUE"),
        ("scene.floor_friction=slippery", "scene.floor_friction must be float, got 'slippery'"),
        ("scene.floor_friction=-1", "floor_friction must be positive, got -1.0"),
        ("scene.iterations=0", "iterations must be at least 1, got 0"),
        ("scene.solver=Euler", "unknown solver 'Euler'"),
    ],
)
def test_bad_overrides_are_refused_with_the_reason(text, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        apply_physics(SMALL.scene, SMALL.motion, dict([parse_override(text)]))


def test_the_documented_ranges_are_the_ranges_drawn():
    from pathlib import Path

    from ropedreamer_core.sim.randomization import ranges_table

    doc = (Path(__file__).parents[1] / "docs" / "randomization.md").read_text()
    assert ranges_table() in doc
