"""Helpers the tests import: the repository, the shared data and console scripts."""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType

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


def training_tool(name: str) -> ModuleType:
    """A script of training/ (not a package) loaded as a module, to call its main() in-process."""
    spec = importlib.util.spec_from_file_location(name, REPO / "training" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses look their module up there
    if str(REPO / "training") not in sys.path:  # as when run as a script: its siblings import by name
        sys.path.append(str(REPO / "training"))
    spec.loader.exec_module(mod)
    return mod
