"""Shared command-line behaviour: bad input is one line on stderr and exit 2.

Every ``pva-*`` command wraps its ``run(args)`` with :func:`run_cli`:
``<command>: error: <path>: <what is wrong>``; ``--debug`` shows the traceback.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from typing import Callable, Sequence

from pvamvs.core.errors import InputError
from pvamvs.core.options import SizeRule

EXIT_BAD_INPUT = 2


def _number(kind: type, text: str):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not {'an integer' if kind is int else 'a number'}: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return value


def positive(kind: type = float) -> Callable[[str], float | int]:
    """argparse ``type=``: a finite number of ``kind`` that is > 0."""

    def parse(text: str):
        value = _number(kind, text)
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value

    return parse


def image_size(minimum: int = 1, multiple: int = 1) -> Callable[[str], tuple[int, int]]:
    """argparse ``type=``: ``WxH`` with both sides >= ``minimum`` and multiples of ``multiple``."""
    return SizeRule(minimum, multiple).parse


def nonneg_int(text: str) -> int:
    """argparse ``type=``: an integer >= 0."""
    value = _number(int, text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def nonneg_float(text: str) -> float:
    """argparse ``type=``: a finite number >= 0."""
    value = _number(float, text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def finite(text: str) -> float:
    """argparse ``type=``: any finite number."""
    return _number(float, text)


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS, Windows
        return max(1, os.cpu_count() or 1)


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
