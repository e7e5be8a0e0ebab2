"""Acceptance: pva-fuse on the temple depth maps reproduces MVSNet_pytorch's fused cloud
(golden/temple_mvsnet/fused_reference.ply, 18,744 points) and its masks."""
from __future__ import annotations

import json

import cv2
import numpy as np
from support import shared_path

from pvamvs.cli.fuse import main
from pvamvs.core.ply import read_ply


def test_temple_reproduces_the_reference_cloud(tmp_path, capsys):
    scene = shared_path("data", "mvsnet_format", "temple")
    golden = shared_path("golden", "temple_mvsnet")
    out, masks, stats = tmp_path / "X.ply", tmp_path / "mask", tmp_path / "stats.json"
    args = [str(scene), str(golden), "-o", str(out), "--conf", "0.8", "--min-views", "3", "--reproj", "1", "--rel-depth", "0.01"]
    assert main(args + ["--save-masks", str(masks), "--stats", str(stats)]) == 0
    ours, _ = read_ply(out)
    ref, _ = read_ply(golden / "fused_reference.ply")
    # Same points in the same order, to the last bit (the criterion is 1% in count
    # and 1e-6 relative per point).
    assert abs(len(ours) - 18744) <= 187 and len(ref) == 18744
    assert len(ours) == len(ref)
    rel = np.linalg.norm(ours.astype(np.float64) - ref, axis=1) / np.linalg.norm(ref, axis=1)
    assert rel.max() <= 1e-6
    assert np.array_equal(ours, ref)
    # Per-view masks and fractions are the reference's (geo over every pixel here).
    info = json.loads((golden / "fused_reference_info.json").read_text())
    mine = {v["view"]: v for v in json.loads(stats.read_text())["views"]}
    for view in info["views"]:
        v = view["ref"]
        assert mine[v]["sources"] == view["src"]
        for key in ("photo", "geo", "final"):
            assert abs(mine[v][key] - view[key]) < 1e-12, (v, key)
            theirs = cv2.imread(str(golden / "mask" / f"{v:08d}_{key}.png"), cv2.IMREAD_GRAYSCALE) > 127
            assert np.array_equal(cv2.imread(str(masks / f"{v:08d}_{key}.png"), cv2.IMREAD_GRAYSCALE) > 127, theirs)
        assert mine[v]["points"] == view["points"]
    # Without --save-masks only photometric pixels are checked: same cloud.
    assert main(args + ["-q"]) == 0
    assert np.array_equal(read_ply(out)[0], ref)
