"""An fp16 copy of a verified fp32 graph, for GPUs (``pva-export --precision fp16``).

The contract does not change: graph inputs and outputs stay float32, cast at the
edges. Inside, the nodes that carry image data (the feature net, the cost volume,
the regulariser) run in float16, with their weights stored as float16; these stay
float32, because float16 would lose what they compute:

* the geometry: everything computed from ``src_rot``, ``src_trans``,
  ``depth_values`` and tensor shapes only (the warping grid; float16 would
  misplace samples by ~0.1 pixel at 400 pixels wide),
* ``GridSample`` (its output is cast to float16 for the aggregation),
* the normalisation statistics (reductions, ``Sqrt``, ``Reciprocal``): a sum
  of squares over a 192-plane volume overflows float16's 65504,
* the tail from the softmax over depth on (soft-argmin and confidence).

Nodes with subgraphs are refused: ``export_onnx`` unrolls its loops for fp16.
"""
from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

# run in float32 even where their data comes from the images
KEEP_FP32_OPS = frozenset({
    "GridSample", "ReduceMean", "ReduceSum", "ReduceSumSquare", "ReduceL2", "ReduceLogSumExp", "Sqrt", "Reciprocal", "Pow",
    "InstanceNormalization", "GroupNormalization", "LayerNormalization", "MeanVarianceNormalization",
})
# the softmax over depth: this node and everything after it stays float32
TAIL_OPS = frozenset({"Softmax", "LogSoftmax", "ReduceMax", "Exp"})
# outputs that say a tensor's shape, not its data: the image dependence stops there
SHAPE_OPS = frozenset({"Shape", "Size"})
# inputs that must stay float32 whatever the node's type
FP32_INPUT_SLOTS = {"Resize": (1, 2)}
IMAGE_INPUTS = ("images", "cached_features")


def _float_tensors(model: onnx.ModelProto) -> set[str]:
    inferred = onnx.shape_inference.infer_shapes(model)
    g = inferred.graph
    floats = {v.name for v in [*g.value_info, *g.input, *g.output] if v.type.tensor_type.elem_type == TensorProto.FLOAT}
    floats |= {t.name for t in g.initializer if t.data_type == TensorProto.FLOAT}
    for node in g.node:
        if node.op_type == "Constant":
            for a in node.attribute:
                if a.name == "value" and a.t.data_type == TensorProto.FLOAT:
                    floats.add(node.output[0])
    return floats


def half_nodes(model: onnx.ModelProto, keep_ops: frozenset[str] = KEEP_FP32_OPS) -> list[bool]:
    """For each node of ``model.graph`` (in order): does it run in float16?"""
    floats = _float_tensors(model)
    data = {n for n in IMAGE_INPUTS if n in {i.name for i in model.graph.input}}
    tail: set[str] = set()
    out = []
    for node in model.graph.node:
        if any(a.type in (onnx.AttributeProto.GRAPH, onnx.AttributeProto.GRAPHS) for a in node.attribute):
            raise ValueError(f"node {node.name or node.op_type} has a subgraph (a graph with loops); export fp16 from the checkpoint instead: pva-export CKPT --precision fp16")
        from_images = node.op_type not in SHAPE_OPS and any(i in data for i in node.input)
        if from_images:
            data.update(node.output)
        in_tail = node.op_type in TAIL_OPS or any(i in tail for i in node.input)
        if in_tail:
            tail.update(node.output)
        carries_floats = any(t in floats for t in [*node.input, *node.output] if t)
        out.append(from_images and not in_tail and node.op_type not in keep_ops and carries_floats)
    return out


def to_fp16(model: onnx.ModelProto, keep_ops: frozenset[str] = KEEP_FP32_OPS) -> onnx.ModelProto:
    """A float16 copy of ``model`` (see the module docstring); ``model`` is not changed."""
    src = onnx.ModelProto()
    src.CopyFrom(model)
    _bypass_weight_identities(src.graph)
    floats = _float_tensors(src)
    half = half_nodes(src, keep_ops)
    g = src.graph
    graph_inputs = {i.name for i in g.input}
    inits = {t.name: t for t in g.initializer}
    is16: set[str] = set()
    converted: dict[tuple[str, bool], str] = {}
    nodes: list[onnx.NodeProto] = []
    new_inits: list[onnx.TensorProto] = []

    def as_type(name: str, want16: bool) -> str:
        if (name in is16) == want16:
            return name
        key = (name, want16)
        if key not in converted:
            target = f"{name}__{'fp16' if want16 else 'fp32'}"
            if want16 and name in inits and name not in graph_inputs:  # a weight: stored as float16
                new_inits.append(numpy_helper.from_array(numpy_helper.to_array(inits[name]).astype(np.float16), target))
            else:
                nodes.append(helper.make_node("Cast", [name], [target], to=TensorProto.FLOAT16 if want16 else TensorProto.FLOAT))
            converted[key] = target
        return converted[key]

    for node, h in zip(list(g.node), half):
        fixed = FP32_INPUT_SLOTS.get(node.op_type, ())
        for k, name in enumerate(node.input):
            if name and name in floats:
                node.input[k] = as_type(name, h and k not in fixed)
        if h:
            is16.update(o for o in node.output if o in floats)
            for a in node.attribute:
                if node.op_type == "Cast" and a.name == "to" and a.i == TensorProto.FLOAT:
                    a.i = TensorProto.FLOAT16
                elif node.op_type == "ConstantOfShape" and a.name == "value" and a.t.data_type == TensorProto.FLOAT:
                    a.t.CopyFrom(numpy_helper.from_array(numpy_helper.to_array(a.t).astype(np.float16), a.t.name))
        nodes.append(node)

    # float32 outputs: the last float16 value of each is cast back under the output's name
    for out in g.output:
        if out.name in is16:
            inner = out.name + "__fp16"
            for node in nodes:
                node.input[:] = [inner if i == out.name else i for i in node.input]
                node.output[:] = [inner if o == out.name else o for o in node.output]
            nodes.append(helper.make_node("Cast", [inner], [out.name], to=TensorProto.FLOAT))

    del g.node[:]
    g.node.extend(nodes)
    used = {i for n in g.node for i in n.input} | graph_inputs
    kept = [t for t in g.initializer if t.name in used] + new_inits
    del g.initializer[:]
    g.initializer.extend(kept)
    del g.value_info[:]  # types changed; onnxruntime infers them again
    return src


def _bypass_weight_identities(g: onnx.GraphProto) -> None:
    """Feed nodes the weights torch's exporter routes through an Identity (a weight
    shared by two modules), so that those weights are stored as float16 too."""
    inits = {t.name for t in g.initializer}
    outputs = {o.name for o in g.output}
    alias = {n.output[0]: n.input[0] for n in g.node if n.op_type == "Identity" and n.input[0] in inits and n.output[0] not in outputs}
    if not alias:
        return
    kept = [n for n in g.node if not (n.op_type == "Identity" and n.output[0] in alias)]
    for n in kept:
        n.input[:] = [alias.get(i, i) for i in n.input]
    del g.node[:]
    g.node.extend(kept)


def half_share(model: onnx.ModelProto) -> tuple[int, int]:
    """(float16 Conv/ConvTranspose nodes, all of them) of a converted model: how much of the heavy work is float16."""
    floats16 = {t.name for t in model.graph.initializer if t.data_type == TensorProto.FLOAT16}
    convs = [n for n in model.graph.node if n.op_type in ("Conv", "ConvTranspose")]
    return sum(1 for n in convs if len(n.input) > 1 and n.input[1] in floats16), len(convs)
