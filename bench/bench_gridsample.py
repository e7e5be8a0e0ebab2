"""What onnxruntime's CPU GridSample costs per output point and per sampled value.

    python bench/bench_gridsample.py                  # 160x120 grids, 1 and 2 threads
    python bench/bench_gridsample.py --size 160x120 --repeat 7

One GridSample node alone (bilinear, zeros padding) on random features and a grid
like a plane sweep's (a mildly distorted identity), in both ``align_corners``
modes and several (batch N, channels C) shapes. With ``align_corners=0`` onnxruntime
first builds a per-point sampling plan for each batch item on one thread and then
shares the channels among the threads; so time per point minus the C=1 case,
over C, is the cost per channel, and the C=1 time is mostly the serial plan.
The network warps N=4 sources of C=32 at 1/4 of the image size per depth plane.
Prints the best of ``--repeat`` timings of 10 calls each.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import onnxruntime as ort
from onnx import TensorProto, helper

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import fmt_table  # noqa: E402

SHAPES = ((4, 32), (4, 8), (4, 1), (1, 128))


def grid_sample_model(align_corners: int) -> bytes:
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, ["n", "c", "h", "w"])
    g = helper.make_tensor_value_info("g", TensorProto.FLOAT, ["n", "ho", "wo", 2])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, None)
    node = helper.make_node("GridSample", ["x", "g"], ["y"], align_corners=align_corners, mode="linear", padding_mode="zeros")
    graph = helper.make_graph([node], "grid_sample", [x, g], [y])
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 20)], ir_version=9).SerializeToString()


def sweep_like_grid(rng: np.random.Generator, n: int, h: int, w: int) -> np.ndarray:
    yy, xx = np.meshgrid(np.linspace(-1, 1, h), np.linspace(-1, 1, w), indexing="ij")
    grid = np.stack([xx * 0.9 + 0.05, yy * 0.95 - 0.02], -1)[None].repeat(n, 0)
    return (grid + rng.normal(0, 0.01, grid.shape)).astype(np.float32)


def best_seconds(session: ort.InferenceSession, feeds: dict, repeat: int, calls: int = 10) -> float:
    session.run(None, feeds)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(calls):
            session.run(None, feeds)
        times.append((time.perf_counter() - t0) / calls)
    return min(times)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", default="160x120", help="feature map WxH (default 160x120: a 640x480 image at 1/4)")
    p.add_argument("--repeat", type=int, default=7)
    args = p.parse_args(argv)
    w, h = (int(v) for v in args.size.split("x"))
    rng = np.random.default_rng(0)
    rows = []
    for threads in (1, 2):
        for align in (0, 1):
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = threads
            session = ort.InferenceSession(grid_sample_model(align), opts, providers=["CPUExecutionProvider"])
            for n, c in SHAPES:
                feeds = {"x": rng.standard_normal((n, c, h, w)).astype(np.float32), "g": sweep_like_grid(rng, n, h, w)}
                t = best_seconds(session, feeds, args.repeat)
                rows.append([threads, align, n, c, f"{t * 1e3:.2f}", f"{t / (n * h * w) * 1e9:.1f}", f"{t / (n * c * h * w) * 1e9:.2f}"])
    print(f"GridSample, bilinear, zeros padding, {w}x{h} grids, onnxruntime {ort.__version__}")
    print(fmt_table(["threads", "align_corners", "N", "C", "ms per call", "ns per point", "ns per sample"], rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
