"""Acceptance of the core issue: exported models reproduce the public code's depth maps.

Skips when ../shared (the golden outputs of PVA-MVSNet and MVSNet_pytorch) is absent.
"""
import numpy as np
from support import run_cmd, shared_path

from pvamvs.core.pfm import read_pfm

FLAGS = ["--levels", "1", "--depth-sampling", "linear", "--interval-scale", "1", "--min-source-score", "0", "--no-fusion", "--orient", "none"]


def assert_parity(ours_dir, golden_dir, view_ids):
    worst = []
    for v in view_ids:
        d = read_pfm(ours_dir / "depth_est" / f"{v:08d}.pfm")
        g = read_pfm(golden_dir / "depth_est" / f"{v:08d}.pfm")
        c = read_pfm(ours_dir / "confidence" / f"{v:08d}.pfm")
        gc = read_pfm(golden_dir / "confidence" / f"{v:08d}.pfm")
        assert d.shape == g.shape, v
        rel = np.abs(d - g) / np.abs(g)
        agree = np.mean((c > 0.5) == (gc > 0.5))
        worst.append((v, float(np.median(rel)), float(rel.max()), float(agree)))
        assert np.median(rel) <= 1e-5, worst[-1]
        assert rel.max() <= 1e-3, worst[-1]
        assert agree >= 0.999, worst[-1]
    return worst


def test_released_vamvsnet_scene_parity(tmp_path):
    ckpt = shared_path("golden", "vamvsnet_official", "model_000000.ckpt")
    scene = shared_path("golden", "vamvsnet_scene_temple0")
    onnx_path = tmp_path / "va.onnx"
    run_cmd("pva-export", str(ckpt), "-o", str(onnx_path), "--views", "5", "--depths", "48")
    run_cmd("pva-infer", "--onnx", str(onnx_path), str(scene), "-o", str(tmp_path / "out"), *FLAGS)
    assert_parity(tmp_path / "out", scene / "golden", [0])


def test_mvsnet_dtu_weights_temple_parity_all_views(tmp_path):
    ckpt = shared_path("weights", "mvsnet_dtu_model_000014.ckpt")
    scene = shared_path("data", "mvsnet_format", "temple")
    golden = shared_path("golden", "temple_mvsnet")
    onnx_path = tmp_path / "mvs.onnx"
    run_cmd("pva-export", str(ckpt), "-o", str(onnx_path), "--views", "5", "--depths", "192")
    run_cmd("pva-infer", "--onnx", str(onnx_path), str(scene), "-o", str(tmp_path / "out"), *FLAGS)
    assert_parity(tmp_path / "out", golden, range(16))
