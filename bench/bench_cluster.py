"""Scenes per hour through ``pva-infer --ray`` with 1 and 2 workers, against the plain
single-process ``pva-infer`` on the same scenes, side by side on this machine.

    python bench/bench_cluster.py                      # 2 generated scenes, 5 views 640x480, bundled model (N=5, D=192)
    python bench/bench_cluster.py --scenes 3 --levels 3

Each configuration is the command a user types, timed as a whole (wall clock):

- ``plain``: ``pva-infer SCENE`` once per scene (all CPUs as onnxruntime threads);
- ``ray-W``: ``pva-infer --ray local --workers W --cpus-per-worker C/W FOLDER``
  (starts a local Ray cluster of C = all CPUs, W actors each loading the model).

Reported: wall seconds, scenes per hour, the per-view network time from the
summaries (median), and the overhead of going through Ray: (ray-1 wall - plain
wall) / views, with the fixed part (cluster start, actor and model load) shown
apart as ``ray start`` (the same ray-1 command re-run on its finished outputs, where
every view is resumed and only fusion runs, minus the plain re-run of the same).
Outputs of every Ray run are compared byte for byte with the plain run's.

Measured 2026-12-17 on the 2-core machine while other jobs kept its load average at
6-15 (so the wall times are dominated by that load, and the order of the runs in a
round matters more than Ray does; one round each, levels 1, 640x480, N=5, D=192):

    2 scenes x 5 views:  plain 212.4 s (33.9 scenes/h, 20.65 s/view)  ray-1 144.4 s (49.9/h, 12.20 s/view)  ray-2 116.9 s (61.6/h)
    1 scene  x 5 views:  plain  79.9 s (45.1 scenes/h, 13.74 s/view)  ray-1  63.9 s (56.3/h,  8.40 s/view)  ray-2  49.0 s (73.5/h)
    ray start (local cluster + actor + model load, per command): 11.6 s and 7.1 s; outputs byte-identical in every run

Ray came out faster only because the plain run met more of the other jobs' load: the
per-view network time differs as much between the two plain runs (20.6 vs 13.7 s) as
between plain and Ray. What the numbers do bound: the per-view cost of going through
Ray (a remote call returning a few hundred bytes; maps stay on disk) is below what this
load lets one measure, and the fixed cost is the cluster start, 7-12 s per command here
(with --ray ADDRESS on a running cluster only the actors' model load, ~1.5 s, remains).
Unloaded (3.2 s/view network), a single 5-view scene would pay that fixed cost on ~16 s
of work, more than the 10% target; it is amortised over a folder of scenes or a
long-running cluster. Re-measure on a quiet machine with ``--repeat 3``.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import fmt_table  # noqa: E402


def timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0"})
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
    return time.perf_counter() - t0


def outputs(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != "summary.json" and ".pva" not in p.parts
    }


def view_seconds(folder: Path) -> list[float]:
    return [v["seconds"] for s in sorted(folder.rglob("summary.json")) for v in json.loads(s.read_text())["views"]]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", type=int, default=2)
    p.add_argument("--views", type=int, default=5)
    p.add_argument("--size", default="640x480")
    p.add_argument("--levels", type=int, default=1, help="pyramid levels (1: the network alone per view, the overhead target)")
    p.add_argument("--cpus", type=int, default=os.cpu_count() or 1)
    p.add_argument("--repeat", type=int, default=1, help="interleaved rounds; medians are reported")
    p.add_argument("--keep", help="work folder to keep (default: a temporary one)")
    args = p.parse_args()
    work = Path(args.keep or tempfile.mkdtemp(prefix="bench-cluster-"))
    scenes = work / "scenes"
    for i in range(args.scenes):
        if not (scenes / f"s{i}").is_dir():
            subprocess.run(["pva-synth", "scene", str(scenes / f"s{i}"), "--seed", str(100200 + i), "--views", str(args.views),
                            "--size", args.size, "--depth-num", "192"], check=True, capture_output=True)
    flags = ["--levels", str(args.levels), "--no-preview"]
    rows: list[list[str]] = []
    runs: dict[str, list[float]] = {"plain": [], "ray-1": [], "ray-2": []}
    secs: dict[str, list[float]] = {k: [] for k in runs}
    same = {"plain": "-"}
    starts = []
    plain = work / "plain"
    for _ in range(args.repeat):  # interleaved, so that the configurations share the machine's load
        for old in ("plain", "ray1", "ray2"):
            shutil.rmtree(work / old, ignore_errors=True)
        runs["plain"].append(sum(timed(["pva-infer", str(scenes / f"s{i}"), "-o", str(plain / f"s{i}"), *flags]) for i in range(args.scenes)))
        secs["plain"] += view_seconds(plain)  # before the re-run below, whose summaries list no views
        rerun_plain = sum(timed(["pva-infer", str(scenes / f"s{i}"), "-o", str(plain / f"s{i}"), *flags]) for i in range(args.scenes))
        ref = {i: outputs(plain / f"s{i}") for i in range(args.scenes)}
        for w in (1, 2):
            out = work / f"ray{w}"
            name = f"ray-{w}"
            cmd = ["pva-infer", "--ray", "local", "--workers", str(w), "--cpus-per-worker", str(max(1, args.cpus // w)), str(scenes), "-o", str(out), *flags]
            runs[name].append(timed(cmd))
            secs[name] += view_seconds(out)
            if w == 1:
                starts.append(timed(cmd) - rerun_plain)
            equal = all(outputs(out / f"s{i}") == ref[i] for i in range(args.scenes))
            same[name] = "yes" if equal and same.get(name, "yes") == "yes" else "NO"
    walls = {k: statistics.median(v) for k, v in runs.items()}
    start = statistics.median(starts)
    views = args.scenes * args.views
    for name, wall in walls.items():
        rows.append([
            name, f"{wall:.1f}", f"{3600 * args.scenes / wall:.1f}", f"{statistics.median(secs[name]):.2f}",
            f"{(wall - walls['plain']) / views:+.2f}" if name != "plain" else "-", f"{wall / walls['plain']:.3f}", same[name],
        ])
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{args.scenes} scenes x {args.views} views {args.size}, levels {args.levels}, bundled model, {args.cpus} CPUs, "
          f"median of {args.repeat} interleaved rounds, load average at the end {load:.1f}; work folder {work}")
    print(fmt_table(["run", "wall s", "scenes/hour", "net s/view (median)", "overhead s/view vs plain", "x plain", "bytes equal"], rows))
    print(f"ray start (cluster + actor + model load, fixed per command): {start:.1f} s; "
          f"per-view overhead without it: {(walls['ray-1'] - walls['plain'] - start) / views:+.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
