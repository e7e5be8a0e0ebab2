"""training/box_score.py: a fused cloud scored against a box, and where its outliers lie."""
from __future__ import annotations

import numpy as np
from support import training_tool

from pvamvs.core.ply import write_ply

BOX = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]


def _box_score():
    return training_tool("box_score")


def test_outliers_on_a_floor_are_counted_in_the_bottom_face_plane(tmp_path, capsys):
    rng = np.random.default_rng(0)
    inside = rng.uniform(0.0, 1.0, (80, 3))
    floor = np.column_stack([rng.uniform(1.1, 1.5, 15), np.full(15, 0.002), rng.uniform(0.2, 0.8, 15)])  # y = bottom face
    far = np.array([[3.0, 3.0, 3.0], [-2.0, 0.5, 0.5]])
    xyz = np.concatenate([inside, floor, far]).astype(np.float32)
    rgb = np.concatenate([np.full((80, 3), 200), np.full((17, 3), 10)]).astype(np.uint8)
    ply = tmp_path / "cloud.ply"
    write_ply(str(ply), xyz, rgb)
    assert _box_score().main([str(ply), "--bbox", *map(str, BOX), "--outliers"]) == 0
    out = capsys.readouterr().out
    assert "97 points, 82.47% within 5 mm of the box, 82.47% inside" in out
    assert "outliers: 17 points" in out and "median grey 10 against 200" in out
    assert out.splitlines()[-1].endswith(": 15 at y min")  # the floor, and nothing else in a face's plane


def test_a_missing_cloud_is_a_one_line_error(tmp_path, capsys):
    assert _box_score().main([str(tmp_path / "none.ply"), "--bbox", *map(str, BOX)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none.ply" in err[0]
