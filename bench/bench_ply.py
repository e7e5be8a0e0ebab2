"""PLY speed: ``core.ply`` (NumPy) against the trimesh path it replaced, on the same cloud.

    nice python bench/bench_ply.py               # 1M coloured points, best of 3
    nice python bench/bench_ply.py --points 100000 --repeat 5

Write: ``write_ply`` against building a ``trimesh.Trimesh`` and exporting it with
``trimesh.exchange.ply.export_ply`` (what ``write_ply`` did before), both written
through ``core.atomic.atomic_path``.
Read: ``read_ply`` against ``trimesh.load`` plus taking the colours out of its raw
vertex data (what ``read_ply`` did before). The two writers must produce the same
bytes and the two readers the same arrays; the bench fails otherwise. trimesh's
timings leave out its import, which is measured on its own, in fresh interpreters
(best of ``--repeat``), against importing ``pvamvs.core.ply``.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from pvamvs.core.atomic import atomic_path
from pvamvs.core.ply import read_ply, write_ply


def trimesh_write(path: str, pts: np.ndarray, rgb: np.ndarray) -> None:
    import trimesh

    attrs = {"red": rgb[:, 0], "green": rgb[:, 1], "blue": rgb[:, 2]}
    mesh = trimesh.Trimesh(vertices=pts, faces=np.zeros((0, 3), np.int64), process=False, validate=False, vertex_attributes=attrs)
    data = trimesh.exchange.ply.export_ply(mesh, encoding="binary", vertex_normal=False)
    with atomic_path(path, suffix=".ply") as tmp:  # as write_ply, then and now
        with open(tmp, "wb") as f:
            f.write(data)


def trimesh_read(path: str) -> tuple[np.ndarray, np.ndarray | None]:
    import trimesh

    geom = trimesh.load(path, file_type="ply", process=False)
    pts = np.asarray(geom.vertices, dtype=np.float32).reshape(-1, 3)
    raw = geom.metadata["_ply_raw"]["vertex"]["data"]
    return pts, np.stack([raw["red"], raw["green"], raw["blue"]], axis=1).astype(np.uint8)


def best(fns, repeat: int) -> list[float]:
    """Best time of each function, running them in turn (a, b, a, b, ...) so that
    they share the machine's background load."""
    times = [[] for _ in fns]
    for _ in range(repeat):
        for fn, t in zip(fns, times):
            t0 = time.perf_counter()
            fn()
            t.append(time.perf_counter() - t0)
    return [min(t) for t in times]


def import_seconds(module: str, repeat: int) -> float:
    code = f"import time; t = time.perf_counter(); import {module}; print(time.perf_counter() - t)"
    return min(float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout) for _ in range(repeat))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    rng = np.random.default_rng(0)
    pts = rng.normal(size=(args.points, 3)).astype(np.float32)
    rgb = rng.integers(0, 256, (args.points, 3)).astype(np.uint8)
    imp_trimesh = import_seconds("trimesh", args.repeat)
    imp_ply = import_seconds("pvamvs.core.ply", args.repeat)
    import trimesh  # noqa: F401  (imported here so that its import stays out of the timings below)

    with tempfile.TemporaryDirectory() as tmp:
        ours, theirs = os.path.join(tmp, "ours.ply"), os.path.join(tmp, "trimesh.ply")
        w_new, w_old = best([lambda: write_ply(ours, pts, rgb), lambda: trimesh_write(theirs, pts, rgb)], args.repeat)
        with open(ours, "rb") as a, open(theirs, "rb") as b:
            if a.read() != b.read():
                sys.exit("the two writers' files differ")
        r_new, r_old = best([lambda: read_ply(theirs), lambda: trimesh_read(ours)], args.repeat)
        p1, c1 = read_ply(theirs)
        p2, c2 = trimesh_read(ours)
        if not (np.array_equal(p1, p2) and np.array_equal(c1, c2) and np.array_equal(p1, pts) and np.array_equal(c1, rgb)):
            sys.exit("the two readers' arrays differ")
        size = os.path.getsize(ours)
    rows = [("write", w_new, w_old), ("read", r_new, r_old), ("import (fresh process)", imp_ply, imp_trimesh)]
    print(f"{args.points} coloured points, {size / 2**20:.1f} MiB file (identical bytes from both writers), best of {args.repeat}")
    print(f"{'':24s} {'core.ply (s)':>13s} {'trimesh (s)':>12s} {'ratio':>7s}")
    for name, new, old in rows:
        print(f"{name:24s} {new:13.4f} {old:12.4f} {old / new:6.1f}x")
    print("import row: pvamvs.core.ply (which imports numpy) against trimesh (which imports numpy too)")


if __name__ == "__main__":
    main()
