"""Helpers the tests import: the repository, the shared data and console scripts."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("PVA_SHARED", REPO.parent / "shared"))


def shared_path(*parts: str) -> Path:
    """A file under ../shared (or $PVA_SHARED), or skip the test saying which one is missing."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"needs {p} (the project's shared data, absent on a fresh clone)")
    return p


def run_cmd(*args: str, check: bool = True, **kw) -> subprocess.CompletedProcess:
    """Run a console script of this package as a user would."""
    proc = subprocess.run([*args], capture_output=True, text=True, **kw)
    if check and proc.returncode != 0:
        raise AssertionError(f"{' '.join(args)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return proc
