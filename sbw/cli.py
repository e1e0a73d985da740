"""The ``sbw`` command line: simulation, delay bounds, nodes, router and the demo.

Every command takes ``--json`` (one JSON object on stdout; progress and logs on
stderr). A bad argument is one line on stderr and exit status 2, never a trace.
Heavy modules are imported inside the commands so ``sbw --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

EXIT_USAGE = 2


class UsageError(ValueError):
    """A bad argument value found after parsing: reported as one line, exit status 2."""


class OneLineParser(argparse.ArgumentParser):
    """argparse, but errors are a single line (no usage dump)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def emit(payload: dict[str, Any], as_json: bool, text: Callable[[dict[str, Any]], str]) -> None:
    """Print a command's result: one JSON object, or the human-readable text."""
    if as_json:
        json.dump(payload, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(text(payload) + "\n")
    sys.stdout.flush()


def build_parser() -> OneLineParser:
    from sbw import commands_bound, commands_demo, commands_nodes, commands_sim

    parser = OneLineParser(prog="sbw", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    commands_sim.register(sub)
    commands_bound.register(sub)
    commands_nodes.register(sub)
    commands_demo.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except ValueError as exc:  # UsageError and the cores' validation errors
        sys.stderr.write(f"sbw {args.command}: error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write(f"sbw {args.command}: interrupted\n")
        return 130
