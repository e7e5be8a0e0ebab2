"""How often ``--orient auto`` turns every view of a synthetic rig upright.

    python bench/bench_orientation.py [--seeds 200] [--views 5,8,16]

For each rig kind of ``pvamvs.synthetic.rigs`` (world up +z, some ring rigs taken
upside down or at steep elevations) and each seed and view count, finds the scene's
up (``runtime.orientation.scene_up``), turns each view by its quarter turns and
counts the rigs where the direction was undecided (views left as they are), where
every view ends within 87 degrees of upright (image up . world up >= 0.05), where
some view does not, and where some view was turned further from upright than it was
(worse than ``--orient none``). Cameras only: no images, no network.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import fmt_table  # noqa: E402

from pvamvs.runtime.orientation import quarter_turns, scene_up, turn_view  # noqa: E402
from pvamvs.synthetic.rigs import make_rig  # noqa: E402

WORLD_UP = np.array([0.0, 0.0, 1.0])


def outcome(cameras) -> tuple[str, bool]:
    """The rig's outcome, and whether some view ends further from upright than it was."""
    up = scene_up(cameras)
    if up is None:
        return "undecided", False
    before, after = [], []
    for cam in cameras:
        _, turned = turn_view(np.zeros((8, 8)), cam, quarter_turns(cam, up), 1)
        before.append(-cam.R[1] @ WORLD_UP)
        after.append(-turned.R[1] @ WORLD_UP)
    worse = bool(np.any(np.array(after) < np.array(before) - 1e-9))
    if min(after) >= 0.05:
        return "all upright", worse
    return ("upside down" if up @ WORLD_UP < 0 else "some view sideways or down"), worse


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=200)
    p.add_argument("--views", default="5,8,16")
    args = p.parse_args(argv)
    counts = [int(v) for v in args.views.split(",")]
    kinds = ("undecided", "all upright", "upside down", "some view sideways or down")
    rows = []
    for rig in ("arc", "walk", "ring"):
        tally = dict.fromkeys(kinds, 0)
        worse = 0
        for seed in range(args.seeds):
            for n in counts:
                kind, made_worse = outcome(make_rig(rig, np.random.default_rng(seed), n, (128, 96)).cameras)
                tally[kind] += 1
                worse += made_worse
        rows.append([rig, str(args.seeds * len(counts))] + [str(tally[k]) for k in kinds] + [str(worse)])
    print(fmt_table(["rig", "rigs", "undecided", "all views upright", "up taken as down", "some view not upright",
                     "some view turned away from upright"], rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
