"""pva-infer on the real temple photos (Middlebury layout) with the DTU-trained MVSNet weights."""
import json

import numpy as np
import trimesh
from support import run_cmd, shared_path

from pvamvs.evaluation.box import distance_to_box

BBOX = (-0.073568, 0.021728, -0.012445, 0.028855, 0.181892, 0.062736)


def test_middlebury_temple_runs_all_views_and_fuses_inside_the_box(tmp_path):
    scene = shared_path("data", "middlebury", "templeSparseRing")
    ckpt = shared_path("weights", "mvsnet_dtu_model_000014.ckpt")
    onnx_path = tmp_path / "mvs.onnx"
    run_cmd("pva-export", str(ckpt), "-o", str(onnx_path), "--views", "5", "--depths", "192")
    out = tmp_path / "out"
    proc = run_cmd("pva-infer", "--onnx", str(onnx_path), str(scene), "--bbox", *map(str, BBOX), "--levels", "1", "-o", str(out))
    assert "16 views" in proc.stderr and "fused" in proc.stderr
    for v in range(16):
        for sub in ("depth_est", "confidence"):
            assert (out / sub / f"{v:08d}.pfm").exists()
        assert (out / "preview" / f"{v:08d}.png").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["views"]) == 16 and summary["fusion"]["points"] > 5000
    assert (out / "pair.txt").exists()
    cloud = trimesh.load(out / "fused.ply")
    pts = np.asarray(cloud.vertices)
    assert len(pts) == summary["fusion"]["points"]
    inside = np.mean(distance_to_box(pts, BBOX) <= 0.005)
    assert inside >= 0.99, inside
