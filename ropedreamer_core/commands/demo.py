"""``ropedreamer demo``: the offline demo (what ``make demo-offline`` runs)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ropedreamer_core.commands.common import positive_int


def add_parser(sub) -> None:
    p = sub.add_parser(
        "demo",
        help=(
            "the offline demo: simulate a few trajectories, train a tiny model, "
            "evaluate it (what `make demo-offline` runs)"
        ),
    )
    p.add_argument("--out", default="demo_offline", help="output directory (default demo_offline)")
    p.add_argument(
        "--trajectories", type=positive_int, default=10, help="trajectories to simulate (default 10, at least 3)"
    )
    p.add_argument("--workers", type=positive_int, default=2)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    from ropedreamer_core.pipelines.offline_demo import run_demo

    run_demo(Path(args.out), trajectories=args.trajectories, workers=args.workers)
