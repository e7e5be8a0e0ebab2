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


def test_plane_steps_are_the_disparity_steps_of_a_stereo_pair():
    import numpy as np

    from pvamvs.core.camera import Camera
    from pvamvs.runtime.plane_spacing import plane_steps

    f, b = 400.0, 0.2
    K = [[f, 0, 160], [0, f, 120], [0, 0, 1]]
    ref = Camera(K, np.eye(4), size=(320, 240))
    moved = np.eye(4)
    moved[0, 3] = -b  # the source sits b to the right of the reference
    behind = np.eye(4)
    behind[2, 3] = -10.0  # every plane lies behind this one
    inv = np.linspace(1 / 2.0, 1 / 6.0, 17)  # planes evenly spaced in inverse depth
    steps = plane_steps(ref, [Camera(K, moved, size=(320, 240)), Camera(K, behind, size=(320, 240))], 1 / inv)
    # Disparity f b / z at full resolution, a quarter of it at the network's scale.
    assert steps.shape == (16 * 25,)
    assert np.allclose(steps, f * b * (inv[0] - inv[1]) / 4)
