"""Parallel, sharded, resumable and deterministic dataset generation (``ropedreamer generate``).

Trajectory k depends only on the spec and k, never on the number of workers or on which shard
finished first (:mod:`~ropedreamer_core.data.shards`); a trajectory whose physics failed is
simulated again, and the discarded attempt logged with its reason in the manifest.

Output directory: ``shard_00000.npz`` ... (written atomically, so a killed run leaves only
complete shards and a re-run generates the missing ones) and ``manifest.json`` (see
:mod:`ropedreamer_core.data.manifest`).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import time
from pathlib import Path
from typing import Callable, Iterator

from ropedreamer_core.data import manifest as manifest_io
from ropedreamer_core.data.shards import GenerationSpec, ShardArrays, simulate_shard

log = logging.getLogger(__name__)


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
            physics=result.physics,
        )
        done += len(result.indices)
        if progress:
            progress(done, spec.n_trajectories)
    log.info("generated %d shards in %.1f s (%s backend)", len(todo), time.perf_counter() - start, backend)
    return manifest_io.finalize(out, spec.to_dict(), spec.n_shards, rope)
