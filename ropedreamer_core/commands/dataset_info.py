"""``ropedreamer dataset-info``: a dataset's size and crossing statistics."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("dataset-info", help="print a dataset's size and crossing statistics")
    p.add_argument("data", help="dataset directory")
    p.add_argument("--after-step", type=int, default=20, help="count states after this step (default 20)")
    p.add_argument("--json", help="also write the statistics to this JSON file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    from ropedreamer_core.data.dataset import load_dataset
    from ropedreamer_core.data.stats import crossing_statistics

    dataset = load_dataset(args.data)
    stats = crossing_statistics(dataset.states, after_step=args.after_step)
    print(
        f"{args.data}: {dataset.states.shape[0]} trajectories x "
        f"{dataset.actions.shape[1]} actions, L={dataset.n_segments}"
    )
    print(
        f"states after step {args.after_step} with >= 1 crossing: {100 * stats['share_with_crossing']:.1f}% "
        f"(per trajectory: min {100 * stats['per_trajectory_share_min']:.0f}%, "
        f"median {100 * stats['per_trajectory_share_median']:.0f}%, max {100 * stats['per_trajectory_share_max']:.0f}%)"
    )
    print("crossings per state: " + ", ".join(f"{k}: {v}" for k, v in stats["count_histogram"].items()))
    if args.json:
        Path(args.json).write_text(json.dumps(stats, indent=1) + "\n")
