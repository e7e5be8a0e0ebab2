"""How sure a model is where its depth is right: confidence maps against ground truth.

    python training/confidence_share.py OUT SCENE [OUT SCENE ...]

OUT is a ``pva-infer`` output folder (``depth_est/``, ``confidence/``), SCENE the
generated scene it was run on (``depths/`` at image size, 0 where there is no surface).
Ground truth is read at the maps' grid (image pixel 4x, 4y). One line per pair: the
ground-truth pixels, the share of them with confidence > 0.9, with depth within 1%,
and with both, and the mean confidence where there is no ground truth (a void).
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from pvamvs.core.cli_support import add_debug_flag, run_cli
from pvamvs.core.errors import InputError
from pvamvs.core.pfm import read_pfm

PROG = "confidence_share.py"


def pair_stats(out: str, scene: str, sure: float = 0.9, rel: float = 0.01) -> dict:
    conf_dir = os.path.join(out, "confidence")
    if not os.path.isdir(conf_dir):
        raise InputError(out, "no confidence/ folder (not a pva-infer output)")
    names = sorted(n for n in os.listdir(conf_dir) if n.endswith(".pfm"))
    conf, err, void = [], [], []
    for name in names:
        c = read_pfm(os.path.join(conf_dir, name))
        d = read_pfm(os.path.join(out, "depth_est", name))
        gt_path = os.path.join(scene, "depths", name)
        if not os.path.isfile(gt_path):
            raise InputError(gt_path, "no ground-truth depth for this view")
        gt = read_pfm(gt_path)
        step = gt.shape[0] // c.shape[0]
        g = gt[::step, ::step][: c.shape[0], : c.shape[1]]
        if g.shape != c.shape:
            raise InputError(gt_path, f"ground truth {gt.shape[1]}x{gt.shape[0]} does not cover the {c.shape[1]}x{c.shape[0]} map")
        ok = np.isfinite(g) & (g > 0)
        conf.append(c[ok])
        err.append(np.abs(d[ok] - g[ok]) / g[ok])
        void.append(c[~ok])
    if not names:
        raise InputError(conf_dir, "no confidence maps")
    c, e, v = (np.concatenate(a) for a in (conf, err, void))
    return {
        "pixels": int(c.size),
        "sure": float(np.mean(c > sure)),
        "right": float(np.mean(e < rel)),
        "sure_and_right": float(np.mean((c > sure) & (e < rel))),
        "void_conf": float(v.mean()) if v.size else float("nan"),
    }


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[1].strip())
    p.add_argument("pairs", nargs="+", metavar="OUT SCENE", help="pva-infer output folder, then its scene")
    add_debug_flag(p)
    return p


def run(args: argparse.Namespace) -> int:
    if len(args.pairs) % 2:
        raise InputError(args.pairs[-1], "give folders in pairs: OUT SCENE")
    for out, scene in zip(args.pairs[::2], args.pairs[1::2]):
        s = pair_stats(out, scene)
        print(f"{out}: {s['pixels']} ground-truth pixels: confidence > 0.9 {s['sure']:.0%}, within 1% {s['right']:.0%}, "
              f"both {s['sure_and_right']:.0%}; mean confidence without ground truth {s['void_conf']:.2f}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(PROG, build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
