"""What the subcommands share: the one-line error, the parser class and argument types."""

from __future__ import annotations

import argparse

EXIT_USAGE = 2
EXIT_FAILURE = 1


class CliError(Exception):
    """An error the user can fix; printed as one line."""


class Parser(argparse.ArgumentParser):
    """A parser whose usage errors are one line (``ropedreamer <command>: error: ... (see --help)``)."""

    def error(self, message: str) -> None:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def add_perceived_rope_arguments(parser: argparse.ArgumentParser) -> None:
    """``--rope-points L`` and ``--link-length-mm``: bags of a perception system's ropes, made the
    model's ropes through the predictor's perception front end (bag2data, score-bag)."""
    parser.add_argument(
        "--rope-points",
        type=positive_int,
        default=0,
        metavar="L",
        help="the bag(s) hold a perception system's ropes (N noisy points, several frames per settled rope): "
        "make them ropes of L points (70 for the shipped model) through the predictor's perception front end",
    )
    parser.add_argument(
        "--link-length-mm", type=float, default=10.0, help="link length of those L-point ropes [mm] (default 10)"
    )


def perceived_rope(args: argparse.Namespace) -> tuple[int, float]:
    """``(rope points L (0: the bag's ropes as they are), link length [m])`` of those arguments."""
    if not args.link_length_mm > 0:
        raise CliError(f"--link-length-mm must be positive, got {args.link_length_mm}")
    return args.rope_points, 1e-3 * args.link_length_mm
