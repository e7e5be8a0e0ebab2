"""Progress reporting for long evaluations: one rewritten line on a terminal, silence elsewhere.

The metric functions take an optional ``progress(label, done, total)`` callable and call it
after each chunk of work, so they stay plain functions over arrays; only the command line
decides whether anything is shown.
"""
from __future__ import annotations

import sys
from typing import Callable, Optional, TextIO

ProgressFn = Callable[[str, int, int], None]

# Below this many items a step finishes in well under a second; a progress line would
# only flicker, so the terminal reporter stays quiet.
MIN_ITEMS_SHOWN = 200_000


def report(progress: Optional[ProgressFn], label: str, done: int, total: int) -> None:
    if progress is not None:
        progress(label, done, total)


def terminal_progress(stream: TextIO | None = None, min_items: int = MIN_ITEMS_SHOWN) -> Optional[ProgressFn]:
    """A reporter writing ``label: NN%`` to ``stream`` (stderr), or ``None`` when it is not a TTY.

    Returning ``None`` (rather than a reporter that discards) lets callers skip the work of
    reporting entirely when output goes to a file or a pipe, where ``\\r`` lines are noise.
    """
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    if not (callable(isatty) and isatty()):
        return None
    last: dict[str, int] = {}

    def show(label: str, done: int, total: int) -> None:
        if total < min_items:
            return
        pct = int(100 * done / total) if total else 100
        if last.get(label) == pct and done < total:
            return  # nothing visible changed; spare the terminal
        last[label] = pct
        end = "\n" if done >= total else ""
        stream.write(f"\r{label}: {pct:3d}%{end}")
        stream.flush()

    return show
