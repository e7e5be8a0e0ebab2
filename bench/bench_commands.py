"""Whole commands side by side, as a user runs them: seconds and peak RSS per process.

    python bench/bench_commands.py infer      # pva-infer vs the torch eager loop on the same scene
    python bench/bench_commands.py fuse       # pva-fuse vs the straightforward (reference-shaped) fusion
    python bench/bench_commands.py            # both

``infer``: the released VA-MVSNet configuration (random weights of
``../shared/golden/vamvsnet_official``, N=5, D=192) on three reference views of the
temple (0, 1 and 6 with their pair.txt sources, 640x480), ``--levels 1
--no-fusion``. The eager loop is the same pipeline with the checkpoint's network
run by torch per reference view (``bench_infer.py``'s torch worker); ``pva-infer``
runs twice, with an empty and with a filled optimised-graph cache (cold and warm).

``fuse``: 16 views, 640x480 depth maps, 2560x1920 JPEG photos (an analytic scene,
so it needs no shared data), written as an MVSNet folder plus a DEPTHS folder;
``pva-fuse`` against a process that does what MVSNet_pytorch's fusion script does
(decode every photo at full size, the per-view straightforward rule of
``tests/naive_fusion.py``, write the PLY). Both clouds are checked equal in count.

Every command is its own process, timed from start to exit (``os.wait4`` gives
its own peak RSS); each pair alternates for ``--repeat`` rounds, medians shown.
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

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import CHECKPOINTS, REPO, TEMPLE, fmt_table  # noqa: E402

BENCH = os.path.dirname(os.path.abspath(__file__))
REFERENCES = (0, 1, 6)


def run_process(argv: list[str], env: dict | None = None) -> tuple[float, float]:
    """(wall seconds, peak RSS MiB) of one whole process; raises on failure."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({proc.returncode}):\n{err[-2000:]}")
    return wall, usage.ru_maxrss / 1024.0


def sub_scene(root: str, refs: tuple[int, ...]) -> str:
    """An MVSNet folder whose pair.txt keeps only ``refs`` (images and cams linked)."""
    from pvamvs.core.mvsnet_files import read_pair_file

    pairs = read_pair_file(os.path.join(TEMPLE, "pair.txt"))
    out = os.path.join(root, "temple3")
    os.makedirs(out)
    for sub in ("images", "cams"):
        os.symlink(os.path.join(TEMPLE, sub), os.path.join(out, sub))
    lines = [str(len(refs))]
    for r in refs:
        lines += [str(r), " ".join([str(len(pairs[r]))] + [f"{s} 1.0" for s in pairs[r]])]
    with open(os.path.join(out, "pair.txt"), "w") as f:
        f.write("\n".join(lines) + "\n")
    return out


def bench_infer(tmp: str, repeat: int, threads: int) -> list[list]:
    from common import export_model

    if not os.path.isdir(TEMPLE) or not os.path.isfile(CHECKPOINTS["vamvsnet"]):
        print(f"infer: skipped (needs {TEMPLE} and {CHECKPOINTS['vamvsnet']})")
        return []
    scene = sub_scene(tmp, REFERENCES)
    onnx_path = os.path.join(tmp, "va.onnx")
    t0 = time.perf_counter()
    export_model(CHECKPOINTS["vamvsnet"], 5, 192, onnx_path, "planes")
    print(f"infer: exported the released configuration in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    common_flags = ["--levels", "1", "--no-fusion", "--depth-sampling", "linear", "--interval-scale", "1", "--threads", str(threads), "--overwrite", "--no-preview"]
    eager = [sys.executable, os.path.join(BENCH, "bench_infer.py"), "--worker", "torch", "--ckpt", CHECKPOINTS["vamvsnet"], "--onnx", onnx_path,
             "--scene", scene, "--views", "5", "--depths", "192", "--levels", "1", "--no-fusion", "--threads", str(threads), "--out", os.path.join(tmp, "eager")]
    runtime = [shutil.which("pva-infer") or "pva-infer", scene, "--onnx", onnx_path, "-o", os.path.join(tmp, "ort"), *common_flags]
    times: dict[str, list[tuple[float, float]]] = {"torch eager": [], "pva-infer, cold cache": [], "pva-infer, warm cache": []}
    for i in range(repeat):
        cache = os.path.join(tmp, f"cache{i}")
        env = {**os.environ, "PVA_CACHE_DIR": cache}
        times["torch eager"].append(run_process(eager))
        times["pva-infer, cold cache"].append(run_process(runtime, env))
        times["pva-infer, warm cache"].append(run_process(runtime, env))
        print(f"infer: round {i + 1}/{repeat} done", file=sys.stderr)
    return rows("infer: 3 temple references, VA-MVSNet N=5 D=192, 640x480, 1 level", times, "torch eager")


def write_fuse_case(root: str, views: int = 16) -> tuple[str, str]:
    """An MVSNet scene (2560x1920 JPEGs, cams at that size) and a DEPTHS folder of 640x480 maps."""
    import cv2

    sys.path.insert(0, os.path.join(REPO, "tests"))
    from fusion_scenes import make_scene, perturb

    from pvamvs.core.mvsnet_files import write_cam, write_pair_file
    from pvamvs.core.pfm import write_pfm

    w, h, scale = 640, 480, 4
    scene = make_scene(n_views=views, width=w, height=h, n_sources=10)
    rng = np.random.default_rng(0)
    sc, dp = os.path.join(root, "scene"), os.path.join(root, "depths")
    for sub in ("images", "cams"):
        os.makedirs(os.path.join(sc, sub))
    for sub in ("depth_est", "confidence"):
        os.makedirs(os.path.join(dp, sub))
    texture = cv2.resize(rng.integers(0, 255, (h // 8, w // 8, 3), dtype=np.uint8), (w * scale, h * scale), interpolation=cv2.INTER_CUBIC)
    for v, cam in scene.cameras.items():
        cv2.imwrite(os.path.join(sc, "images", f"{v:08d}.jpg"), np.roll(texture, 7 * v, axis=1), [cv2.IMWRITE_JPEG_QUALITY, 92])
        write_cam(os.path.join(sc, "cams", f"{v:08d}_cam.txt"), cam.scaled(scale))
        write_pfm(os.path.join(dp, "depth_est", f"{v:08d}.pfm"), perturb(scene.depths[v], 0.002, 0.05, rng))
        write_pfm(os.path.join(dp, "confidence", f"{v:08d}.pfm"), rng.uniform(0.5, 1.0, (h, w)).astype(np.float32))
    write_pair_file(os.path.join(sc, "pair.txt"), {r: [(s, 1.0) for s in srcs] for r, srcs in scene.pairs.items()})
    return sc, dp


REFERENCE_FUSION = r"""
import os, sys
import cv2, numpy as np
sys.path.insert(0, {tests!r})
from naive_fusion import naive_fuse
from pvamvs.core.mvsnet_files import read_cam_file, read_pair_file
from pvamvs.core.pfm import read_pfm
from pvamvs.core.ply import write_ply
scene, depths, out = sys.argv[1:4]
pairs = read_pair_file(os.path.join(scene, "pair.txt"))
cams, ds, cs, imgs = {{}}, {{}}, {{}}, {{}}
for v in pairs:
    img = cv2.imread(os.path.join(scene, "images", f"{{v:08d}}.jpg"))[:, :, ::-1]
    d = read_pfm(os.path.join(depths, "depth_est", f"{{v:08d}}.pfm"))
    cam = read_cam_file(os.path.join(scene, "cams", f"{{v:08d}}_cam.txt"))
    cams[v] = cam.scaled(d.shape[1] / img.shape[1], d.shape[0] / img.shape[0])
    ds[v], cs[v], imgs[v] = d, read_pfm(os.path.join(depths, "confidence", f"{{v:08d}}.pfm")), img
points, finals = naive_fuse(cams, ds, cs, pairs, conf=0.9)
colors = np.concatenate([imgs[v][::4, ::4][finals[v]] for v in sorted(finals)]) if finals else np.zeros((0, 3), np.uint8)
write_ply(out, points, colors[: len(points)])
print(len(points))
"""


def bench_fuse(tmp: str, repeat: int, threads: int) -> list[list]:
    sc, dp = write_fuse_case(tmp)
    script = os.path.join(tmp, "reference_fusion.py")
    with open(script, "w") as f:
        f.write(REFERENCE_FUSION.format(tests=os.path.join(REPO, "tests")))
    ours = [shutil.which("pva-fuse") or "pva-fuse", sc, dp, "-o", os.path.join(tmp, "ours.ply"), "--conf", "0.9", "-q", "--threads", str(threads)]
    ref = [sys.executable, script, sc, dp, os.path.join(tmp, "ref.ply")]
    times: dict[str, list[tuple[float, float]]] = {"reference fusion": [], "pva-fuse": []}
    for i in range(repeat):
        times["reference fusion"].append(run_process(ref))
        times["pva-fuse"].append(run_process(ours))
        print(f"fuse: round {i + 1}/{repeat} done", file=sys.stderr)
    from pvamvs.core.ply import read_ply

    a, b = read_ply(os.path.join(tmp, "ours.ply"))[0], read_ply(os.path.join(tmp, "ref.ply"))[0]
    print(f"fuse: {len(a)} points from pva-fuse, {len(b)} from the reference ({'same' if len(a) == len(b) else 'DIFFERENT'} count)")
    return rows("fuse: 16 views, 640x480 maps, 2560x1920 JPEGs", times, "reference fusion")


def rows(title: str, times: dict[str, list[tuple[float, float]]], base: str) -> list[list]:
    med = {k: (statistics.median(t for t, _ in v), max(r for _, r in v)) for k, v in times.items()}
    out = [[title, "", "", "", ""]]
    for k, (t, r) in med.items():
        out.append([f"  {k}", f"{t:.2f}", f"{r:.0f}", f"{med[base][0] / t:.2f}x", f"{r / med[base][1]:.2f}x"])
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("cases", nargs="*", default=["infer", "fuse"], choices=["infer", "fuse"])
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", help="also write the table here")
    args = p.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="pva-bench-commands-")
    try:
        table = []
        if "infer" in args.cases:
            table += bench_infer(tmp, args.repeat, args.threads)
        if "fuse" in args.cases:
            table += bench_fuse(tmp, args.repeat, args.threads)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(fmt_table(["command", "wall s", "peak RSS MiB", "speed-up", "RSS ratio"], table))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(table, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
