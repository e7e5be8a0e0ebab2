"""Fusion speed and memory: ``fusion.fuse_depth_maps`` against the straightforward
per-view implementation of the same rule (``tests/naive_fusion.py``), on the same inputs.

    nice python bench/bench_fusion.py            # DTU scale: 49 views, 400x296, 10 sources
    nice python bench/bench_fusion.py --quick    # smoke run, a few seconds

Inputs are synthetic but consistent: the analytic scene of ``tests/fusion_scenes.py``
ray-traced into every view, with 0.2% depth noise and 3% outlier pixels. The
confidences are drawn so that a chosen fraction of pixels passes ``conf > 0.9``
(preferring the object, as real networks do), because that fraction decides the
fast path's work: it checks only photometrically valid pixels, the straightforward
version checks all. For scale: MVSNet's real temple maps (golden/temple_mvsnet)
pass conf > 0.8 at 9-25% of pixels, 17% on average. 100% is the worst case.

Each implementation runs in its own process (so peak RSS is its own), after a
one-view warm-up; timings are the best of ``--repeat`` runs, alternating the
implementations to share the machine's load fairly. All must produce the identical
cloud; the bench fails otherwise. The straightforward version's large matrix
products run on OpenBLAS's threads, which on a busy machine slow it a lot;
``OPENBLAS_NUM_THREADS=1`` gives the comparison without that effect (the fast path
keeps its products small enough to stay on one thread either way).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

from pvamvs.fusion.filter_fuse import FusionOptions, fuse_depth_maps

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from fusion_scenes import make_scene, perturb  # noqa: E402  (test fixtures, not installed)
from naive_fusion import naive_fuse  # noqa: E402

IMPLS = {
    "naive": "straightforward (per view, per source, all pixels)",
    "fast": "fuse_depth_maps",
    "fast2": "fuse_depth_maps, workers=2",
}


def make_inputs(n_views: int, width: int, height: int, n_sources: int, fraction: float, seed: int = 0):
    scene = make_scene(n_views, width, height, n_sources, spread_deg=25.0)
    rng = np.random.default_rng(seed)
    depths, confs = {}, {}
    for v, gt in scene.depths.items():
        depths[v] = perturb(gt, 0.002, 0.03, rng)
        # Rank pixels, object (the sphere, nearer than 640) first, randomly within
        # each part; the first `fraction` get confidences above 0.9.
        rank = np.argsort(rng.random(gt.size) + (gt.ravel() >= 640), kind="stable")
        c = rng.uniform(0.3, 0.9, gt.size)
        top = rank[: int(round(fraction * gt.size))]
        c[top] = rng.uniform(0.905, 1.0, top.size)
        confs[v] = c.reshape(gt.shape).astype(np.float32)
    return scene, depths, confs


def worker(args) -> None:
    scene, depths, confs = make_inputs(args.views, args.width, args.height, args.sources, args.fraction)
    opt = FusionOptions(conf=0.9, min_views=3, reproj=1.0, rel_depth=0.01, workers=2 if args.worker == "fast2" else 1)

    def run(pairs):
        if args.worker == "naive":
            return naive_fuse(scene.cameras, depths, confs, pairs, conf=0.9, min_views=3, reproj=1.0, rel_depth=0.01)[0]
        return fuse_depth_maps(scene.cameras, depths, confs, None, pairs, opt)[0]

    # Warm-up on one view: thread pools and first-call costs out of the timing.
    first = next(iter(scene.pairs))
    run({first: scene.pairs[first]})
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0, c0 = time.perf_counter(), time.process_time()
    points = run(scene.pairs)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    photo = float(np.mean([(c > np.float32(0.9)).mean() for c in confs.values()]))
    np.save(args.points_out, points)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"seconds": seconds, "cpu": cpu, "rss_before_kib": rss_before, "peak_rss_kib": peak, "points": len(points), "photo": photo}))


def run_worker(impl: str, args, fraction: float, out: str) -> dict:
    cmd = [
        sys.executable, os.path.abspath(__file__), "--worker", impl, "--points-out", out,
        "--views", str(args.views), "--width", str(args.width), "--height", str(args.height),
        "--sources", str(args.sources), "--fraction", str(fraction),
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{impl} worker failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--views", type=int, default=49)
    p.add_argument("--width", type=int, default=400)
    p.add_argument("--height", type=int, default=296)
    p.add_argument("--sources", type=int, default=10)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--fractions", default="0.17,0.35,1.0", help="fractions of pixels with conf > 0.9")
    p.add_argument("--no-workers", action="store_true", help="skip the workers=2 rows")
    p.add_argument("--quick", action="store_true", help="9 views of 160x120, 1 repeat")
    p.add_argument("--worker", choices=list(IMPLS), help=argparse.SUPPRESS)
    p.add_argument("--points-out", help=argparse.SUPPRESS)
    p.add_argument("--fraction", type=float, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        worker(args)
        return
    if args.quick:
        args.views, args.width, args.height, args.sources, args.repeat = 9, 160, 120, 4, 1
    impls = {k: v for k, v in IMPLS.items() if not (args.no_workers and k == "fast2")}
    blas = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    print(
        f"fusion bench: {args.views} views, {args.width}x{args.height} maps, {args.sources} sources, "
        f"conf 0.9 / 3 views / 1 px / 0.01; best of {args.repeat}, each run in its own process; "
        f"{os.cpu_count()} CPUs, OPENBLAS_NUM_THREADS={blas}"
    )
    rows = []
    failed = False
    with tempfile.TemporaryDirectory() as tmp:
        for fraction in (float(f) for f in args.fractions.split(",")):
            runs = {k: [] for k in impls}
            for _ in range(args.repeat):
                for impl in impls:
                    runs[impl].append(run_worker(impl, args, fraction, os.path.join(tmp, f"{impl}.npy")))
            base = np.load(os.path.join(tmp, "naive.npy"))
            t_naive = min(r["seconds"] for r in runs["naive"])
            c_naive = min(r["cpu"] for r in runs["naive"])
            for impl, name in impls.items():
                other = np.load(os.path.join(tmp, f"{impl}.npy"))
                same = other.shape == base.shape and np.array_equal(other, base)
                failed |= not same
                t = min(r["seconds"] for r in runs[impl])
                c = min(r["cpu"] for r in runs[impl])
                r = runs[impl][0]
                rows.append(
                    (
                        f"{r['photo'] * 100:.0f}%",
                        name,
                        f"{t:.3f}",
                        f"{t_naive / t:.1f}x",
                        f"{c:.3f}",
                        f"{c_naive / c:.1f}x",
                        f"{max(x['peak_rss_kib'] for x in runs[impl]) / 1024:.0f}",
                        f"{r['rss_before_kib'] / 1024:.0f}",
                        str(r["points"]),
                        "yes" if same else "NO",
                    )
                )
    head = ("conf>0.9", "implementation", "wall s", "speedup", "CPU s", "CPU speedup", "peak RSS MiB", "RSS before MiB", "points", "identical")
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    print("| " + " | ".join(h.ljust(w) for h, w in zip(head, widths)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in rows:
        print("| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |")
    print(
        "wall s / CPU s: best of the runs (CPU time sums all threads; it moves less than wall time when\n"
        "the machine is busy). RSS before: the process with its inputs loaded and warmed up, before\n"
        "fusing; peak RSS includes it."
    )
    if failed:
        raise SystemExit("the implementations produced different clouds")


if __name__ == "__main__":
    main()
