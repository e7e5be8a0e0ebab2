"""Dependencies run one way: core <- runtime, fusion, evaluation, synthetic <- pipeline <- cli.

The torch side (models, export) builds on core alone. Every ``import`` in the
packages, at any depth of the code (lazy ones inside functions too), is checked.
"""
from __future__ import annotations

import ast

from support import REPO

# package -> the packages it may import (besides itself)
ALLOWED = {
    "core": set(),
    "runtime": {"core"},
    "fusion": {"core"},
    "evaluation": {"core"},
    "synthetic": {"core"},
    "pipeline": {"core", "runtime", "fusion", "evaluation", "synthetic"},
    "cli": {"core", "runtime", "fusion", "evaluation", "synthetic", "pipeline"},
    "models": {"core"},
    "export": {"core", "models"},
}


def imported_packages(path, package: str) -> set[tuple[str, int]]:
    """(pvamvs package, line) of each import in the file; relative ones resolved."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 1:
                names = [f"pvamvs.{package}"]
            elif node.level > 1:
                names = [f"pvamvs.{node.module}" if node.module else "pvamvs"]
            elif node.module:
                names = [node.module]
        for name in names:
            parts = name.split(".")
            if parts[0] == "pvamvs" and len(parts) > 1:
                found.add((parts[1], node.lineno))
    return found


def violations() -> list[str]:
    bad = []
    for package, allowed in ALLOWED.items():
        for path in sorted((REPO / package).rglob("*.py")):
            for dep, line in imported_packages(path, package):
                if dep != package and dep not in allowed:
                    bad.append(f"{path.relative_to(REPO)}:{line} imports pvamvs.{dep}")
    return bad


def test_imports_run_one_way():
    assert violations() == []


def test_no_cycle_between_packages():
    # Built from the code, not from ALLOWED: a cycle would show even if ALLOWED allowed it.
    edges: dict[str, set[str]] = {p: set() for p in ALLOWED}
    for package in ALLOWED:
        for path in (REPO / package).rglob("*.py"):
            edges[package] |= {d for d, _ in imported_packages(path, package) if d != package and d in edges}

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        return any(n == goal or (n not in seen and reaches(n, goal, seen | {n})) for n in edges[start])

    assert [p for p in edges if reaches(p, p, set())] == []


def test_the_check_sees_a_wrong_way_import(tmp_path):
    # The checker itself: a runtime module importing the pipeline is caught.
    f = tmp_path / "bad.py"
    f.write_text("def f():\n    from pvamvs.pipeline.infer import infer_scene\n")
    assert imported_packages(f, "runtime") == {("pipeline", 2)}
    g = tmp_path / "rel.py"
    g.write_text("from ..fusion import ply\n")
    assert imported_packages(g, "runtime") == {("fusion", 1)}


def test_the_plain_commands_do_not_import_ray():
    # Ray is the optional cluster extra: only ``pva-infer --ray`` imports it.
    import subprocess
    import sys

    mods = "pvamvs.cli.infer, pvamvs.cli.fuse, pvamvs.pipeline.cluster, pvamvs.pipeline.reconstruction"
    code = f"import sys, {mods}; assert 'ray' not in sys.modules; pvamvs.cli.infer.build_parser(); print('ok')"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.stdout.strip() == "ok", proc.stderr[-2000:]
