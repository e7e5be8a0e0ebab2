"""What onnxruntime's per-node cost is for the exported graphs' shape arithmetic.

    python bench/bench_node_overhead.py              # 13,000 nodes, 1 and 2 threads

The planes graphs have ~55k nodes, most of them Shape -> Gather -> Unsqueeze ->
Concat -> Reshape chains for the dynamic H and W; onnxruntime's profiler charges
them ~13% of a call, but it adds its own cost per node. This runs a graph of only
such chains (on a small tensor with dynamic dims, so nothing folds) and prints the
seconds per run and per node, with graph optimisations on and off.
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


def chain_model(blocks: int) -> bytes:
    """``blocks`` reshape chains of five tiny nodes each, one after another."""
    inits = [
        helper.make_tensor("zero", TensorProto.INT64, [], [0]),
        helper.make_tensor("axis0", TensorProto.INT64, [1], [0]),
        helper.make_tensor("minus1", TensorProto.INT64, [1], [-1]),
    ]
    nodes, cur = [], "x"
    for k in range(blocks):
        nodes += [
            helper.make_node("Shape", [cur], [f"s{k}"]),
            helper.make_node("Gather", [f"s{k}", "zero"], [f"g{k}"], axis=0),
            helper.make_node("Unsqueeze", [f"g{k}", "axis0"], [f"u{k}"]),
            helper.make_node("Concat", [f"u{k}", "minus1"], [f"c{k}"], axis=0),
            helper.make_node("Reshape", [cur, f"c{k}"], [f"r{k}"]),
        ]
        cur = f"r{k}"
    graph = helper.make_graph(
        nodes, "chains", [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["a", "b"])],
        [helper.make_tensor_value_info(cur, TensorProto.FLOAT, None)], initializer=inits,
    )  # fmt: skip
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)], ir_version=8).SerializeToString()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--nodes", type=int, default=13000, help="tiny nodes in the graph (a multiple of 5)")
    p.add_argument("--repeat", type=int, default=20)
    args = p.parse_args()
    model = chain_model(max(1, args.nodes // 5))
    n_nodes = 5 * max(1, args.nodes // 5)
    x = np.ones((4, 8), np.float32)
    rows = []
    for optimised in (True, False):
        for threads in (1, 2):
            so = ort.SessionOptions()
            so.intra_op_num_threads = threads
            so.log_severity_level = 3
            if not optimised:
                so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
            sess = ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])
            sess.run(None, {"x": x})
            t = time.perf_counter()
            for _ in range(args.repeat):
                sess.run(None, {"x": x})
            dt = (time.perf_counter() - t) / args.repeat
            rows.append(("on" if optimised else "off", str(threads), str(n_nodes), f"{dt * 1e3:.2f}", f"{dt / n_nodes * 1e6:.2f}"))
    print(fmt_table(["graph optimisations", "threads", "nodes", "ms per run", "us per node"], rows))


if __name__ == "__main__":
    main()
