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


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="ropedreamer", description="RopeDreamer: learned rope dynamics (core library CLI).")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in COMMANDS:
        command.add_parser(sub)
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
