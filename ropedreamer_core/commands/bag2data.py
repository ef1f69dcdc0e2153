"""``ropedreamer bag2data``: recorded bags into a dataset of the generator's format."""

from __future__ import annotations

import argparse

from ropedreamer_core.commands.common import add_perceived_rope_arguments, perceived_rope, positive_int


def add_parser(sub) -> None:
    p = sub.add_parser("bag2data", help="turn recorded bags into a dataset (the generator's format)")
    p.add_argument(
        "bags", nargs="+", help="bag directories (or .mcap files) with /rope/state and /rope/executed_action"
    )
    p.add_argument("--out", required=True, help="output dataset directory")
    p.add_argument(
        "--actions-per-trajectory",
        type=positive_int,
        default=20,
        help="cut runs into trajectories of this many actions (default 20)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the train/val/test split")
    add_perceived_rope_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    from ropedreamer_core.bags.replay import bags_to_dataset

    rope_points, link_length_m = perceived_rope(args)
    manifest = bags_to_dataset(
        args.bags,
        args.out,
        actions_per_trajectory=args.actions_per_trajectory,
        seed=args.seed,
        rope_points=rope_points,
        link_length_m=link_length_m,
    )
    replay = manifest["replay"]
    for note in replay["notes"]:
        print(f"note: {note}")
    print(
        f"wrote {replay['trajectories']} trajectories x {args.actions_per_trajectory} actions to {args.out} "
        f"from runs of {replay['runs']} paired transitions "
        f"({replay['dropped_transitions']} dropped, {replay['resets']} sim resets)"
    )
