"""training/plane_spacing.py: the depth planes' spacing in the source images, in feature pixels."""
from __future__ import annotations

import re

import pytest
from support import training_tool

from pvamvs.synthetic import generate_scenes


def _tool():
    return training_tool("plane_spacing")


def _median(tool, capsys, argv) -> float:
    assert tool.main(argv) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    return float(re.search(r": ([0-9.e-]+) px per plane", line).group(1))


def test_spacing_grows_with_the_image_size_and_with_fewer_planes(tmp_path, capsys):
    tool = _tool()
    # One scene drawn twice, at two sizes: same rig and range, focal lengths in proportion.
    for size in ((96, 80), (192, 160)):
        generate_scenes(tmp_path / f"{size[0]}", [3], rigs=("ring",), n_views=4, size=size, depth_num=8, ss=1)
    small = _median(tool, capsys, [str(tmp_path / "96" / "scene_000003")])
    large = _median(tool, capsys, [str(tmp_path / "192" / "scene_000003")])
    coarse = _median(tool, capsys, [str(tmp_path / "192" / "scene_000003"), "--depths", "48"])
    assert large / small == pytest.approx(2.0, rel=0.05)
    assert coarse / large == pytest.approx(4.0, rel=0.1)


def test_a_missing_scene_is_one_line_naming_it(tmp_path, capsys):
    assert _tool().main([str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"plane_spacing.py: error: {tmp_path / 'nothing'}") and "\n" not in err
