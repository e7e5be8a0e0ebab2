"""Shared command-line behaviour: bad input is one line on stderr and exit 2.

Every ``pva-*`` command wraps its ``run(args)`` with :func:`run_cli`:
``<command>: error: <path>: <what is wrong>``; ``--debug`` shows the traceback.
"""
from __future__ import annotations

import argparse
import sys
from typing import Callable, Sequence

from .errors import InputError

EXIT_BAD_INPUT = 2


def add_debug_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--debug", action="store_true", help="show tracebacks for errors")


def run_cli(
    prog: str,
    parser: argparse.ArgumentParser,
    run: Callable[[argparse.Namespace], int | None],
    argv: Sequence[str] | None = None,
) -> int:
    args = parser.parse_args(argv)
    try:
        return int(run(args) or 0)
    except InputError as e:
        if getattr(args, "debug", False):
            raise
        print(f"{prog}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
