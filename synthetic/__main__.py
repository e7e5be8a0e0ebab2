"""``python -m pvamvs.synthetic``: write synthetic scenes, datasets and ground-truth clouds.

    scene OUT --seed S [--views N] [--size WxH] [--rig arc|walk|ring] [--mix M] [--camera default|real] [--depth-num D]
    scenes OUT --seeds A:B [--split NAME] [--rigs arc,walk,ring] [--workers K] ...
    dtu OUT --seeds A:B [--lights L] ...
    gt-cloud SCENE -o OUT.ply [--step 4]

Bad input: one line ``pva-synth: error: <path>: <problem>`` and exit status 2.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

from pvamvs.core.cli_support import add_debug_flag, image_size, run_cli
from pvamvs.synthetic.composition import MIXES
from pvamvs.synthetic.generate import generate_dtu_layout, generate_scene, generate_scenes
from pvamvs.synthetic.ground_truth import gt_points, median_scene_depth, read_scene_depths
from pvamvs.synthetic.render import CAMERAS
from pvamvs.synthetic.rigs import RIGS

PROG = "pva-synth"


def _seeds(text: str) -> list[int]:
    """``A:B`` (A..B-1) or a comma list."""
    try:
        if ":" in text:
            a, b = (int(v) for v in text.split(":"))
            return list(range(a, b))
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be A:B or a comma list, got {text!r}") from None


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--views", type=int, default=10)
    p.add_argument("--size", type=image_size(minimum=8), default=(320, 256), help="WxH (default 320x256)")
    p.add_argument("--mix", choices=sorted(MIXES), default="train")
    p.add_argument("--depth-num", type=int, default=48, help="intervals in the cam files' depth line")
    p.add_argument("--heterogeneity", type=float, default=1.0, help="per-view lighting/exposure change, 0 = none")
    p.add_argument("--overwrite", action="store_true")
    add_debug_flag(p)


def _camera(p: argparse.ArgumentParser) -> None:
    p.add_argument("--camera", choices=CAMERAS, default="default",
                   help="how views are photographed: default, or real (stronger vignetting, defocus, exposure and white-balance changes, noise, JPEG)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("scene", help="one MVSNet-layout scene with depths/")
    p.add_argument("out")
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--rig", choices=RIGS, default="arc")
    _common(p)
    _camera(p)
    p = sub.add_parser("scenes", help="many scenes, one folder per seed, and a list file")
    p.add_argument("out")
    p.add_argument("--seeds", type=_seeds, required=True)
    p.add_argument("--split", default="train")
    p.add_argument("--rigs", default="arc,walk", help="rigs drawn per seed (comma list)")
    p.add_argument("--rig-weights", default=None, help="their probabilities (comma list)")
    p.add_argument("--workers", type=int, default=1)
    _common(p)
    _camera(p)
    p = sub.add_parser("dtu", help="MVSNet's DTU training layout (shared rig, several lightings)")
    p.add_argument("out")
    p.add_argument("--seeds", type=_seeds, required=True)
    p.add_argument("--lights", type=int, default=3)
    p.add_argument("--rig-seed", type=int, default=0)
    p.add_argument("--split", default="train")
    _common(p)
    p = sub.add_parser("gt-cloud", help="ground-truth PLY from a generated scene's depths/")
    p.add_argument("scene")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--step", type=int, default=4, help="pixel step (4 = the network's map pixels)")
    add_debug_flag(p)
    return parser


def _scenes_chunk(job: tuple) -> None:
    out, seeds, kwargs = job
    generate_scenes(out, seeds, split=f".part-{seeds[0]}", **kwargs)
    os.remove(os.path.join(out, f".part-{seeds[0]}.txt"))


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    common = dict(n_views=args.views, size=args.size, mix=args.mix, depth_num=args.depth_num, heterogeneity=args.heterogeneity) if args.cmd != "gt-cloud" else {}
    if args.cmd in ("scene", "scenes"):
        common["camera"] = args.camera
    if args.cmd == "scene":
        s = generate_scene(args.out, args.seed, rig=args.rig, overwrite=args.overwrite, **common)
        print(f"{args.out}: {len(s.cameras)} views {s.size[0]}x{s.size[1]}, {s.content.n_objects} objects, rig {s.rig} ({time.perf_counter() - t0:.1f} s)")
    elif args.cmd == "scenes":
        rigs = tuple(args.rigs.split(","))
        weights = tuple(float(v) for v in args.rig_weights.split(",")) if args.rig_weights else None
        kwargs = dict(rigs=rigs, rig_weights=weights, **common)
        if args.workers > 1:
            chunks = [args.seeds[i :: args.workers] for i in range(args.workers) if args.seeds[i :: args.workers]]
            with ProcessPoolExecutor(args.workers) as ex:
                list(ex.map(_scenes_chunk, [(args.out, c, kwargs) for c in chunks]))
        names = generate_scenes(args.out, args.seeds, split=args.split, **kwargs)  # fills gaps, writes the list
        print(f"{args.out}: {len(names)} scenes listed in {args.split}.txt ({time.perf_counter() - t0:.1f} s)")
    elif args.cmd == "dtu":
        scenes = generate_dtu_layout(args.out, args.seeds, n_lights=args.lights, rig_seed=args.rig_seed, split=args.split, overwrite=args.overwrite, **common)
        print(f"{args.out}: {len(scenes)} scans x {args.views} views x {args.lights} lightings ({time.perf_counter() - t0:.1f} s)")
    else:
        from pvamvs.core.ply import write_ply

        cams, depths = read_scene_depths(args.scene)
        pts = gt_points(cams, depths, args.step)
        write_ply(args.output, pts)
        print(f"{args.output}: {len(pts)} points; median scene depth {median_scene_depth(depths):.6g}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(PROG, build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
