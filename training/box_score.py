"""Score a fused cloud by its distance to a bounding box (as tests/test_real_scenes.py does).

    python training/box_score.py FUSED.ply --bbox XMIN YMIN ZMIN XMAX YMAX ZMAX

Prints the point count, the share of points within 5 mm of the box and the share
inside it (``--outliers``: how far out the others are, how dark, and how many lie in the
plane of one of the box's faces): the real-photo check of docs/training.md (the
Middlebury temple's box).
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from pvamvs.core.cli_support import run_cli
from pvamvs.core.ply import read_ply
from pvamvs.evaluation.box import distance_to_box


def score(args) -> int:
    xyz, rgb = read_ply(args.ply)[:2]
    pts = np.asarray(xyz, np.float64)
    d = distance_to_box(pts[:, :3], args.bbox)
    print(f"{args.ply}: {len(pts)} points, {np.mean(d <= args.within):.2%} within {args.within * 1000:g} mm of the box, "
          f"{np.mean(d == 0):.2%} inside")
    far = d > args.within
    if args.outliers and far.any():
        q = np.percentile(d[far], [25, 50, 75]) * 1000
        line = f"  outliers: {far.sum()} points, {q[0]:.1f} / {q[1]:.1f} / {q[2]:.1f} mm out (quartiles)"
        if rgb is not None and (~far).any():
            grey = np.asarray(rgb, np.float64).mean(axis=1)
            line += f"; median grey {np.median(grey[far]):.0f} against {np.median(grey[~far]):.0f} for the points on the box"
        print(line)
        planes = face_planes(pts[far, :3], args.bbox, args.plane_within)
        if planes:
            print(f"  of them within {args.plane_within * 1000:g} mm of a face's plane (a surface continuing it, such as a floor at the bottom face): "
                  + ", ".join(f"{n} at {face}" for face, n in planes))
    return 0


FACES = ("x min", "y min", "z min", "x max", "y max", "z max")


def face_planes(points: np.ndarray, bbox, tol: float) -> list[tuple[str, int]]:
    """(face, count) of the points lying within ``tol`` of a box face's plane
    (extended past the box), largest first; faces holding none are left out."""
    bounds = np.asarray(bbox, np.float64)
    counts = [(face, int(np.sum(np.abs(points[:, k % 3] - bounds[k]) <= tol))) for k, face in enumerate(FACES)]
    return sorted([c for c in counts if c[1]], key=lambda c: -c[1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("ply")
    p.add_argument("--bbox", type=float, nargs=6, required=True)
    p.add_argument("--within", type=float, default=0.005, help="distance counted as on the box (default 5 mm)")
    p.add_argument("--plane-within", type=float, default=0.01, help="--outliers: distance counted as in a face's plane (default 10 mm)")
    p.add_argument("--outliers", action="store_true", help="also describe the points farther out: distance quartiles, median grey level, how many lie in a face's plane")
    return run_cli("box_score.py", p, score, argv)


if __name__ == "__main__":
    sys.exit(main())
