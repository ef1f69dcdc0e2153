"""``ropedreamer score-bag``: recorded forecasts scored against the states that followed them."""

from __future__ import annotations

import argparse

from ropedreamer_core.commands.common import add_perceived_rope_arguments, perceived_rope


def add_parser(sub) -> None:
    p = sub.add_parser("score-bag", help="score recorded /rope/forecast messages against the states that followed")
    p.add_argument("bag", help="bag directory (or .mcap file)")
    p.add_argument("--out", required=True, help="directory for score.json and figures")
    add_perceived_rope_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    from ropedreamer_core.bags.replay import score_bag

    rope_points, link_length_m = perceived_rope(args)
    result = score_bag(args.bag, args.out, rope_points, link_length_m)
    for note in result["notes"]:
        print(f"note: {note}")
    steps = [s for s in (1, 10, 30, 50) if s <= len(result["rmse_mm_mean"])]
    print(f"{result['scored']} of {result['forecasts']} forecasts scored against the states that followed them")
    print("| step | " + " | ".join(str(s) for s in steps) + " |")
    print("|---|" + "---|" * len(steps))
    print("| RMSE [mm] | " + " | ".join(f"{result['rmse_mm_mean'][s - 1]:.1f}" for s in steps) + " |")
    print(
        "| topology accuracy | " + " | ".join(f"{100 * result['topology_accuracy'][s - 1]:.0f}%" for s in steps) + " |"
    )
    if "spread_coverage_90" in result:
        coverage = result["spread_coverage_90"]
        print("| inside the 90% spread | " + " | ".join(f"{100 * coverage[s - 1]:.0f}%" for s in steps) + " |")
        print(f"({result['spread_scored']} forecasts with a recorded spread)")
    print(f"score.json and figures in {args.out}")
