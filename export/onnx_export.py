"""Export a :class:`DepthNet` to one self-describing ONNX file and verify it.

N is fixed; D is fixed when every pyramid level uses the same count, else a
named dimension the runtime checks against ``pva.depths``; B, H, W are dynamic.
Standard opset-17 ops only (GridSample needs >= 16), weights inside the file.
"""
from __future__ import annotations

import contextlib
import io
import os
from dataclasses import dataclass

import numpy as np
import onnx
import torch

from pvamvs.core.atomic import atomic_path
from pvamvs.core.onnx_contract import (
    CACHED_FEATURES,
    FEATURE_CACHE_FORMAT,
    FEATURE_GIVEN,
    FEATURES,
    INPUTS,
    OUTPUTS,
    SIZE_MULTIPLE,
    ModelInfo,
    check_fusion_conf,
)
from pvamvs.export.loop_graph import insert_loops
from pvamvs.models.layers import FORMULATIONS, export_formulation
from pvamvs.models.network import DepthNet
from pvamvs.models.traced_loops import PLACEHOLDER_DOMAIN

OPSET = 17
PRECISIONS = ("fp32", "fp16")
# fp16 against torch's fp32: a sanity bound (a broken conversion is off by far
# more), not the change itself, which docs/gpu.md measures on trained weights.
# fp16 moves E[plane] by more than the 1e-3 that Verification's confidence
# comparison allows, so the confidence's window moves at some pixels: only its
# > 0.5 mask is compared (conf_tol 1).
FP16_TOLERANCE = {"median_tol": 2e-3, "max_tol": 0.1, "conf_tol": 1.0, "agree_tol": 0.98}


class _Graph(torch.nn.Module):
    """The exported signature: tensors in, (depth, confidence) out."""

    def __init__(self, net: DepthNet):
        super().__init__()
        self.net = net

    def forward(self, images, src_rot, src_trans, depth_values):
        out = self.net(images, src_rot, src_trans, depth_values)
        return out["depth"], out["confidence"]


class _CachedGraph(torch.nn.Module):
    """The format-2 signature: the four inputs plus the feature cache, and the features out."""

    def __init__(self, net: DepthNet):
        super().__init__()
        self.net = net

    def forward(self, images, src_rot, src_trans, depth_values, cached_features, feature_given):
        out = self.net.forward_cached(images, src_rot, src_trans, depth_values, cached_features, feature_given)
        return out["depth"], out["confidence"], out["features"]


def _trace(module: torch.nn.Module, args: tuple, input_names: list[str], output_names: list[str], dynamic: dict, loops: list | None = None) -> onnx.ModelProto:
    """``loops``: the list the net records its traced loops in (see
    :mod:`pvamvs.models.traced_loops`), or None when the net unrolls them."""
    buf = io.BytesIO()
    # The wrapper must be in eval mode too: the exporter restores the
    # wrapper's mode afterwards, recursively, which would put BatchNorm
    # layers of ``net`` back into training mode.
    torch.onnx.export(
        module.eval(),
        args,
        buf,
        input_names=input_names,
        output_names=output_names,
        dynamic_axes={k: v for k, v in dynamic.items() if k in input_names + output_names},
        opset_version=OPSET,
        dynamo=False,
        do_constant_folding=True,
        custom_opsets={PLACEHOLDER_DOMAIN: 1},
    )
    model = onnx.load_from_string(buf.getvalue())
    if loops is not None and loops:
        model = insert_loops(model, loops, module, OPSET)
    return model


def with_torch_reshape(model: onnx.ModelProto) -> onnx.ModelProto:
    """Give every Reshape torch's meaning of a 0 in the shape (a 0-sized
    dimension, ``allowzero=1``) rather than ONNX's default (copy the input's):
    the format-2 graph reshapes a batch of M views, and M can be 0."""
    from onnx import helper

    for node in model.graph.node:
        if node.op_type == "Reshape":
            kept = [a for a in node.attribute if a.name != "allowzero"]
            del node.attribute[:]
            node.attribute.extend(kept + [helper.make_attribute("allowzero", 1)])
    return model


def with_input_defaults(model: onnx.ModelProto, defaults: dict[str, np.ndarray]) -> onnx.ModelProto:
    """Give graph inputs default values (initializers of the same name), which
    makes them optional: a caller that does not feed them gets the default."""
    from onnx import numpy_helper

    names = {i.name for i in model.graph.input}
    for name, value in defaults.items():
        if name not in names:
            raise RuntimeError(f"the traced graph has no input {name}")
        model.graph.initializer.append(numpy_helper.from_array(value, name))
    return model


def example_inputs(views: int, depth: int, height: int, width: int, seed: int = 0) -> dict[str, np.ndarray]:
    """A random but geometrically valid input: sources on a small arc around the
    reference, hypotheses spanning the scene in front of it."""
    if height % SIZE_MULTIPLE or width % SIZE_MULTIPLE:
        raise ValueError(f"H and W must be multiples of {SIZE_MULTIPLE}, got {height}x{width}")
    rng = np.random.default_rng(seed)
    images = rng.random((1, views, 3, height, width), dtype=np.float32)
    f = 0.8 * width / 4
    K = np.array([[f, 0, width / 8], [0, f, height / 8], [0, 0, 1]])
    rots, trans = [], []
    for i in range(1, views):
        a = np.deg2rad(4.0 * i) * (-1) ** i
        R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        t = np.array([-0.1 * np.sin(a) * 5, 0.01 * i, 0.0])
        P_ref = np.eye(4)
        P_ref[:3, :3] = K
        P_src = np.eye(4)
        P_src[:3, :4] = K @ np.hstack([R, t[:, None]])
        rel = P_src @ np.linalg.inv(P_ref)
        rots.append(rel[:3, :3])
        trans.append(rel[:3, 3])
    depth_values = np.linspace(2.0, 4.0, depth, dtype=np.float32)[None]
    return {
        "images": images,
        "src_rot": np.asarray(rots, dtype=np.float32)[None],
        "src_trans": np.asarray(trans, dtype=np.float32)[None],
        "depth_values": depth_values,
    }


@contextlib.contextmanager
def _restore(obj, attr: str, value):
    try:
        yield
    finally:
        setattr(obj, attr, value)


@dataclass
class Verification:
    """torch vs onnxruntime on one input.

    The confidence is a sum over the 4 planes at trunc(E[plane]); a 1e-7 change
    of E[plane] next to an integer moves the whole window, so its value is only
    compared where E[plane] is at least 1e-3 from an integer (``confidence_max_abs``),
    and the > 0.5 mask where the value is at least 1e-3 from 0.5.
    """

    height: int
    width: int
    depth: int
    depth_median_rel: float
    depth_max_rel: float
    confidence_max_abs: float
    confidence_mask_agreement: float

    def ok(self, median_tol: float = 1e-5, max_tol: float = 1e-3, conf_tol: float = 1e-3, agree_tol: float = 0.999) -> bool:
        return (
            self.depth_median_rel <= median_tol
            and self.depth_max_rel <= max_tol
            and self.confidence_max_abs <= conf_tol
            and self.confidence_mask_agreement >= agree_tol
        )


def compare_outputs(torch_out, ort_out, depth_values: np.ndarray) -> Verification:
    """Compare (depth, confidence) pairs for linearly spaced ``depth_values`` [D]."""
    d_t, c_t = (np.asarray(a, dtype=np.float64) for a in torch_out)
    d_o, c_o = (np.asarray(a, dtype=np.float64) for a in ort_out)
    rel = np.abs(d_o - d_t) / np.maximum(np.abs(d_t), 1e-12)
    dv = np.asarray(depth_values, dtype=np.float64).ravel()
    plane = (d_t - dv[0]) / (dv[1] - dv[0])
    stable = np.abs(plane - np.round(plane)) > 1e-3
    conf_err = float(np.abs(c_o - c_t)[stable].max()) if stable.any() else 0.0
    clear = np.abs(c_t - 0.5) > 1e-3
    agree = float(np.mean((c_o > 0.5)[clear] == (c_t > 0.5)[clear])) if clear.any() else 1.0
    h, w = d_t.shape[-2:]
    return Verification(h * 4, w * 4, len(dv), float(np.median(rel)), float(rel.max()), conf_err, agree)


def verify_against_torch(net: DepthNet, onnx_bytes: bytes, views: int, depth: int, height: int, width: int) -> Verification:
    import onnxruntime as ort

    feeds = example_inputs(views, depth, height, width, seed=1)
    opts = ort.SessionOptions()
    opts.log_severity_level = 3  # not the notice that the feature-cache inputs have defaults
    sess = ort.InferenceSession(onnx_bytes, opts, providers=["CPUExecutionProvider"])
    ort_out = sess.run(list(OUTPUTS), feeds)
    with torch.no_grad():
        out = net(*(torch.from_numpy(feeds[k]) for k in INPUTS))
    return compare_outputs((out["depth"].numpy(), out["confidence"].numpy()), ort_out, feeds["depth_values"][0])


def export_onnx(
    net: DepthNet,
    out_path: str | os.PathLike,
    views: int,
    depths: tuple[int, ...],
    source_sha256: str = "",
    verify_size: tuple[int, int] = (96, 128),
    formulation: str = "planes",
    feature_cache: bool = True,
    fusion_conf: float | None = None,
    loops: bool = True,
    precision: str = "fp32",
) -> tuple[ModelInfo, list[Verification]]:
    """Trace, annotate, check, verify against torch on every distinct D, write atomically.

    ``formulation``: "planes" (default; the inference formulation of
    :meth:`DepthNet.forward_planes`: chunked cost volume, 2D-conv 3D layers,
    fast warping) or "reference" (the training graph as is). Either way the
    file is verified against torch's training formulation. ``feature_cache``
    (planes only): format 2, with the optional feature-cache inputs and the
    ``features`` output; without it the file has format 1's exact signature.
    ``fusion_conf``: the model's calibrated photometric threshold, recorded as
    ``pva.fusion_conf`` (see :mod:`pvamvs.core.onnx_contract`).
    ``loops`` (planes only): the cost volume's depth chunks as one ONNX Scan and
    the feature net over the views as one Loop, so that the graph's size does not
    grow with D or N; False (and fp16) unrolls them (the same values, a graph ~10x larger).
    ``precision`` "fp16": the verified fp32 graph converted by
    :func:`pvamvs.export.fp16.to_fp16` (``pva.precision`` = fp16), verified
    again against torch within :data:`FP16_TOLERANCE`; the checks returned are
    the fp16 file's.
    Raises RuntimeError when onnxruntime and torch disagree beyond tolerance.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision {precision!r} (choose from {', '.join(PRECISIONS)})")
    if formulation not in FORMULATIONS:
        raise ValueError(f"unknown formulation {formulation!r} (choose from {', '.join(FORMULATIONS)})")
    if views < 2:
        raise ValueError(f"views must be >= 2, got {views}")
    for d in depths:
        if d <= 0 or d % 8:
            raise ValueError(f"depth plane counts must be positive multiples of 8, got {d}")
    if fusion_conf is not None:
        check_fusion_conf(fusion_conf)
    net = net.eval()
    cfg = net.config
    info = ModelInfo(cfg.arch, views, tuple(depths), cfg.cost_sign, cfg.depth_sampling, 1, source_sha256, fusion_conf)

    # small: the tracer runs the network eagerly (at 128x160 that was most of an
    # export); a size baked into the graph then fails the verification at verify_size
    trace_h, trace_w = 64, 96
    feeds = example_inputs(views, depths[0], trace_h, trace_w)
    dynamic = {
        "images": {0: "B", 3: "H", 4: "W"},
        "src_rot": {0: "B"},
        "src_trans": {0: "B"},
        "depth_values": {0: "B"},
        "depth": {0: "B", 1: "H/4", 2: "W/4"},
        "confidence": {0: "B", 1: "H/4", 2: "W/4"},
    }
    if len(set(depths)) > 1:
        dynamic["depth_values"][1] = "D"
    net.static_depth = depths[0] if len(set(depths)) == 1 else None
    # the fp16 converter rewrites one graph, not loop bodies: an fp16 file unrolls them
    net.traced_loops = [] if loops and formulation == "planes" and precision == "fp32" else None
    with torch.no_grad(), _restore(net, "static_depth", None), _restore(net, "traced_loops", None), export_formulation(formulation):
        args = tuple(torch.from_numpy(feeds[k]) for k in INPUTS)
        if formulation == "reference" or not feature_cache:
            model = _trace(_Graph(net), args, list(INPUTS), list(OUTPUTS), dynamic, net.traced_loops)
        else:
            feats = net.features(args[0])
            # Trace with some views cached and some not, so both paths carry data.
            given = torch.zeros(views, dtype=torch.bool)
            given[1::2] = True
            names_in = list(INPUTS) + [CACHED_FEATURES, FEATURE_GIVEN]
            dynamic[CACHED_FEATURES] = {0: "B", 3: "H/4", 4: "W/4"}
            dynamic[FEATURES] = {0: "B", 3: "H/4", 4: "W/4"}
            model = _trace(_CachedGraph(net), args + (feats, given), names_in, list(OUTPUTS) + [FEATURES], dynamic, net.traced_loops)
            model = with_torch_reshape(model)
            model = with_input_defaults(model, {
                CACHED_FEATURES: np.zeros((1, views, feats.shape[2], 1, 1), np.float32),
                FEATURE_GIVEN: np.zeros(views, bool),
            })
            info = ModelInfo(cfg.arch, views, tuple(depths), cfg.cost_sign, cfg.depth_sampling, FEATURE_CACHE_FORMAT, source_sha256, fusion_conf)
    model.doc_string = (
        f"pvamvsnet {cfg.arch}: N={views} views, D={','.join(map(str, depths))} per level; "
        "inputs images/src_rot/src_trans/depth_values, outputs depth/confidence (see README)"
    )
    for key, value in {**info.to_metadata(), "pva.graph": formulation}.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model, full_check=True)
    data = model.SerializeToString()

    checks = _verified(net, data, views, depths, verify_size, {})
    if precision == "fp16":
        from pvamvs.export.fp16 import to_fp16

        model = with_precision(to_fp16(model), "fp16")
        onnx.checker.check_model(model, full_check=True)
        data = model.SerializeToString()
        checks = _verified(net, data, views, depths, verify_size, FP16_TOLERANCE, "fp16 ")
    with atomic_path(out_path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
    return info, checks


def _verified(net: DepthNet, data: bytes, views: int, depths: tuple[int, ...], verify_size: tuple[int, int], tolerance: dict, what: str = "") -> list[Verification]:
    checks = [verify_against_torch(net, data, views, d, *verify_size) for d in sorted(set(depths))]
    bad = [c for c in checks if not c.ok(**tolerance)]
    if bad:
        c = bad[0]
        raise RuntimeError(
            f"{what}onnxruntime disagrees with torch at {c.height}x{c.width}, D={c.depth}: depth median rel "
            f"{c.depth_median_rel:.2e}, max rel {c.depth_max_rel:.2e}, confidence max abs "
            f"{c.confidence_max_abs:.2e}, mask agreement {c.confidence_mask_agreement:.4f}"
        )
    return checks


def with_precision(model: onnx.ModelProto, precision: str) -> onnx.ModelProto:
    """Record ``pva.precision`` (read by the runtime's describe() and graph choice)."""
    kept = [(p.key, p.value) for p in model.metadata_props if p.key != "pva.precision"]
    del model.metadata_props[:]
    for key, value in kept + [("pva.precision", precision)]:
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    return model


def convert_onnx_to_fp16(src_path: str | os.PathLike, out_path: str | os.PathLike, verify_size: tuple[int, int] = (96, 128)) -> list[Verification]:
    """An fp16 copy of an exported fp32 model file (no checkpoint needed: the
    fp32 file is the reference), compared with it by onnxruntime on CPU at
    every D of ``pva.depths``; RuntimeError beyond :data:`FP16_TOLERANCE`."""
    import onnxruntime as ort

    from pvamvs.export.fp16 import to_fp16

    model = onnx.load(os.fspath(src_path))
    meta = {p.key: p.value for p in model.metadata_props}
    info = ModelInfo.from_metadata(meta)
    if meta.get("pva.precision", "fp32") != "fp32":
        raise ValueError(f"{src_path} is already {meta['pva.precision']}")
    half = with_precision(to_fp16(model), "fp16")
    onnx.checker.check_model(half, full_check=True)
    data = half.SerializeToString()
    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    full = ort.InferenceSession(model.SerializeToString(), opts, providers=["CPUExecutionProvider"])
    low = ort.InferenceSession(data, opts, providers=["CPUExecutionProvider"])
    checks = []
    for d in sorted(set(info.depths)):
        feeds = example_inputs(info.views, d, *verify_size, seed=1)
        c = compare_outputs(full.run(list(OUTPUTS), feeds), low.run(list(OUTPUTS), feeds), feeds["depth_values"][0])
        if not c.ok(**FP16_TOLERANCE):
            raise RuntimeError(f"the fp16 graph disagrees with the fp32 file at D={d}: depth median rel {c.depth_median_rel:.2e}, max rel {c.depth_max_rel:.2e}, confidence max abs {c.confidence_max_abs:.2e}, mask agreement {c.confidence_mask_agreement:.4f}")
        checks.append(c)
    with atomic_path(out_path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
    return checks
