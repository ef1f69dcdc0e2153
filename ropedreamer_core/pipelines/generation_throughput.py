"""``ropedreamer bench-generate``: dataset-generation throughput per backend, side by side.

One spec is generated three times into fresh directories: the local backend with 1 and with
``workers`` processes, and the Ray backend on a local cluster of ``workers`` CPUs, whose start-up
is timed apart (a cluster is started once, not per run; the worker processes' start-up counts in
every backend's run, as the local pool's does). Every run's shard files are compared with
the first's byte for byte. Writes ``throughput.json`` and ``throughput.md``: trajectories per
minute, each run's rate against the local backend's at the same worker count, and an estimate of
the wall time for ``estimate_trajectories`` of ``estimate_actions`` (default: the paper's 10,000
x 100, 1 M transitions) on 1 to 64 cores from the measured actions per minute per worker
(assumes the per-worker rate holds as cores are added, which the Ray backend does not promise
across nodes: network, start-up and stragglers come on top).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

from ropedreamer_core.data.generate import GenerationSpec, generate_dataset
from ropedreamer_core.data.manifest import shard_name

ESTIMATE_CORES = (1, 2, 16, 64)


def _timed_run(spec: GenerationSpec, out: Path, workers: int, backend: str) -> tuple[float, float]:
    """Seconds of the cluster start-up (0 for the local backend) and of the generation."""
    if out.exists():
        shutil.rmtree(out)
    startup = 0.0
    if backend == "ray":
        import ray

        from ropedreamer_core.data.ray_backend import connect

        start = time.perf_counter()
        connect(workers)
        startup = time.perf_counter() - start
    try:
        start = time.perf_counter()
        generate_dataset(spec, out, workers=workers, backend=backend)
        return startup, time.perf_counter() - start
    finally:
        if backend == "ray":
            ray.shutdown()


def measure_throughput(
    spec: GenerationSpec,
    out_dir: str | os.PathLike,
    workers: int = 2,
    estimate_trajectories: int = 10_000,
    estimate_actions: int = 100,
) -> dict:
    """Generate ``spec`` with each backend (see the module docstring); returns the figures."""
    if workers < 2:
        raise ValueError(f"the parallel runs need at least 2 workers, got {workers}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = [("local", 1), ("local", workers), ("ray", workers)]
    rows = []
    for backend, n in runs:
        startup, seconds = _timed_run(spec, out / f"{backend}-{n}", n, backend)
        rows.append(
            {
                "backend": backend,
                "workers": n,
                "startup_s": startup,
                "seconds": seconds,
                "trajectories_per_min": 60 * spec.n_trajectories / seconds,
            }
        )
    reference = out / f"local-{runs[0][1]}"
    for row in rows:
        directory = out / f"{row['backend']}-{row['workers']}"
        row["identical_to_local_1"] = all(
            (directory / shard_name(s)).read_bytes() == (reference / shard_name(s)).read_bytes()
            for s in range(spec.n_shards)
        )
        local = next(r for r in rows if r["backend"] == "local" and r["workers"] == row["workers"])
        row["rate_vs_local_same_workers"] = row["trajectories_per_min"] / local["trajectories_per_min"]
    per_worker = rows[1]["trajectories_per_min"] / workers
    actions_per_min = per_worker * spec.n_actions
    transitions = estimate_trajectories * estimate_actions
    result = {
        "spec": {"trajectories": spec.n_trajectories, "actions": spec.n_actions, "segments": spec.scene.n_segments},
        "runs": rows,
        "per_worker_trajectories_per_min": per_worker,
        "estimate": {
            "trajectories": estimate_trajectories,
            "actions": estimate_actions,
            "hours_on_cores": {n: transitions / (actions_per_min * n) / 60 for n in ESTIMATE_CORES},
        },
    }
    (out / "throughput.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "throughput.md").write_text(format_table(result))
    return result


def format_table(result: dict) -> str:
    spec = result["spec"]
    lines = [
        f"{spec['trajectories']} trajectories x {spec['actions']} actions, L = {spec['segments']}",
        "",
        "| backend | workers | cluster start-up s | wall s | trajectories/min | vs local, same workers "
        "| bytes identical |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in result["runs"]:
        lines.append(
            f"| {row['backend']} | {row['workers']} | {row['startup_s']:.1f} | {row['seconds']:.1f} | "
            f"{row['trajectories_per_min']:.1f} | "
            f"{row['rate_vs_local_same_workers']:.2f}x | {'yes' if row['identical_to_local_1'] else 'NO'} |"
        )
    estimate = result["estimate"]
    hours = ", ".join(f"{n} cores: {h:.1f} h" for n, h in estimate["hours_on_cores"].items())
    lines += [
        "",
        f"estimate for {estimate['trajectories']:,} trajectories of {estimate['actions']} actions at the local "
        f"backend's {result['per_worker_trajectories_per_min'] * spec['actions']:.0f} actions/min per worker: {hours}",
    ]
    return "\n".join(lines) + "\n"
