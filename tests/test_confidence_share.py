"""training/confidence_share.py: how sure a model is where its depth is right."""
from __future__ import annotations

import numpy as np
from support import training_tool

from pvamvs.core.pfm import write_pfm


def _tool():
    return training_tool("confidence_share")


def test_shares_are_counted_on_the_maps_grid(tmp_path, capsys):
    out, scene = tmp_path / "out", tmp_path / "scene"
    for d in (out / "confidence", out / "depth_est", scene / "depths"):
        d.mkdir(parents=True)
    gt = np.zeros((16, 16), np.float32)
    gt[::4, ::4] = 2.0  # the maps' grid: image pixels (4x, 4y)
    gt[0, 0] = 0.0  # one map pixel without ground truth (a void)
    gt[1:4, :] = 7.0  # off the grid: never read
    depth = np.full((4, 4), 2.0, np.float32)
    depth[3, :] = 2.1  # 5% off: wrong
    conf = np.full((4, 4), 0.95, np.float32)
    conf[:, 3] = 0.5
    conf[0, 0] = 0.3
    write_pfm(scene / "depths" / "00000000.pfm", gt)
    write_pfm(out / "depth_est" / "00000000.pfm", depth)
    write_pfm(out / "confidence" / "00000000.pfm", conf)
    s = _tool().pair_stats(str(out), str(scene))
    # 15 pixels with ground truth; sure: columns 0-2 less the void = 11; right: rows 0-2 less the void = 11;
    # both: rows 0-2 x columns 0-2 less the void = 8.
    assert s["pixels"] == 15
    assert s["sure"] == 11 / 15 and s["right"] == 11 / 15 and s["sure_and_right"] == 8 / 15
    assert s["void_conf"] == np.float32(0.3)
    assert _tool().main([str(out), str(scene)]) == 0
    assert "15 ground-truth pixels: confidence > 0.9 73%, within 1% 73%, both 53%" in capsys.readouterr().out


def test_a_folder_without_maps_is_one_line_naming_it(tmp_path, capsys):
    assert _tool().main([str(tmp_path), str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"confidence_share.py: error: {tmp_path}: no confidence/ folder (not a pva-infer output)"
