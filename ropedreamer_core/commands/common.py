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
