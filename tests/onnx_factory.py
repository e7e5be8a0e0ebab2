"""Tiny real ONNX graphs that follow the runtime's contract (core.onnx_contract),
built with the ``onnx`` helper API, for tests of model-file checks.

The graph is cheap and deterministic: ``confidence`` is the reference image's
grey level pooled 4x4, ``depth`` the mean of the depth hypotheses plus 0 x that.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper

from pvamvs.core.onnx_contract import ModelInfo

IR_VERSION = 8  # opset 17's; also read by the oldest onnxruntime pyproject allows


def contract_graph(views: int = 3, depth: int = 8, *, graph_views: int | None = None, graph_depth: int | None = None,
                   extra_nodes=(), extra_initializers=()) -> onnx.GraphProto:
    n = graph_views or views
    d = graph_depth or depth
    inputs = [
        helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, n, 3, "H", "W"]),
        helper.make_tensor_value_info("src_rot", TensorProto.FLOAT, [1, n - 1, 3, 3]),
        helper.make_tensor_value_info("src_trans", TensorProto.FLOAT, [1, n - 1, 3]),
        helper.make_tensor_value_info("depth_values", TensorProto.FLOAT, [1, d]),
    ]
    outputs = [
        helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, "h", "w"]),
        helper.make_tensor_value_info("confidence", TensorProto.FLOAT, [1, "h", "w"]),
    ]
    init = [
        helper.make_tensor("zero_idx", TensorProto.INT64, [], [0]),
        helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0]),
        helper.make_tensor("axis1", TensorProto.INT64, [1], [1]),
        *extra_initializers,
    ]
    nodes = [
        helper.make_node("Gather", ["images", "zero_idx"], ["ref"], axis=1),  # [1, 3, H, W]
        helper.make_node("ReduceMean", ["ref"], ["grey"], axes=[1], keepdims=1),  # [1, 1, H, W]
        helper.make_node("AveragePool", ["grey"], ["pooled"], kernel_shape=[4, 4], strides=[4, 4]),
        helper.make_node("Squeeze", ["pooled", "axis1"], ["confidence"]),  # [1, H/4, W/4]
        helper.make_node("ReduceMean", ["depth_values"], ["dmean"], axes=[1], keepdims=1),  # [1, 1]
        helper.make_node("Unsqueeze", ["dmean", "axis1"], ["dmean3"]),  # [1, 1, 1]
        helper.make_node("Mul", ["confidence", "zero"], ["zeros"]),
        helper.make_node("Add", ["zeros", "dmean3"], ["depth"]),
        *extra_nodes,
    ]
    return helper.make_graph(nodes, "contract", inputs, outputs, init)


def contract_model(views: int = 3, depth: int = 8, *, meta: dict | None = None, graph: onnx.GraphProto | None = None,
                   extra_opsets=()) -> onnx.ModelProto:
    info = ModelInfo("mvsnet", views, (depth,), 1, "linear", 1)
    model = helper.make_model(graph or contract_graph(views, depth),
                              opset_imports=[helper.make_opsetid("", 17), *extra_opsets])
    model.ir_version = IR_VERSION
    props = {**info.to_metadata(), **(meta or {})}
    helper.set_model_props(model, {k: v for k, v in props.items() if v is not None})
    return model


def save(model: onnx.ModelProto, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(model.SerializeToString())
    return path


def external_tensor(name: str, location: str, count: int = 4) -> TensorProto:
    """A float32 [count] tensor whose data lives in the file ``location`` (offset 0)."""
    t = TensorProto()
    t.name = name
    t.data_type = TensorProto.FLOAT
    t.dims.extend([count])
    t.data_location = TensorProto.EXTERNAL
    for k, v in (("location", location), ("offset", "0"), ("length", str(4 * count))):
        e = t.external_data.add()
        e.key, e.value = k, v
    return t


def external_data_model(location: str, count: int = 4) -> onnx.ModelProto:
    """A contract model whose extra output ``w`` is an initializer stored in ``location``."""
    g = contract_graph(extra_initializers=[external_tensor("w", location, count)],
                       extra_nodes=[helper.make_node("Identity", ["w"], ["w_out"])])
    g.output.append(helper.make_tensor_value_info("w_out", TensorProto.FLOAT, [count]))
    return contract_model(graph=g)


def feeds(views: int = 3, depth: int = 8, size=(32, 32), seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    w, h = size
    return {
        "images": rng.random((1, views, 3, h, w), dtype=np.float32),
        "src_rot": np.tile(np.eye(3, dtype=np.float32), (1, views - 1, 1, 1)),
        "src_trans": np.zeros((1, views - 1, 3), np.float32),
        "depth_values": np.linspace(1, 2, depth, dtype=np.float32)[None],
    }
