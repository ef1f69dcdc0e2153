"""``ropedreamer benchmark``: one dataset, RopeDreamer and the baselines trained with the same budget."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from ropedreamer_core.commands.common import positive_int
from ropedreamer_core.models.registry import MODEL_NAMES


def add_parser(sub) -> None:
    p = sub.add_parser(
        "benchmark", help="one dataset, RopeDreamer and the baselines trained with the same budget, one report"
    )
    p.add_argument("--out", required=True, help="benchmark directory (re-run the same command to resume)")
    p.add_argument(
        "--scale",
        choices=("cpu", "paper"),
        default="cpu",
        help=(
            "cpu (default: 200 trajectories, 15 min per model, S sizes; under 2 h on 2 cores) "
            "or paper (10000 trajectories, 200 epochs, every size; for a GPU)"
        ),
    )
    p.add_argument("--trajectories", type=positive_int, help="dataset size N (overrides the scale)")
    p.add_argument("--epochs", type=positive_int, help="epoch cap per model (overrides the scale)")
    p.add_argument(
        "--minutes", type=float, help="wall-clock budget per model in minutes, 0 for none (overrides the scale)"
    )
    p.add_argument(
        "--models", nargs="+", choices=MODEL_NAMES, metavar="MODEL", help="models to compare (overrides the scale)"
    )
    p.add_argument("--data", help="dataset directory to use or generate (default OUT/data)")
    p.add_argument("--workers", type=positive_int, default=2, help="simulation worker processes (default 2)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    from ropedreamer_core.pipelines.benchmark import SCALES, run_benchmark

    overrides = {
        k: v
        for k, v in (("trajectories", args.trajectories), ("epochs", args.epochs), ("minutes", args.minutes))
        if v is not None
    }
    if args.models:
        overrides["models"] = tuple(args.models)
    config = dataclasses.replace(SCALES[args.scale], **overrides)
    summary = run_benchmark(config, args.out, data_dir=args.data, workers=args.workers)
    print((Path(args.out) / "benchmark.md").read_text(), end="")
    print(
        f"benchmark.json, benchmark.md, runs/ and report/ (figures) in {args.out}; {summary['rollouts']} test rollouts"
    )
