"""Score a fused cloud by its distance to a bounding box (as tests/test_real_scenes.py does).

    python training/box_score.py FUSED.ply --bbox XMIN YMIN ZMIN XMAX YMAX ZMAX

Prints the point count, the share of points within 5 mm of the box and the share
inside it (``--outliers``: how far out the others are and how dark): the real-photo check of docs/training.md (the Middlebury temple's box).
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from pvamvs.core.cli_support import run_cli
from pvamvs.core.ply import read_ply


def distance_to_box(points: np.ndarray, bbox) -> np.ndarray:
    lo, hi = np.array(bbox[:3]), np.array(bbox[3:])
    return np.linalg.norm(np.maximum(np.maximum(lo - points, points - hi), 0), axis=1)


def score(args) -> int:
    xyz, rgb = read_ply(args.ply)[:2]
    pts = np.asarray(xyz, np.float64)
    d = distance_to_box(pts[:, :3], args.bbox)
    print(f"{args.ply}: {len(pts)} points, {np.mean(d <= args.within):.2%} within {args.within * 1000:g} mm of the box, "
          f"{np.mean(d == 0):.2%} inside")
    far = d > args.within
    if args.outliers and far.any() and rgb is not None and (~far).any():
        grey = np.asarray(rgb, np.float64).mean(axis=1)
        q = np.percentile(d[far], [25, 50, 75]) * 1000
        print(f"  outliers: {far.sum()} points, {q[0]:.1f} / {q[1]:.1f} / {q[2]:.1f} mm out (quartiles); "
              f"median grey {np.median(grey[far]):.0f} against {np.median(grey[~far]):.0f} for the points on the box")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("ply")
    p.add_argument("--bbox", type=float, nargs=6, required=True)
    p.add_argument("--within", type=float, default=0.005, help="distance counted as on the box (default 5 mm)")
    p.add_argument("--outliers", action="store_true", help="also describe the points farther out: distance quartiles, median grey level")
    return run_cli("box_score.py", p, score, argv)


if __name__ == "__main__":
    sys.exit(main())
