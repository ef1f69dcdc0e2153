"""``ropedreamer bench-model``: forecast speed, eager vs the fast path, against the machine's limits."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ropedreamer_core.commands.common import positive_int
from ropedreamer_core.models.registry import MODEL_NAMES


def add_parser(sub) -> None:
    p = sub.add_parser(
        "bench-model", help="forecast speed, eager vs the fast path, against the machine's matmul and memory limits"
    )
    p.add_argument(
        "--models",
        nargs="*",
        default=["rssm-res-s", "rssm-s", "ganet-s", "inbilstm-s"],
        choices=MODEL_NAMES,
        metavar="MODEL",
        help="freshly initialised models to time (default: the S models)",
    )
    p.add_argument("--checkpoint", action="append", default=[], help="also time this checkpoint through the Forecaster")
    p.add_argument("--repeats", type=positive_int, default=20, help="timed forecasts per figure (default 20)")
    p.add_argument("--json", help="also write the figures to this JSON file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    import torch

    from ropedreamer_core.models.bench import benchmark_model, machine_limits, markdown_rows, with_floors
    from ropedreamer_core.sim.bench import machine_description

    limits = machine_limits()
    print(
        f"machine: {machine_description()}; {torch.get_num_threads()} threads; matmul peak "
        f"{limits['matmul_gflops_fp32']:.0f} GFLOP/s fp32, {limits['matmul_gflops_bf16']:.0f} bf16; "
        f"matrix-vector {limits['gemv_gbs_1thread']:.0f} GB/s on 1 thread, {limits['gemv_gbs_all']:.0f} on all"
    )
    jobs = [(name, None) for name in args.models] + [(None, path) for path in args.checkpoint]
    results = [with_floors(benchmark_model(name, path, args.repeats), limits) for name, path in jobs]
    print("\n".join(markdown_rows(results)))
    if args.json:
        Path(args.json).write_text(json.dumps({"limits": limits, "models": results}, indent=1) + "\n")
