"""Report speed and size: OUT/report.html for a 1M-point cloud and for a 16-view 640x480 run.

    nice python bench/bench_report.py              # median of 3, each in a fresh process
    nice python bench/bench_report.py --repeat 5 --points 1000000

The output folders are generated here (no shared data): 640x480 photos of random
texture in an MVSNet scene, level-0 maps of 160x120 (depth, confidence), their cams
and preview panels, a summary.json as pva-infer writes it and a coloured fused.ply.
Each timing is one ``write_report`` in a fresh interpreter, imports of plotly and
the pipeline included (what the report adds to a pva-infer run, which has imported
the pipeline but not plotly); "write" leaves the imports out.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

from pvamvs.core.camera import Camera
from pvamvs.core.mvsnet_files import write_cam, write_pair_file
from pvamvs.core.pfm import write_pfm
from pvamvs.core.ply import write_ply
from pvamvs.pipeline.preview import preview_panel, write_preview

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import fmt_table  # noqa: E402


def make_run(root: str, views: int, size: tuple[int, int], points: int, seed: int = 0) -> str:
    """A scene and a pva-infer output folder for it; returns the output folder."""
    rng = np.random.default_rng(seed)
    w, h = size
    scene, out = os.path.join(root, "scene"), os.path.join(root, "out")
    for sub in ("scene/images", "scene/cams", "out/depth_est", "out/confidence", "out/cams", "out/preview"):
        os.makedirs(os.path.join(root, sub))
    K = np.array([[0.9 * w, 0, w / 2], [0, 0.9 * w, h / 2], [0, 0, 1.0]])
    records, fused = [], []
    for v in range(views):
        angle = 2 * np.pi * v / views
        R = cv2.Rodrigues(np.array([0.0, angle, 0.0]))[0]
        E = np.eye(4)
        E[:3, :3] = R
        E[:3, 3] = -R @ np.array([2 * np.sin(angle), 0.0, -2 * np.cos(angle)])
        cam = Camera(K, E, 1.0, 0.01, 192, size=(w, h))
        texture = cv2.resize(rng.random((h // 8, w // 8, 3)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC).clip(0, 1)
        cv2.imwrite(os.path.join(scene, "images", f"{v:08d}.png"), (texture * 255).astype(np.uint8))
        write_cam(os.path.join(scene, "cams", f"{v:08d}_cam.txt"), cam, np.linspace(1.0, 3.0, 192))
        depth = (2.0 + 0.3 * rng.random((h // 4, w // 4))).astype(np.float32)
        conf = rng.random((h // 4, w // 4)).astype(np.float32)
        write_pfm(os.path.join(out, "depth_est", f"{v:08d}.pfm"), depth)
        write_pfm(os.path.join(out, "confidence", f"{v:08d}.pfm"), conf)
        write_cam(os.path.join(out, "cams", f"{v:08d}_cam.txt"), cam.scaled(0.25), np.linspace(1.0, 3.0, 192))
        write_preview(os.path.join(out, "preview", f"{v:08d}.png"), preview_panel(texture, depth, conf, (1.0, 3.0)))
        sources = [(v + d) % views for d in (1, -1, 2, -2)]
        records.append({"ref": v, "name": f"{v:08d}", "sources": sources, "seconds": 4.9, "depth_range": [1.0, 3.0], "note": ""})
        fused.append({"view": v, "points": points // views})
    write_pair_file(os.path.join(scene, "pair.txt"), {v: [(s, 1.0) for s in r["sources"]] for v, r in enumerate(records)})
    write_ply(os.path.join(out, "fused.ply"), rng.normal(0, 0.3, (points, 3)).astype(np.float32), rng.integers(0, 256, (points, 3)).astype(np.uint8))
    summary = {
        "model": {"path": "bundled.onnx", "arch": "vamvsnet", "views": 5, "depths": [192, 96, 48], "fusion_conf": 0.5},
        "provider": "CPUExecutionProvider",
        "scene": {"root": scene, "format": "mvsnet", "views": views, "notes": []},
        "views": records, "skipped": {}, "resumed": [], "warnings": [],
        "seconds_per_view_median": 4.9, "seconds_network_total": 4.9 * views,
        "fusion": {"points": points, "seconds": 1.0, "mmp_replaced_pixels": 0, "views": fused,
                   "options": {"conf": 0.5, "min_views": 3, "reproj": 1.0, "rel_depth": 0.01, "max_sources": None, "upsample": 1, "voxel": None}},
    }
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(summary, f)
    return out


WORKER = """
import json, sys, time
t0 = time.perf_counter()
from pvamvs.pipeline.report import ReportOptions, write_report
import plotly.io
t1 = time.perf_counter()
r = write_report(sys.argv[1], options=ReportOptions(max_points=int(sys.argv[2])))
t2 = time.perf_counter()
print(json.dumps({"total": t2 - t0, "write": t2 - t1, "bytes": r.bytes, "shown": r.shown, "points": r.points}))
"""


def measure(folder: str, max_points: int, repeat: int) -> dict:
    runs = []
    for _ in range(repeat):
        proc = subprocess.run([sys.executable, "-c", WORKER, folder, str(max_points)], capture_output=True, text=True, check=True)
        runs.append(json.loads(proc.stdout))
    return {"total": statistics.median(r["total"] for r in runs), "write": statistics.median(r["write"] for r in runs),
            "bytes": runs[0]["bytes"], "shown": runs[0]["shown"], "points": runs[0]["points"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=1_000_000, help="points of the large cloud (default 1000000)")
    ap.add_argument("--run-points", type=int, default=50_000, help="points of the 16-view run's cloud (default 50000)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cases = [
        (f"16 views 640x480, {args.run_points:,} points", 16, args.run_points, 200_000),
        (f"16 views 640x480, {args.points:,} points (default cap 200,000 shown)", 16, args.points, 200_000),
        (f"16 views 640x480, {args.points:,} points, --max-points {args.points}", 16, args.points, args.points),
    ]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        made: dict[int, str] = {}
        for name, views, points, cap in cases:
            if points not in made:
                t = time.perf_counter()
                made[points] = make_run(os.path.join(tmp, str(points)), views, (640, 480), points)
                print(f"generated the {points:,}-point folder in {time.perf_counter() - t:.1f} s", file=sys.stderr)
            m = measure(made[points], cap, args.repeat)
            rows.append([name, f"{m['shown']:,}", f"{m['bytes'] / 1e6:.1f}", f"{m['total']:.2f}", f"{m['write']:.2f}"])
    print(f"write_report, median of {args.repeat} fresh processes")
    print(fmt_table(["output folder", "points drawn", "page (MB)", "seconds (with imports)", "seconds (write)"], rows))


if __name__ == "__main__":
    main()
