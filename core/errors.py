"""The one error type the command-line tools turn into a one-line message."""
from __future__ import annotations

import os


class InputError(Exception):
    """Bad user input: ``path`` names the offending file or folder."""

    def __init__(self, path: str | os.PathLike | None, message: str):
        self.path = None if path is None else os.fspath(path)
        self.message = message
        super().__init__(f"{self.path}: {message}" if self.path else message)
