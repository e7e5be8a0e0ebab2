"""Choose a model's photometric fusion threshold on tuning scenes (recorded as ``pva.fusion_conf``).

    python training/calibrate_conf.py MODEL.onnx [--cases 100103:demo:arc,...] [--confs 0.9,0.7,...]

For each tuning scene (seed:mix:rig[:camera], camera default or real; seeds kept apart from every scene that
README or default.json reports), the model infers every view once (3 levels,
as pva-demo), then the maps are fused at each threshold and the cloud scored
as pva-demo scores it. Prints one line per scene and threshold and the mean
F-score per threshold; the threshold to record is the highest one whose mean
F-score is within ``--slack`` (0.002) of the best mean: below it the F-score
plateaus, and a higher threshold keeps the cloud cleaner. Each scene's depth planes'
spacing (:mod:`pvamvs.runtime.plane_spacing`) is printed too: a threshold suits the
spacings it was calibrated at.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

import numpy as np

from pvamvs.core.cli_support import image_size
from pvamvs.core.progress import Progress
from pvamvs.fusion.filter_fuse import FusionOptions
from pvamvs.fusion.mmp import LOW_SHARE, MMPOptions
from pvamvs.pipeline.demo import score
from pvamvs.pipeline.fuse import fuse_result
from pvamvs.pipeline.infer import InferOptions, infer_scene
from pvamvs.runtime.onnx_model import DepthModel
from pvamvs.runtime.plane_spacing import scene_plane_steps
from pvamvs.runtime.scene_loader import load_scene
from pvamvs.synthetic.generate import generate_scene

TUNING = "100103:demo:arc,100104:demo:arc,100105:demo:arc,100113:holdout:walk,100114:holdout:walk,100115:holdout:arc"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("onnx")
    p.add_argument("--cases", default=TUNING, help=f"seed:mix:rig[:camera], comma-separated (default {TUNING})")
    p.add_argument("--scenes", help="comma list of scene folders already generated (e.g. by training/generate_real.sh), scored instead of --cases")
    p.add_argument("--confs", default="0.9,0.8,0.7,0.6,0.5,0.4,0.3")
    p.add_argument("--size", type=image_size(), default=(320, 256), help="WxH of the --cases scenes (default 320x256, pva-demo's); a real capture's planes lie further apart in pixels than a small render's (training/plane_spacing.py)")
    p.add_argument("--mmp-low-share", type=float, default=LOW_SHARE,
                   help=f"MMP replaces level-k pixels with confidence below this share of each threshold (default {LOW_SHARE:.4g}, MMP's; 1: every pixel under the threshold)")
    p.add_argument("--slack", type=float, default=0.002)
    p.add_argument("--threads", type=int, default=0)
    args = p.parse_args()
    model = DepthModel(args.onnx, threads=args.threads)
    confs = [float(c) for c in args.confs.split(",")]
    fscores = {c: [] for c in confs}
    spacings = []
    cases = args.scenes.split(",") if args.scenes else args.cases.split(",")
    for case in cases:
        with tempfile.TemporaryDirectory() as tmp:
            if args.scenes:
                folder = case
                with open(os.path.join(folder, "scene.json")) as f:
                    params = json.load(f)
                seed, mix, rig = str(params["seed"]), params["mix"], params["rig"]
                camera = [params["camera"]] if "camera" in params else []
            else:
                seed, mix, rig, *camera = case.split(":")
                folder = os.path.join(tmp, "scene")
                generate_scene(folder, int(seed), n_views=10, size=args.size, rig=rig, mix=mix,
                               depth_num=model.info.depths[0], overwrite=True, camera=camera[0] if camera else "default")
            scene = load_scene(folder)
            steps = scene_plane_steps(scene, model.info.depths[0], model.info.depth_sampling, model.views)
            spacings.append(steps)
            print(f"{seed} {mix} {rig}: {np.median(steps):.3g} px per plane at 1/4 scale", flush=True)
            result = infer_scene(model, scene, os.path.join(tmp, "rec"), InferOptions(levels=3, overwrite=True),
                                 Progress(len(scene.reference_ids())))
            for c in confs:
                mmp = MMPOptions(eps_low=args.mmp_low_share * c)
                rep = fuse_result(result, scene, os.path.join(tmp, "fused.ply"), FusionOptions(conf=c), mmp)
                m = score(folder, result, rep.xyz)["cloud"] or {"precision": 0.0, "recall": 0.0, "fscore": 0.0}
                fscores[c].append(m["fscore"])
                print(f"{seed} {mix} {rig}{' ' + camera[0] if camera else ''} conf > {c:g}: {rep.points} points, P {m['precision']:.3f} R {m['recall']:.3f} F {m['fscore']:.3f}", flush=True)
    means = {c: float(np.mean(f)) for c, f in fscores.items()}
    for c in confs:
        print(f"conf > {c:g}: mean F {means[c]:.4f}")
    top = max(means.values())
    best = max(c for c in confs if means[c] >= top - args.slack)
    print(f"best: {best:g} at {np.median(np.concatenate(spacings)):.3g} px per plane (the cases' median)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
