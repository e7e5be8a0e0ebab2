"""Torch-free readers: PFM, MVSNet cam and pair files, images, hypotheses."""
import cv2
import numpy as np
import pytest

from pvamvs.core.camera import Camera, relative_projection
from pvamvs.core.errors import InputError
from pvamvs.core.hypotheses import depth_hypotheses
from pvamvs.core.images import load_image
from pvamvs.core.mvsnet_files import format_cam, read_cam_file, read_pair_file, read_scored_pair_file, write_pair_file
from pvamvs.core.pfm import read_pfm, write_pfm
from pvamvs.runtime.mvsnet_format import read_mvsnet_scene

CAM = """extrinsic
1 0 0 0.1
0 1 0 0.2
0 0 1 0.3
0 0 0 1

intrinsic
100 0 32
0 110 24
0 0 1

{depth}
"""


def test_pfm_round_trip_and_orientation(tmp_path):
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    write_pfm(tmp_path / "a.pfm", a)
    raw = (tmp_path / "a.pfm").read_bytes()
    assert raw.startswith(b"Pf\n4 3\n-1.000000\n")
    # rows are stored bottom-to-top: the first stored row is the last row
    assert np.frombuffer(raw[-48:-32], "<f4").tolist() == a[2].tolist()
    assert np.array_equal(read_pfm(tmp_path / "a.pfm"), a)


def test_pfm_big_endian_and_errors(tmp_path):
    a = np.random.default_rng(0).random((2, 3)).astype(np.float32)
    (tmp_path / "be.pfm").write_bytes(b"Pf\n3 2\n1.0\n" + np.flipud(a).astype(">f4").tobytes())
    assert np.array_equal(read_pfm(tmp_path / "be.pfm"), a)
    (tmp_path / "t.pfm").write_bytes(b"Pf\n3 2\n-1.0\n" + b"\0" * 10)
    with pytest.raises(InputError, match="truncated PFM"):
        read_pfm(tmp_path / "t.pfm")
    (tmp_path / "h.pfm").write_bytes(b"P6\n3 2\n255\n")
    with pytest.raises(InputError, match="bad PFM header"):
        read_pfm(tmp_path / "h.pfm")


def test_cam_file_depth_line_variants(tmp_path):
    for line, expect in [
        ("0.5 0.01", (0.5, 0.01, None, None)),
        ("0.5 0.01 192", (0.5, 0.01, 192, None)),
        ("0.5 0.01 192 2.42", (0.5, 0.01, 192, 2.42)),
    ]:
        p = tmp_path / "c.txt"
        p.write_text(CAM.format(depth=line))
        c = read_cam_file(p)
        assert (c.depth_min, c.depth_interval, c.depth_num, c.depth_max) == expect
        assert c.K[1, 1] == 110 and c.t.tolist() == [0.1, 0.2, 0.3]


@pytest.mark.parametrize(
    "text,needle",
    [
        (CAM.format(depth="-1 0.01"), "depth_min must be > 0"),
        (CAM.format(depth="0.5 -0.01"), "interval must be > 0"),
        (CAM.format(depth="0.5 x"), "non-numeric value 'x'"),
        (CAM.replace("0 1 0 0.2", "0 0 0 0.2").format(depth=""), "not a rotation"),
        ("extrinsic\n1 0 0 0\n", "too few lines"),
        ("hello\n", "not an MVSNet cam file"),
    ],
)
def test_cam_file_errors(tmp_path, text, needle):
    p = tmp_path / "c.txt"
    p.write_text(text)
    with pytest.raises(InputError, match=needle) as e:
        read_cam_file(p)
    assert e.value.path == str(p)


def test_pair_file(tmp_path):
    p = tmp_path / "pair.txt"
    p.write_text("2\n0\n2 1 0.5 2 0.1\n1\n1 0 0.5\n")
    assert read_pair_file(p) == {0: [1, 2], 1: [0]}
    p.write_text("3\n0\n2 1 0.5 2 0.1\n")
    with pytest.raises(InputError, match="ends early"):
        read_pair_file(p)
    p.write_text("1\n0\n1 1 abc\n")
    with pytest.raises(InputError, match="non-numeric score"):
        read_pair_file(p)


def test_pair_file_scores_read_back_as_written(tmp_path):
    p = tmp_path / "pair.txt"
    pairs = {0: [(2, 0.25), (1, 3.7e-4)], 1: [(0, 12.5)], 2: []}
    write_pair_file(p, pairs)
    assert read_scored_pair_file(p) == pairs
    assert read_pair_file(p) == {0: [2, 1], 1: [0], 2: []}


def test_images_grey_rgba_16bit_are_rgb_unit_range(tmp_path):
    rgb = np.zeros((4, 5, 3), np.uint8)
    rgb[..., 2] = 255  # BGR: red
    cv2.imwrite(str(tmp_path / "c.png"), rgb)
    cv2.imwrite(str(tmp_path / "g.png"), np.full((4, 5), 128, np.uint8))
    cv2.imwrite(str(tmp_path / "a.png"), np.dstack([rgb, np.full((4, 5), 7, np.uint8)]))
    cv2.imwrite(str(tmp_path / "w.png"), np.full((4, 5), 65535, np.uint16))
    assert load_image(tmp_path / "c.png")[0, 0].tolist() == [1.0, 0.0, 0.0]
    assert np.allclose(load_image(tmp_path / "g.png"), 128 / 255)
    assert load_image(tmp_path / "a.png")[0, 0].tolist() == [1.0, 0.0, 0.0]
    assert np.allclose(load_image(tmp_path / "w.png"), 1.0)
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    with pytest.raises(InputError, match="cannot decode image"):
        load_image(tmp_path / "bad.png")


def test_hypotheses_linear_and_inverse():
    cam = Camera(np.eye(3), np.eye(4), depth_min=1.0, depth_interval=0.5, depth_num=4)
    assert depth_hypotheses(cam, 4, "linear").tolist() == [1.0, 1.5, 2.0, 2.5]
    assert np.allclose(depth_hypotheses(cam, 4, "linear", interval_scale=2.0), [1, 2, 3, 4])
    inv = depth_hypotheses(cam, 4, "inverse")  # dmax = 1 + 4 * 0.5 = 3
    assert np.allclose(1 / inv, np.linspace(1.0, 1 / 3, 4, endpoint=False))
    assert np.all(np.diff(inv) > 0) and inv[0] == 1.0 and inv[-1] < 3.0


def test_relative_projection_maps_points_between_views():
    rng = np.random.default_rng(0)
    K = np.array([[50.0, 0, 20], [0, 55, 15], [0, 0, 1]])
    a = 0.2
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    ref = Camera(K, np.eye(4))
    E = np.eye(4)
    E[:3, :3], E[:3, 3] = R, [0.3, -0.1, 0.2]
    src = Camera(K, E)
    rot, trans = relative_projection(ref, src)
    X = rng.normal(size=3) + [0, 0, 5]
    x_ref = K @ X
    d = x_ref[2]
    p = rot @ (x_ref / d) * d + trans
    x_src = K @ (R @ X + E[:3, 3])
    assert np.allclose(p[:2] / p[2], x_src[:2] / x_src[2])


def test_cam_writer_is_read_back(tmp_path):
    cam = Camera(np.array([[10.0, 0, 3], [0, 11, 4], [0, 0, 1]]), np.eye(4))
    (tmp_path / "c.txt").write_text(format_cam(cam, np.array([1.0, 1.5, 2.0])))
    back = read_cam_file(tmp_path / "c.txt")
    assert np.array_equal(back.K, cam.K) and (back.depth_min, back.depth_interval, back.depth_num) == (1.0, 0.5, 3)


def test_scene_missing_cam_is_named(tmp_path):
    (tmp_path / "images").mkdir()
    (tmp_path / "cams").mkdir()
    (tmp_path / "pair.txt").write_text("1\n0\n1 1 1.0\n")
    (tmp_path / "cams" / "00000000_cam.txt").write_text(CAM.format(depth="0.5 0.01"))
    cv2.imwrite(str(tmp_path / "images" / "00000000.png"), np.zeros((8, 8, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "images" / "00000001.png"), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(InputError, match="missing cam file for view 1") as e:
        read_mvsnet_scene(tmp_path)
    assert e.value.path.endswith("00000001_cam.txt")


def test_atomic_outputs_get_ordinary_permissions(tmp_path):
    import os
    import stat

    write_pfm(tmp_path / "a.pfm", np.zeros((2, 2), np.float32))
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(os.stat(tmp_path / "a.pfm").st_mode) == 0o666 & ~umask
