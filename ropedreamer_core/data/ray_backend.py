"""Ray backend of ``ropedreamer generate --backend ray``: one Ray task per shard.

Each task runs :func:`shards.simulate_shard` on a cluster CPU and returns the shard's arrays to
the driver, which writes them; so the data are bit-identical to the local backend's for the same
spec (trajectory k depends only on the spec and k), and the nodes need no shared disk, only the
same ``ropedreamer`` installed. A task whose worker process or node dies is re-run by Ray (up to
:data:`MAX_RETRIES` times); a killed driver leaves complete shards only, and the same command
resumes with the missing ones.

Without an address a local cluster of ``workers`` CPUs is started for the run and stopped after
it; with one (``host:port`` of ``ray start --head``, or ``auto``) the run joins that cluster and
uses all of its CPUs (``RAY_ADDRESS``, Ray's own variable, works as well).
"""

from __future__ import annotations

import logging
import os
from typing import Iterator

from ropedreamer_core.data.shards import GenerationSpec, ShardArrays, simulate_shard

log = logging.getLogger(__name__)

MAX_RETRIES = 3
"""Re-runs of a shard whose worker process died (Ray's system-failure retries)."""
TASK_NAME = "ropedreamer_simulate_shard"
"""The Ray task's name; a worker running it shows ``ray::<name>`` as its process title."""


def connect(workers: int, address: str | None = None) -> None:
    """Join the cluster at ``address`` (or ``RAY_ADDRESS``), else start a local one of ``workers``
    CPUs for this process."""
    import ray

    address = address or os.environ.get("RAY_ADDRESS") or None
    options = {"address": address} if address else {"num_cpus": workers}
    ray.init(**options, include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)


def ray_shards(
    spec: GenerationSpec, shards: list[int], workers: int, address: str | None = None
) -> Iterator[ShardArrays]:
    """Simulate ``shards`` of ``spec`` as Ray tasks; yields each shard as it completes."""
    if not shards:
        return
    try:
        import ray
    except ImportError:  # pragma: no cover - ray is in requirements.txt
        raise RuntimeError("the ray backend needs the ray package (pip install ray)") from None
    started = not ray.is_initialized()
    if started:
        connect(workers, address)
    try:
        task = ray.remote(num_cpus=1, max_retries=MAX_RETRIES)(simulate_shard).options(name=TASK_NAME)
        spec_ref = ray.put(spec)
        pending = {task.remote(spec_ref, shard): shard for shard in shards}
        log.info("%d shard tasks on a Ray cluster of %s CPUs", len(pending), ray.cluster_resources().get("CPU"))
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            shard = pending.pop(ready[0])
            try:
                yield ray.get(ready[0])
            except ray.exceptions.RayError as error:
                for ref in pending:  # do not leave the rest running on a shared cluster
                    ray.cancel(ref, force=True)
                raise RuntimeError(
                    f"shard {shard} failed on the Ray cluster: {error}; "
                    "finished shards are kept, re-run the same command to resume"
                ) from None
    finally:
        if started:
            ray.shutdown()
