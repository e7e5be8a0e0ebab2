"""The inference ("planes") formulation that pva-export traces: same function as
the training formulation, piece by piece and whole, and the format-2 feature
cache. Correctness only; speed is measured by bench/, never asserted here."""
import collections

import numpy as np
import onnx
import onnxruntime as ort
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")
import torch.nn as nn
import torch.nn.functional as F

from pvamvs.core.onnx_contract import CACHED_FEATURES, FEATURE_GIVEN, FEATURES, INPUTS, OUTPUTS, ModelInfo
from pvamvs.export.onnx_export import example_inputs, export_onnx
from pvamvs.models import ARCHS, ModelConfig, build_model
from pvamvs.models.config import DEFAULT_COST_SIGN
from pvamvs.models.layers import (
    ConvBnReLU3D,
    ConvGnReLU3D,
    deconv3d,
    export_formulation,
    plane_block,
    plane_blocks_streamed,
    plane_conv3d,
    plane_deconv3d,
)
from pvamvs.models.warping import sweep_grid, warp_features, warp_planes
from pvamvs.runtime.onnx_model import DepthModel


def depth_major(x):
    return x.permute(0, 2, 1, 3, 4).contiguous()


@pytest.mark.parametrize("stride", [1, 2])
@pytest.mark.parametrize("split", [[16], [4, 4, 8], [2] * 8])
def test_plane_conv3d_equals_conv3d_for_any_chunking(stride, split):
    torch.manual_seed(0)
    x = torch.randn(2, 6, 16, 8, 10)
    w = torch.randn(5, 6, 3, 3, 3)
    b = torch.randn(5)
    ref = depth_major(F.conv3d(x, w, b, stride=stride, padding=1))
    out = torch.cat(plane_conv3d(list(torch.split(depth_major(x), split, 1)), w, stride, b), 1)
    assert out.shape == ref.shape
    assert torch.allclose(out, ref, atol=1e-4, rtol=1e-5)


def test_plane_deconv3d_equals_conv_transpose3d():
    torch.manual_seed(1)
    x = torch.randn(2, 6, 5, 4, 7)
    w = torch.randn(6, 3, 3, 3, 3)
    b = torch.randn(3)
    ref = depth_major(F.conv_transpose3d(x, w, b, stride=2, padding=1, output_padding=1))
    out = plane_deconv3d(depth_major(x), w, b)
    assert out.shape == ref.shape == (2, 10, 3, 8, 14)
    assert torch.allclose(out, ref, atol=1e-4, rtol=1e-5)


@pytest.mark.parametrize("make", [
    lambda: ConvGnReLU3D(6, 16), lambda: ConvBnReLU3D(6, 8), lambda: ConvBnReLU3D(6, 8, stride=2),
    lambda: deconv3d(6, 8, "gn"), lambda: deconv3d(6, 8, "bn"),
])
def test_plane_blocks_equal_the_torch_blocks(make):
    torch.manual_seed(2)
    blk = make()
    for m in blk.modules():
        if isinstance(m, nn.BatchNorm3d):
            m.running_mean.normal_()
            m.running_var.uniform_(0.5, 2)
            m.weight.data.normal_()
            m.bias.data.normal_()
    blk.eval()
    x = torch.randn(2, 6, 16, 8, 10)
    with torch.no_grad():
        ref = depth_major(blk(x))
        out = plane_block(blk, list(torch.split(depth_major(x), 4, 1)), 0.5)
        ref_half = depth_major(blk(0.5 * x))
    assert torch.allclose(out, ref_half, atol=1e-5, rtol=1e-5)
    assert out.shape == ref.shape


@pytest.mark.parametrize("split", [[16], [4, 4, 8], [2] * 8])
def test_streamed_blocks_equal_plane_block(split):
    torch.manual_seed(4)
    blocks = [ConvGnReLU3D(6, 8), ConvGnReLU3D(6, 16, stride=2), ConvBnReLU3D(6, 8), ConvBnReLU3D(6, 8, stride=2)]
    for blk in blocks:
        for m in blk.modules():
            if isinstance(m, nn.BatchNorm3d):
                m.running_mean.normal_()
                m.running_var.uniform_(0.5, 2)
        blk.eval()
    x = depth_major(torch.randn(2, 6, 16, 8, 10))
    with torch.no_grad():
        ref = [plane_block(blk, list(torch.split(x, split, 1)), 0.5) for blk in blocks]
        out = plane_blocks_streamed(blocks, (c for c in torch.split(x, split, 1)), 0.5)
    for r, o in zip(ref, out):
        assert torch.allclose(o, r, atol=1e-5, rtol=1e-5)


def test_sweep_grid_samples_the_same_pixels_as_the_reference_warp():
    torch.manual_seed(3)
    f = torch.randn(1, 4, 12, 20)
    rot = torch.tensor([[[1.0, 0.02, 1.5], [-0.01, 1.0, 0.5], [0.0, 0.001, 1.0]]])
    trans = torch.tensor([[2.0, 0.3, 0.05]])
    depths = torch.linspace(1.0, 5.0, 6)[None]
    ref = warp_features(f, rot, trans, depths)
    out = warp_planes(f, sweep_grid(rot, trans, depths, 12, 20, f)).view(1, 4, 6, 12, 20)
    assert (ref != 0).any() and (ref == 0).any()  # inside and outside the source
    assert torch.allclose(out, ref, atol=1e-4)


@pytest.mark.parametrize("arch", ARCHS)
def test_planes_formulation_equals_training_formulation(arch):
    torch.manual_seed(0)
    net = build_model(ModelConfig(arch=arch, views=3, depths=(24,), cost_sign=DEFAULT_COST_SIGN[arch])).eval()
    feeds = example_inputs(3, 24, 64, 96, seed=2)
    args = [torch.from_numpy(feeds[k]) for k in INPUTS]
    with torch.no_grad():
        ref = net(*args)
        with export_formulation("planes"):
            out = net(*args)
    rel = (out["depth"] - ref["depth"]).abs() / ref["depth"]
    assert rel.median() < 1e-5 and rel.max() < 1e-3
    assert torch.allclose(out["prob"], ref["prob"], atol=1e-4)


@pytest.mark.parametrize("arch", ["mvsnet", "vamvsnet"])
def test_per_plane_warping_equals_chunk_warping(arch):
    """Warping and aggregating plane by plane inside a chunk (the default) is
    the chunk-at-once computation, sample for sample."""
    torch.manual_seed(0)
    net = build_model(ModelConfig(arch=arch, views=3, depths=(16,), cost_sign=DEFAULT_COST_SIGN[arch])).eval()
    feeds = example_inputs(3, 16, 64, 96, seed=4)
    args = [torch.from_numpy(feeds[k]) for k in INPUTS]
    with torch.no_grad():
        assert net.warp_per_plane and net.aggregation.depth_local
        per_plane = net.forward_planes(*args)
        net.warp_per_plane = False
        chunked = net.forward_planes(*args)
    assert torch.equal(per_plane["depth"], chunked["depth"]) and torch.equal(per_plane["prob"], chunked["prob"])


def test_training_mode_keeps_the_training_formulation():
    net = build_model(ModelConfig(arch="mvsnet", views=2, depths=(8,), cost_sign=1))
    with pytest.raises(RuntimeError, match="inference"):
        with export_formulation("planes"):
            net(*(torch.from_numpy(v) for v in example_inputs(2, 8, 64, 64).values()))


@pytest.fixture(scope="module")
def format2(tmp_path_factory):
    torch.manual_seed(0)
    net = build_model(ModelConfig(arch="vamvsnet", views=3, depths=(16,), cost_sign=-1)).eval()
    path = tmp_path_factory.mktemp("f2") / "m.onnx"
    info, checks = export_onnx(net, path, 3, (16,))
    assert info.format == 2 and all(c.ok() for c in checks)
    return net, path


def test_format2_signature_and_defaults(format2):
    _, path = format2
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    optional = {i.name for i in sess.get_overridable_initializers()}
    assert {CACHED_FEATURES, FEATURE_GIVEN} <= optional
    assert [o.name for o in sess.get_outputs()] == [*OUTPUTS, FEATURES]
    meta = sess.get_modelmeta().custom_metadata_map
    assert ModelInfo.from_metadata(meta).format == 2 and meta["pva.graph"] == "planes"
    # the four standard inputs alone: format 1's behaviour
    feeds = example_inputs(3, 16, 64, 96, seed=4)
    depth, conf, feats = sess.run(None, feeds)
    assert depth.shape == (1, 16, 24) and feats.shape == (1, 3, 32, 16, 24)


def _nodes(graph):
    """Every node of a graph and of its subgraphs (Scan and Loop bodies)."""
    for node in graph.node:
        yield node
        for attr in node.attribute:
            if attr.type == onnx.AttributeProto.GRAPH:
                yield from _nodes(attr.g)


def test_planes_graph_warps_each_plane_once_and_copies_none_through_an_if(format2):
    """One GridSample per depth plane of a chunk, in the one Scan over the chunks,
    and each plane aggregated without a depth axis: squeezing that (dynamic) axis
    from the result exports as an If, which onnxruntime runs as a copy of the plane."""
    net, path = format2
    graph = onnx.load(str(path)).graph
    ops = collections.Counter(n.op_type for n in _nodes(graph))
    assert [n.op_type for n in graph.node].count("Scan") == 1
    assert ops["GridSample"] == net.plane_chunk
    assert ops["If"] == 0


def test_graph_size_does_not_grow_with_d_or_n(tmp_path):
    """The chunk stream is one Scan and the feature net one Loop: more depth
    planes add only the regulariser's deeper chunks, more views nothing."""
    sizes = {}
    for views, depth in [(3, 16), (3, 32), (5, 32)]:
        torch.manual_seed(0)
        net = build_model(ModelConfig(arch="vamvsnet", views=views, depths=(depth,), cost_sign=-1)).eval()
        export_onnx(net, tmp_path / f"m{views}_{depth}.onnx", views, (depth,))
        graph = onnx.load(str(tmp_path / f"m{views}_{depth}.onnx")).graph
        sizes[views, depth] = sum(1 for _ in _nodes(graph))
        ops = collections.Counter(n.op_type for n in _nodes(graph))
        assert ops["GridSample"] == net.plane_chunk and ops["Loop"] == 1
    assert sizes[5, 32] == sizes[3, 32]
    assert sizes[3, 32] < 1.2 * sizes[3, 16]


@pytest.mark.parametrize("given", [[True, True, True], [False, True, False], [True, False, False]])
def test_feature_cache_gives_the_uncached_result(format2, given):
    net, path = format2
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feeds = example_inputs(3, 16, 64, 96, seed=5)
    depth, conf, feats = sess.run(None, feeds)
    g = np.array(given)
    cached = dict(feeds, **{CACHED_FEATURES: np.where(g[None, :, None, None, None], feats, 7.0).astype(np.float32), FEATURE_GIVEN: g})
    d2, c2, f2 = sess.run(None, cached)  # all views cached included: a feature-net batch of 0
    assert np.allclose(f2, feats, atol=1e-5)
    assert np.allclose(d2, depth, rtol=1e-5)
    with torch.no_grad():
        ref = net(*(torch.from_numpy(feeds[k]) for k in INPUTS))
    rel = np.abs(d2 - ref["depth"].numpy()) / ref["depth"].numpy()
    assert np.median(rel) < 1e-5 and rel.max() < 1e-3


def test_depth_model_reuses_features_across_references(format2):
    _, path = format2
    rng = np.random.default_rng(0)
    from pvamvs.core.camera import Camera

    K = np.array([[40.0, 0, 48], [0, 40.0, 32], [0, 0, 1]])
    cams = []
    for i in range(4):
        E = np.eye(4)
        E[0, 3] = -0.05 * i
        cams.append(Camera(K, E))
    imgs = [rng.random((64, 96, 3), dtype=np.float32) for _ in range(4)]
    hyp = np.linspace(2.0, 4.0, 16, dtype=np.float32)
    cached = DepthModel(path, provider="cpu")
    plain = DepthModel(path, provider="cpu", feature_cache=0)
    assert cached.caches_features and not plain.caches_features
    for ids in ([0, 1, 2], [1, 0, 2], [2, 1, 3], [3, 2, 1]):
        a = cached.infer([imgs[i] for i in ids], [cams[i] for i in ids], hyp)
        b = plain.infer([imgs[i] for i in ids], [cams[i] for i in ids], hyp)
        assert np.allclose(a.depth, b.depth, rtol=1e-5)
    # 4 images: each computed once, the other 8 uses reused
    assert cached.feature_stats == {"computed": 4, "reused": 8}


def test_format1_files_still_load(tmp_path):
    torch.manual_seed(0)
    net = build_model(ModelConfig(arch="mvsnet", views=2, depths=(8,), cost_sign=1)).eval()
    for kw in ({"formulation": "reference"}, {"feature_cache": False}):
        path = tmp_path / f"{len(kw)}{list(kw)[0]}.onnx"
        info, _ = export_onnx(net, path, 2, (8,), **kw)
        assert info.format == 1
        model = DepthModel(path, provider="cpu")
        assert not model.caches_features
        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        assert [o.name for o in sess.get_outputs()] == list(OUTPUTS)
