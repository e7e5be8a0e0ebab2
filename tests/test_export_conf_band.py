"""training/export_conf_band.py: the same weights, the confidence summed over a wider band."""
from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")
ort = pytest.importorskip("onnxruntime")

from support import training_tool

from pvamvs.export.onnx_export import example_inputs
from pvamvs.models.checkpoint import save_checkpoint
from pvamvs.models.config import ModelConfig
from pvamvs.models.heads import photometric_confidence
from pvamvs.models.network import DepthNet


def _run(path: str, feeds: dict) -> dict:
    depth, conf = ort.InferenceSession(path, providers=["CPUExecutionProvider"]).run(["depth", "confidence"], feeds)
    return {"depth": depth, "confidence": conf}


def test_band_8_file_keeps_the_depth_and_sums_eight_planes(tmp_path):
    tool = training_tool("export_conf_band")
    torch.manual_seed(0)
    net = DepthNet(ModelConfig(arch="mvsnet", views=3, depths=(16,), cost_sign=1)).eval()
    ckpt = str(tmp_path / "m.ckpt")
    save_checkpoint(ckpt, net, 0)
    four, eight = str(tmp_path / "four.onnx"), str(tmp_path / "eight.onnx")
    assert tool.main([ckpt, "--band", "4", "-o", four, "--views", "3", "--depths", "16"]) == 0
    assert tool.main([ckpt, "--band", "8", "-o", eight, "--views", "3", "--depths", "16"]) == 0
    feeds = example_inputs(3, 16, 64, 96, seed=1)
    a, b = _run(four, feeds), _run(eight, feeds)
    np.testing.assert_array_equal(a["depth"], b["depth"])
    meta = ort.InferenceSession(eight, providers=["CPUExecutionProvider"]).get_modelmeta().custom_metadata_map
    assert meta["pva.conf_band"] == "8" and meta["pva.views"] == "3"
    with torch.no_grad():
        prob = net(*(torch.from_numpy(feeds[k]) for k in ("images", "src_rot", "src_trans", "depth_values")))["prob"]
    np.testing.assert_allclose(b["confidence"], photometric_confidence(prob, band=8).numpy(), atol=1e-4)
    assert (b["confidence"] >= a["confidence"] - 1e-5).all() and (b["confidence"] > a["confidence"] + 1e-3).any()
    with pytest.raises(SystemExit) as e:
        tool.main([ckpt, "--band", "5", "-o", str(tmp_path / "odd.onnx")])
    assert e.value.code == 2 and not (tmp_path / "odd.onnx").exists()
    import pvamvs.models.network as network

    assert network.photometric_confidence is photometric_confidence  # the contract's band again
