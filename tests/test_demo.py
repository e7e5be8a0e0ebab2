"""pva-demo: the whole torch-free pipeline on a generated scene, scored against its ground truth."""
import json

import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")
from support import run_cmd

from pvamvs.core.errors import InputError
from pvamvs.models import ModelConfig, build_model
from pvamvs.models.checkpoint import save_checkpoint
from pvamvs.runtime.bundled import bundled_model_path


def test_demo_runs_and_reports_metrics(tmp_path):
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "m.ckpt", build_model(ModelConfig(arch="vamvsnet", views=3, depths=(16,), cost_sign=-1)), epoch=0)
    run_cmd("pva-export", str(tmp_path / "m.ckpt"))
    out = tmp_path / "demo"
    proc = run_cmd("pva-demo", "--onnx", str(tmp_path / "m.onnx"), "-o", str(out), "--views", "4", "--size", "128x96", "--levels", "2", "--mix", "holdout", "--rig", "walk")
    assert "F-score" in proc.stdout and "median relative error" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["tau"] > 0 and summary["depth_maps"]["pixels"] > 0
    assert (summary["mix"], summary["rig"]) == ("holdout", "walk")
    assert json.loads((out / "scene" / "scene.json").read_text())["rig"] == "walk"
    assert (out / "reconstruction" / "fused.ply").exists()
    assert (out / "reconstruction" / "preview" / "00000000.png").exists()
    again = run_cmd("pva-demo", "--onnx", str(tmp_path / "m.onnx"), "-o", str(out), check=False)
    assert again.returncode == 2 and "--overwrite" in again.stderr
    # MMP's thresholds reach the run: replacing every level-0 pixel below 1.0 replaces more
    replaced = json.loads((out / "reconstruction" / "summary.json").read_text())["fusion"]["mmp_replaced_pixels"]
    flags = ["--views", "4", "--size", "128x96", "--levels", "2", "--mix", "holdout", "--rig", "walk", "--no-report", "--overwrite"]
    run_cmd("pva-demo", "--onnx", str(tmp_path / "m.onnx"), "-o", str(out), *flags, "--mmp-low", "1.0", "--mmp-high", "0.0")
    assert json.loads((out / "reconstruction" / "summary.json").read_text())["fusion"]["mmp_replaced_pixels"] > replaced


def test_bundled_demo_meets_its_recorded_numbers(tmp_path):
    try:
        model = bundled_model_path()
    except InputError as e:
        pytest.skip(f"no bundled model: {e}")
    record = json.loads(open(model.replace(".onnx", ".json")).read())
    proc = run_cmd("pva-demo", "-o", str(tmp_path / "demo"))
    summary = json.loads((tmp_path / "demo" / "summary.json").read_text())
    # the bundled model's recorded demo result is reproduced on this machine
    assert summary["cloud"]["fscore"] == pytest.approx(record["demo"]["fscore"], abs=0.02)
    # fused at the threshold calibrated for the model (its metadata), as recorded
    assert summary["fusion_conf"] == record["exported"].get("fusion_conf", 0.9)
    assert "F-score" in proc.stdout
