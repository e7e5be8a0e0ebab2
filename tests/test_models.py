"""The networks: shapes for every arch, and equality with the public code's outputs."""
import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")
from support import shared_path

from pvamvs.models import ARCHS, ModelConfig, build_model
from pvamvs.models.checkpoint import load_checkpoint
from pvamvs.models.config import DEFAULT_COST_SIGN
from pvamvs.models.warping import relative_projection


def small_inputs(n=3, d=8, h=64, w=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(1, n, 3, h, w, generator=g)
    rot = torch.eye(3).expand(1, n - 1, 3, 3).clone()
    trans = torch.zeros(1, n - 1, 3)
    trans[..., 0] = 0.5
    depths = torch.linspace(1.0, 2.0, d)[None]
    return images, rot, trans, depths


@pytest.mark.parametrize("arch", ARCHS)
def test_every_arch_runs_and_outputs_quarter_resolution(arch):
    torch.manual_seed(0)
    net = build_model(ModelConfig(arch=arch, views=3, depths=(8,), cost_sign=DEFAULT_COST_SIGN[arch])).eval()
    with torch.no_grad():
        out = net(*small_inputs())
    assert out["depth"].shape == (1, 16, 16)
    assert out["confidence"].shape == (1, 16, 16)
    assert torch.allclose(out["prob"].sum(1), torch.ones(1, 16, 16), atol=1e-5)
    d = out["depth"]
    assert torch.all((d >= 1.0 - 1e-5) & (d <= 2.0 + 1e-5))
    c = out["confidence"]
    assert torch.all((c >= 0) & (c <= 1 + 1e-6))


def test_gates_have_the_documented_output_shapes():
    from pvamvs.models.aggregation import PixelGate, ReleasedVoxelGate, VoxelGate

    s = torch.rand(2, 32, 8, 5, 6)
    assert PixelGate()(s).shape == (2, 1, 1, 5, 6)
    v = VoxelGate()(s)
    assert v.shape == (2, 1, 8, 5, 6) and torch.all((v > 0) & (v < 1))
    r = ReleasedVoxelGate().eval()(s)
    assert r.shape == (2, 1, 8, 5, 6) and torch.all(r >= 0)  # ReLU, no sigmoid


def test_released_vamvsnet_matches_reference_outputs():
    ckpt = shared_path("golden", "vamvsnet_official", "model_000000.ckpt")
    ref = np.load(shared_path("golden", "vamvsnet_official", "reference_io.npz"))
    inter = np.load(shared_path("golden", "vamvsnet_official", "reference_intermediates.npz"))
    net, cfg, _ = load_checkpoint(ckpt)
    assert cfg.arch == "vamvsnet" and cfg.cost_sign == -1 and cfg.gate_norm == "bn"
    assert sum(p.numel() for p in net.parameters()) + sum(
        b.numel() for n, b in net.named_buffers() if "num_batches" not in n
    ) == 1075943 + 4  # + the gate's 4 BatchNorm running statistics
    imgs = torch.from_numpy(ref["imgs"])
    P = torch.from_numpy(ref["proj_matrices"])
    rot, trans = relative_projection(P[:, :1], P[:, 1:])
    with torch.no_grad():
        feats = net.features(imgs)
        out = net(imgs, rot, trans, torch.from_numpy(ref["depth_values"]))
    assert np.abs(feats.numpy() - inter["features"]).max() < 1e-4
    rel = np.abs(out["depth"].numpy() - ref["depth"]) / ref["depth"]
    assert np.median(rel) < 1e-5 and rel.max() < 1e-3
    agree = np.mean((out["confidence"].numpy() > 0.5) == (ref["photometric_confidence"] > 0.5))
    assert agree >= 0.999


@pytest.mark.parametrize("arch", ARCHS)
def test_inference_aggregation_in_place_equals_the_autograd_one(arch):
    """Without autograd the aggregations update their volumes in place (as the
    public code does in eval); the values are the same bit for bit."""
    torch.manual_seed(0)
    net = build_model(ModelConfig(arch=arch, views=3, depths=(8,), cost_sign=DEFAULT_COST_SIGN[arch])).eval()
    args = small_inputs()
    with torch.no_grad():
        fast = net(*args)["prob"]
    slow = net(*args)["prob"].detach()  # autograd on: the out-of-place path
    assert torch.equal(fast, slow)
