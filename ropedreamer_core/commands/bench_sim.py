"""``ropedreamer bench-sim``: simulator speed and deviation from a converged reference."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ropedreamer_core.commands.common import positive_int


def add_parser(sub) -> None:
    p = sub.add_parser("bench-sim", help="simulator speed and deviation from a converged reference")
    p.add_argument("--actions", type=positive_int, default=20, help="actions to time (default 20)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-reference", action="store_true", help="skip the (slow) converged reference")
    p.add_argument(
        "--compare", action="store_true", help="also run the variants of other settings on the same actions (ratios)"
    )
    p.add_argument("--json", help="also write the figures to this JSON file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    from ropedreamer_core.sim.bench import VARIANTS, benchmark_simulator, machine_description

    variants = VARIANTS if args.compare else {"default": VARIANTS["default"]}
    results = benchmark_simulator(
        n_actions=args.actions, seed=args.seed, variants=variants, reference=not args.no_reference, progress=True
    )
    summaries = {name: result.summary() for name, result in results.items()}
    base = summaries["default"]["wall_s_per_action_median"]
    print(f"machine: {machine_description()}; one process, the same {args.actions} actions for every row")
    print(
        "| simulator | wall s/action (median) | vs default | steps/action (motion + settle) | ms/step "
        "| deviation mm (mean) | deviation mm (max) | time in solver / position / advance / python |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, r in summaries.items():
        print(
            f"| {name} | {r['wall_s_per_action_median']:.3f} | {r['wall_s_per_action_median'] / base:.2f}x | "
            f"{r['steps_per_action_median']:.0f} ({r['motion_steps_per_action_median']:.0f} + "
            f"{r['settle_steps_per_action_median']:.0f}) | {r['ms_per_step']:.2f} | "
            f"{r['deviation_mm_mean']:.2f} | {r['deviation_mm_max']:.2f} | "
            f"{100 * r['share_constraint']:.0f}% / {100 * r['share_position']:.0f}% / "
            f"{100 * r['share_advance']:.0f}% / {100 * r['share_python']:.0f}% |"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(summaries, indent=1) + "\n")
