"""``ropedreamer bench-generate``: generation throughput of the local and Ray backends, side by side."""

from __future__ import annotations

import argparse

from ropedreamer_core.commands.common import positive_int
from ropedreamer_core.data.shards import GenerationSpec
from ropedreamer_core.settings import add_arguments, build, given

SETTINGS = ("n_trajectories", "n_actions", "n_segments", "joints", "seed")
"""The generation settings a run takes (one trajectory per shard)."""


def add_parser(sub) -> None:
    p = sub.add_parser(
        "bench-generate", help="generation throughput: local backend with 1 and N workers, Ray backend, side by side"
    )
    p.add_argument("--out", required=True, help="scratch directory for the three datasets and the table")
    add_arguments(p, GenerationSpec, only=SETTINGS, defaults={"n_trajectories": 16, "n_actions": 50})
    p.add_argument("--workers", type=positive_int, default=2, help="workers of the parallel runs (default 2)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    from ropedreamer_core.pipelines.generation_throughput import format_table, measure_throughput
    from ropedreamer_core.sim.bench import machine_description

    spec = build(GenerationSpec, {**given(args, GenerationSpec, only=SETTINGS), "shard_size": 1})
    result = measure_throughput(spec, args.out, workers=args.workers)
    print(f"machine: {machine_description()}")
    print(format_table(result), end="")
    print(f"throughput.json and throughput.md in {args.out}")
