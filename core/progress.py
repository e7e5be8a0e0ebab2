"""Progress for long runs: a redrawn line on a terminal, nothing otherwise."""
from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, total: int, label: str = "views", stream=None, enabled: bool | None = None):
        self.total = total
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.done = 0
        self.start = time.perf_counter()

    def step(self, note: str = "") -> None:
        self.done += 1
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        per = elapsed / self.done
        eta = per * (self.total - self.done)
        bar = "#" * int(20 * self.done / max(self.total, 1))
        self.stream.write(
            f"\r[{bar:<20}] {self.done}/{self.total} {self.label}  {per:.2f} s/view  ETA {eta:.0f} s  {note:<24}"
        )
        if self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()
