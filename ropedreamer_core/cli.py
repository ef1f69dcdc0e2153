"""``ropedreamer``: the command-line front door of the core library.

Every subcommand (one module each in :mod:`ropedreamer_core.commands`) has ``--help``. Bad
arguments and bad input end with one line on stderr (``ropedreamer <command>: error: ...``) and a
non-zero exit, never a traceback.
"""

from __future__ import annotations

import argparse
import logging
import sys
from typing import Sequence

from ropedreamer_core.commands import (
    bag2data,
    bench_generate,
    bench_model,
    bench_sim,
    benchmark,
    calibrate,
    dataset_info,
    demo,
    evaluate,
    generate,
    learning_curve,
    pairing_eval,
    params,
    plan_eval,
    score_bag,
    train,
)
from ropedreamer_core.commands.common import EXIT_FAILURE, CliError, Parser

COMMANDS = (
    generate,
    bench_generate,
    dataset_info,
    bench_sim,
    train,
    params,
    bench_model,
    evaluate,
    calibrate,
    benchmark,
    bag2data,
    score_bag,
    pairing_eval,
    plan_eval,
    learning_curve,
    demo,
)
"""The subcommands' modules, in the order ``ropedreamer --help`` lists them."""

WRITES_AND_DOCS: dict[str, tuple[str, str]] = {
    "generate": ("a dataset directory: shard_NNNNN.npz files and manifest.json", "docs/simulation.md"),
    "bench-generate": ("three scratch datasets, throughput.json and throughput.md", "docs/scale.md"),
    "dataset-info": ("nothing but its printout (and --json when given)", "docs/simulation.md"),
    "bench-sim": ("a table of wall time, steps and deviation on stdout (and --json)", "docs/simulation.md"),
    "train": ("a run directory: best.pt, last.pt, metrics.csv, loss_curves.png", "docs/training.md"),
    "params": ("a table of parameter counts on stdout", "docs/model.md"),
    "bench-model": ("a speed table on stdout (and --json when given)", "docs/speed.md"),
    "evaluate": ("a report directory: report.md, report.json and per-step figures", "docs/evaluation.md"),
    "calibrate": ("a copy of the checkpoint with its calibration", "docs/uncertainty.md"),
    "benchmark": ("a benchmark directory: one run per model, benchmark.md and figures", "docs/evaluation.md"),
    "bag2data": ("a dataset directory in the generator's format", "docs/ros.md"),
    "score-bag": ("score.json, a table and figures", "docs/ros.md"),
    "pairing-eval": ("pairing.json and pairing.md: paired, mis-paired and dropped actions", "docs/ros.md"),
    "plan-eval": ("a directory: plan_eval.md, plan_eval.json and figures", "docs/planning.md"),
    "learning-curve": ("a directory: one run per size, curve.json, curve.md, learning_curve.png", "docs/training.md"),
    "demo": ("a directory: a small dataset, a tiny model's run and its report", "../README.md"),
}
"""What each subcommand writes and the page that explains it (the end of its ``--help``)."""


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="ropedreamer", description="RopeDreamer: learned rope dynamics (core library CLI).")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    for name, subparser in sub.choices.items():
        writes, page = WRITES_AND_DOCS[name]
        subparser.epilog = f"Writes {writes}. Details: {page.removeprefix('../')}."
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    try:
        args.func(args)
    except (CliError, ValueError, OSError, RuntimeError, KeyError) as error:
        message = error.args[0] if isinstance(error, KeyError) and error.args else error
        print(f"ropedreamer {args.command}: error: {message}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print(f"ropedreamer {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
