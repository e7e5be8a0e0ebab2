"""The runtime stack installs and runs without PyTorch.

Builds a fresh virtual environment with ``pip install .`` (no extras), checks
that torch is absent there, and runs pva-infer on a small scene with a model
exported beforehand in this (torch) environment.
"""
import os
import subprocess
import venv

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")
from scene_factory import write_scene
from support import REPO, SHARED, run_cmd

from pvamvs.core.pfm import read_pfm
from pvamvs.models import ModelConfig, build_model
from pvamvs.models.checkpoint import save_checkpoint


@pytest.fixture(scope="module")
def torch_free_env(tmp_path_factory):
    root = tmp_path_factory.mktemp("venv")
    venv.EnvBuilder(with_pip=True, clear=True).create(root)
    bindir = root / ("Scripts" if os.name == "nt" else "bin")
    py = str(bindir / "python")
    proc = subprocess.run(
        [py, "-m", "pip", "install", "-q", "--disable-pip-version-check", str(REPO)],
        capture_output=True, text=True, timeout=1200,
    )
    if proc.returncode != 0:
        pytest.fail(f"pip install . failed in a fresh venv:\n{proc.stderr[-2000:]}")
    return py, bindir


def test_runtime_installs_without_torch(torch_free_env):
    py, bindir = torch_free_env
    proc = subprocess.run([py, "-c", "import torch"], capture_output=True, text=True)
    assert proc.returncode != 0 and "No module named 'torch'" in proc.stderr
    mods = "pvamvs.cli.infer, pvamvs.pipeline.infer, pvamvs.runtime.scene_loader, pvamvs.cli.fuse, pvamvs.evaluation.cli"
    check = f"import sys, {mods}; assert 'torch' not in sys.modules; print('ok')"
    proc = subprocess.run([py, "-c", check], capture_output=True, text=True)
    assert proc.stdout.strip() == "ok", proc.stderr[-2000:]
    help_ = subprocess.run([str(bindir / "pva-infer"), "--help"], capture_output=True, text=True)
    assert help_.returncode == 0 and "--onnx" in help_.stdout


def test_torch_free_inference_equals_this_environment(torch_free_env, tmp_path):
    _, bindir = torch_free_env
    torch.manual_seed(0)
    net = build_model(ModelConfig(arch="vamvsnet", views=3, depths=(16,), cost_sign=-1))
    ck = tmp_path / "m.ckpt"
    save_checkpoint(ck, net, epoch=0)
    run_cmd("pva-export", str(ck))
    scene = write_scene(tmp_path / "scene")
    run_cmd(str(bindir / "pva-infer"), "--onnx", str(tmp_path / "m.onnx"), str(scene), "-o", str(tmp_path / "a"), "--no-fusion")
    run_cmd("pva-infer", "--onnx", str(tmp_path / "m.onnx"), str(scene), "-o", str(tmp_path / "b"), "--no-fusion")
    for v in range(4):
        a = read_pfm(tmp_path / "a" / "depth_est" / f"{v:08d}.pfm")
        b = read_pfm(tmp_path / "b" / "depth_est" / f"{v:08d}.pfm")
        assert np.allclose(a, b, rtol=1e-5), v


def test_torch_free_golden_scene(torch_free_env, tmp_path):
    _, bindir = torch_free_env
    ckpt = SHARED / "golden" / "vamvsnet_official" / "model_000000.ckpt"
    scene = SHARED / "golden" / "vamvsnet_scene_temple0"
    if not ckpt.exists() or not scene.exists():
        pytest.skip(f"needs {ckpt} and {scene} (shared data, absent on a fresh clone)")
    run_cmd("pva-export", str(ckpt), "-o", str(tmp_path / "va.onnx"), "--views", "5", "--depths", "48")
    run_cmd(str(bindir / "pva-infer"), "--onnx", str(tmp_path / "va.onnx"), str(scene), "-o", str(tmp_path / "out"),
            "--levels", "1", "--depth-sampling", "linear", "--interval-scale", "1", "--no-fusion", "--orient", "none")
    d = read_pfm(tmp_path / "out" / "depth_est" / "00000000.pfm")
    g = read_pfm(scene / "golden" / "depth_est" / "00000000.pfm")
    rel = np.abs(d - g) / g
    assert np.median(rel) <= 1e-5 and rel.max() <= 1e-3
