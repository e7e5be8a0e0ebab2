"""A long-lived DepthModel: many infer calls on rotating scenes, RSS along the way.

    python bench/bench_soak.py                      # 1,000 calls, bundled model, 64x64, 10 scenes
    python bench/bench_soak.py --calls 5000 --size 96x64 --scenes 25 --threads 1

Each scene is ``--views`` random images (7) with their cameras and D hypotheses;
call i takes scene (i // views) mod scenes and, as ``pva-infer`` does, the next
reference in it with the N-1 views after it as sources: the feature cache reuses
a scene's images while it lasts, then must evict them for the next scene. Prints RSS (``/proc/self/statm``) after the
warm-up (``--warmup`` calls, 50) and every ``--every`` calls, then the growth
after the warm-up; with ``--clear-every K`` the feature cache is cleared every
K calls (what an application does between jobs). Nothing is asserted; the test
``tests/test_embedding.py`` runs a 200-call version and asserts < 5%.
"""
from __future__ import annotations

import argparse
import gc
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import random_views, rss_mib  # noqa: E402


def make_scene(seed: int, n: int, w: int, h: int, d: int):
    return random_views(seed, n, w, h, d, 2.0 + 0.01 * seed)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--onnx", help="model (default: the bundled model)")
    p.add_argument("--calls", type=int, default=1000)
    p.add_argument("--warmup", type=int, default=50)
    p.add_argument("--every", type=int, default=100)
    p.add_argument("--size", default="64x64")
    p.add_argument("--scenes", type=int, default=10)
    p.add_argument("--views", type=int, default=7, help="images per scene")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--clear-every", type=int, default=0)
    args = p.parse_args()
    from pvamvs.runtime.bundled import bundled_model_path
    from pvamvs.runtime.onnx_model import DepthModel

    w, h = (int(v) for v in args.size.split("x"))
    model = DepthModel(args.onnx or bundled_model_path(), threads=args.threads)
    n = model.views
    scenes = [make_scene(1000 + k, max(args.views, n), w, h, model.info.depth_at(0)) for k in range(args.scenes)]

    def call(i: int):
        images, cams, hyp = scenes[(i // len(scenes[0][0])) % len(scenes)]
        ids = [(i + k) % len(images) for k in range(n)]
        return [images[j] for j in ids], [cams[j] for j in ids], hyp

    print(f"model {model.describe()}")
    print(f"{args.calls} calls at {args.size}, N={n}, {args.scenes} rotating scenes of {len(scenes[0][0])} views; "
          f"RSS after load {rss_mib():.1f} MiB")
    t0 = time.perf_counter()
    warm = None
    for i in range(1, args.calls + 1):
        model.infer(*call(i))
        if args.clear_every and i % args.clear_every == 0:
            model.clear_feature_cache()
        if i == args.warmup:
            gc.collect()
            warm = rss_mib()
            print(f"after {i:5d} calls: RSS {warm:.1f} MiB (warm-up done)")
        elif i % args.every == 0:
            gc.collect()
            print(f"after {i:5d} calls: RSS {rss_mib():.1f} MiB, feature cache {len(model._features)} entries, "
                  f"{(time.perf_counter() - t0) / i * 1000:.0f} ms/call")
    gc.collect()
    end = rss_mib()
    if warm:
        print(f"growth after the warm-up: {end - warm:+.1f} MiB ({100 * (end - warm) / warm:+.2f}%) "
              f"from {args.warmup} to {args.calls} calls; feature stats {model.feature_stats}")


if __name__ == "__main__":
    main()
