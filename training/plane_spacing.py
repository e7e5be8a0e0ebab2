"""How far apart a scene's depth planes lie in its source images, in feature pixels.

    python training/plane_spacing.py SCENE [SCENE ...] [--bbox X0 Y0 Z0 X1 Y1 Z1] [--depths 192]

For each reference view and its first N-1 sources (pair.txt order), a 5x5 grid of
the reference's pixels is cast to every depth hypothesis (D planes over the scene's
range, sampled as pva-infer samples them) and projected into the source; the step between two
consecutive planes is measured at the network's 1/4 scale. One line per scene
(median and 10th-90th percentiles over all steps), and the pool when several are
given. The network sees this spacing along its cost volume's depth axis, so a model
is trained for the spacings of the scenes it is trained on: 192x160 synthetic
renders at D=192 lie near 0.04 px per plane, a real 640x480 ring near 0.27.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from pvamvs.cli.scene_args import add_scene_flags, load_scene_from_args
from pvamvs.core.cli_support import add_debug_flag, positive, run_cli
from pvamvs.core.hypotheses import SAMPLINGS
from pvamvs.runtime.plane_spacing import scene_plane_steps

PROG = "plane_spacing.py"


def describe(name: str, steps: np.ndarray, depths: int, sampling: str) -> str:
    if steps.size == 0:
        return f"{name}: no reference view with a source in front of it"
    p10, p50, p90 = np.percentile(steps, [10, 50, 90])
    return f"{name}: D={depths} {sampling}: {p50:.3g} px per plane at 1/4 scale (10th-90th percentiles {p10:.3g}-{p90:.3g})"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[1].strip())
    p.add_argument("scenes", nargs="+", metavar="SCENE", help="scene folders (any layout pva-infer reads)")
    add_scene_flags(p)
    p.add_argument("--depths", type=positive(int), default=192, help="D, depth planes (default 192)")
    p.add_argument("--depth-sampling", choices=SAMPLINGS, default="inverse", help="hypothesis sampling, as pva-infer's (default inverse, the bundled model's)")
    p.add_argument("--interval-scale", type=positive(float), default=1.0, help="MVSNet interval scale, as pva-infer's (default 1)")
    p.add_argument("--views", type=positive(int), default=5, help="N: each reference and its first N-1 sources (default 5)")
    add_debug_flag(p)
    return p


def run(args: argparse.Namespace) -> int:
    pooled = []
    for root in args.scenes:
        args.scene = root
        steps = scene_plane_steps(load_scene_from_args(args), args.depths, args.depth_sampling, args.views, args.interval_scale)
        print(describe(root, steps, args.depths, args.depth_sampling))
        pooled.append(steps)
    if len(pooled) > 1:
        print(describe(f"{len(pooled)} scenes", np.concatenate(pooled), args.depths, args.depth_sampling))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(PROG, build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
