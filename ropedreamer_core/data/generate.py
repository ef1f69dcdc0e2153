"""Parallel, sharded, resumable and deterministic dataset generation (``ropedreamer generate``).

Trajectory k is simulated from the seed sequence ``(seed, k, attempt)``: its arrays depend only on
the spec and k, never on the number of workers or on which shard finished first. A trajectory
whose physics fails (:class:`SimulationUnstable`) is discarded, logged with its reason in the
manifest, and regenerated with the next attempt number.

Output directory: ``shard_00000.npz`` ... (written atomically, so a killed run leaves only
complete shards and a re-run generates the missing ones) and ``manifest.json`` (see
:mod:`ropedreamer_core.data.manifest`).
"""

from __future__ import annotations

import dataclasses
import logging
import multiprocessing
import os
import time
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from ropedreamer_core.data import manifest as manifest_io
from ropedreamer_core.sim.protocol import ACTION_STEP_M, Trajectory, run_trajectory, sample_trajectory_plan
from ropedreamer_core.sim.scene import RopeSceneConfig
from ropedreamer_core.sim.simulator import MotionConfig, RopeSimulator, SimulationUnstable

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class GenerationSpec:
    """Everything that determines a generated dataset's arrays."""

    n_trajectories: int
    n_actions: int = 100
    seed: int = 0
    shard_size: int = 10
    step_m: float = ACTION_STEP_M
    max_attempts: int = 10
    scene: RopeSceneConfig = dataclasses.field(default_factory=RopeSceneConfig)
    motion: MotionConfig = dataclasses.field(default_factory=MotionConfig)

    def __post_init__(self) -> None:
        if self.n_trajectories <= 0:
            raise ValueError(f"the number of trajectories must be positive, got {self.n_trajectories}")
        if self.n_actions <= 0:
            raise ValueError(f"the number of actions per trajectory must be positive, got {self.n_actions}")
        if self.shard_size <= 0:
            raise ValueError(f"the shard size must be positive, got {self.shard_size}")
        if self.max_attempts <= 0:
            raise ValueError(f"max_attempts must be positive, got {self.max_attempts}")

    @property
    def n_shards(self) -> int:
        return -(-self.n_trajectories // self.shard_size)

    def shard_range(self, shard: int) -> range:
        first = shard * self.shard_size
        return range(first, min(first + self.shard_size, self.n_trajectories))

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "scene": self.scene.to_dict()}


def simulate_trajectory(sim: RopeSimulator, spec: GenerationSpec, index: int) -> tuple[Trajectory, list[dict]]:
    """Trajectory ``index`` of ``spec``, retrying unstable attempts; returns it and the discards."""
    discarded = []
    for attempt in range(spec.max_attempts):
        rng = np.random.default_rng(np.random.SeedSequence([spec.seed, index, attempt]))
        plan = sample_trajectory_plan(rng, spec.scene.n_segments, spec.n_actions, spec.step_m)
        try:
            return run_trajectory(sim, plan), discarded
        except SimulationUnstable as error:
            log.warning("trajectory %d attempt %d discarded: %s", index, attempt, error)
            discarded.append({"trajectory": index, "attempt": attempt, "reason": str(error)})
    raise RuntimeError(f"trajectory {index}: all {spec.max_attempts} attempts were unstable")


_WORKER_SIM: dict[tuple, RopeSimulator] = {}


@dataclasses.dataclass(frozen=True)
class ShardArrays:
    """One simulated shard, as the driver writes it (see :func:`manifest.write_shard`)."""

    shard: int
    indices: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    discarded: list[dict]


def simulate_shard(spec: GenerationSpec, shard: int) -> ShardArrays:
    """Simulate shard ``shard`` of ``spec`` (in any process: local pool or Ray worker); the
    simulator is built once per process and reused."""
    key = (spec.scene, spec.motion)
    if key not in _WORKER_SIM:
        _WORKER_SIM.clear()
        _WORKER_SIM[key] = RopeSimulator(spec.scene, spec.motion)
    sim = _WORKER_SIM[key]
    indices = spec.shard_range(shard)
    states, actions, discarded = [], [], []
    for index in indices:
        trajectory, dropped = simulate_trajectory(sim, spec, index)
        states.append(trajectory.states)
        actions.append(trajectory.actions)
        discarded.extend(dropped)
    return ShardArrays(shard, np.asarray(indices, dtype=np.int64), np.stack(states), np.stack(actions), discarded)


def _simulate_task(task: tuple[GenerationSpec, int]) -> ShardArrays:
    return simulate_shard(*task)


def _local_shards(spec: GenerationSpec, shards: list[int], workers: int) -> Iterator[ShardArrays]:
    """The local backend: this process (1 worker) or a spawn pool, shards in completion order."""
    tasks = [(spec, s) for s in shards]
    if workers == 1 or len(tasks) <= 1:
        yield from map(_simulate_task, tasks)
        return
    with multiprocessing.get_context("spawn").Pool(min(workers, len(tasks))) as pool:
        yield from pool.imap_unordered(_simulate_task, tasks)


BACKENDS = ("local", "ray")


def generate_dataset(
    spec: GenerationSpec,
    out_dir: str | os.PathLike,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
    backend: str = "local",
    address: str | None = None,
) -> dict:
    """Generate (or complete) the dataset of ``spec`` in ``out_dir``; returns the final manifest.

    ``backend``: ``local`` (``workers`` processes on this machine) or ``ray`` (tasks on the Ray
    cluster at ``address``, or on a local one of ``workers`` CPUs started for the run; see
    :mod:`ropedreamer_core.data.ray_backend`). Either way the workers return their shards'
    arrays and this process writes them, so the files are the same and need no shared disk.
    ``progress(done, total)`` is called with trajectory counts after every finished shard.
    """
    if workers <= 0:
        raise ValueError(f"workers must be positive, got {workers}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if address is not None and backend != "ray":
        raise ValueError("an address is only used by the ray backend")
    out = Path(out_dir)
    rope = manifest_io.rope_record(spec.scene.n_segments, spec.scene.link_length_m)
    manifest_io.prepare_directory(out, spec.to_dict(), rope)
    todo = [s for s in range(spec.n_shards) if not (out / manifest_io.shard_name(s)).exists()]
    done = spec.n_trajectories - sum(len(spec.shard_range(s)) for s in todo)
    if progress:
        progress(done, spec.n_trajectories)
    start = time.perf_counter()
    if backend == "ray":
        from ropedreamer_core.data.ray_backend import ray_shards

        results = ray_shards(spec, todo, workers=workers, address=address)
    else:
        results = _local_shards(spec, todo, workers)
    for result in results:
        manifest_io.write_shard(
            out / manifest_io.shard_name(result.shard),
            indices=result.indices,
            states=result.states,
            actions=result.actions,
            discarded=result.discarded,
        )
        done += len(result.indices)
        if progress:
            progress(done, spec.n_trajectories)
    log.info("generated %d shards in %.1f s (%s backend)", len(todo), time.perf_counter() - start, backend)
    return manifest_io.finalize(out, spec.to_dict(), spec.n_shards, rope)
