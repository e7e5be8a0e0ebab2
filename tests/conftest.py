"""Fixtures and markers. Tests that need ../shared skip with the reason when it is absent.

Markers are given by what a test module uses, so a torch-free install can run
``pytest -m "not torch"``: ``torch`` (imports torch or the torch packages, or runs
pva-export / pva-train), ``shared`` (reads ../shared), ``slow`` (builds a virtual
environment or runs long training).
"""
from __future__ import annotations

import os
import re
import sys
import tempfile

import pytest

TORCH_USE = re.compile(r"^\s*(import torch|from torch|from pvamvs\.(models|export))\b|pva-export|pva-train|importorskip\(\"torch\"", re.M)
SLOW_USE = re.compile(r"venv\.EnvBuilder|python -m build|steps_per_epoch=30")


def pytest_collection_modifyitems(config, items):
    seen: dict[str, tuple[bool, bool, bool]] = {}
    for item in items:
        path = str(item.path)
        if path not in seen:
            src = item.path.read_text()
            seen[path] = (bool(TORCH_USE.search(src)), "shared_path(" in src or "SHARED" in src, bool(SLOW_USE.search(src)))
        torch, shared, slow = seen[path]
        for name, on in (("torch", torch), ("shared", shared), ("slow", slow)):
            if on:
                item.add_marker(name)


def pytest_configure(config):
    # onnxruntime's optimised graphs go to a folder of this run, not the user's cache.
    if "PVA_CACHE_DIR" not in os.environ:
        os.environ["PVA_CACHE_DIR"] = tempfile.mkdtemp(prefix="pva-test-cache-")


@pytest.fixture(scope="session")
def python() -> str:
    return sys.executable
