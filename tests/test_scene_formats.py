"""COLMAP (written by pycolmap) and Middlebury scenes read into the same cameras."""
import os

import cv2
import numpy as np
import pytest
from support import shared_path

from pvamvs.core.errors import InputError
from pvamvs.core.mvsnet_files import read_pair_file
from pvamvs.runtime.colmap_format import read_colmap_scene
from pvamvs.runtime.depth_range import range_from_bbox
from pvamvs.runtime.middlebury_format import read_par_file
from pvamvs.runtime.pyramid import base_image
from pvamvs.runtime.scene_loader import detect_format, load_scene

pycolmap = pytest.importorskip("pycolmap", reason="pycolmap is a test dependency (pip install '.[test]')")


def ring_cameras(n=8, w=320, h=240, radius=1.0):
    """Cameras on a ring looking at the origin (world->camera extrinsics)."""
    K = np.array([[300.0, 0, w / 2], [0, 310.0, h / 2], [0, 0, 1]])
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n
        c = np.array([radius * np.cos(a), radius * np.sin(a), 0.3])
        z = -c / np.linalg.norm(c)
        x = np.cross([0, 0, 1.0], z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        E = np.eye(4)
        E[:3, :3], E[:3, 3] = R, -R @ c
        cams.append((K, E))
    return cams


def write_colmap(root, cams, points, model="PINHOLE", params=None, binary=True):
    """A real COLMAP model (pycolmap) + images; each point observed where it projects inside."""
    os.makedirs(root / "images", exist_ok=True)
    sparse = root / "sparse" / "0"
    os.makedirs(sparse, exist_ok=True)
    rec = pycolmap.Reconstruction()
    w, h = 320, 240
    observations: dict[int, list[tuple[int, int]]] = {}
    for cid, (K, E) in enumerate(cams, start=1):
        p = params or [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
        rec.add_camera_with_trivial_rig(pycolmap.Camera(model=model, width=w, height=h, params=p, camera_id=cid))
        pc = points @ E[:3, :3].T + E[:3, 3]
        uv = pc @ K.T
        uv = uv[:, :2] / np.where(uv[:, 2:] == 0, 1, uv[:, 2:])
        inside = (pc[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        name = f"img_{cid:03d}.png"
        img = pycolmap.Image(name=name, keypoints=uv[inside].reshape(-1, 2), camera_id=cid, image_id=cid)
        rec.add_image_with_trivial_frame(img, pycolmap.Rigid3d(pycolmap.Rotation3d(E[:3, :3]), E[:3, 3]))
        cv2.imwrite(str(root / "images" / name), np.full((h, w, 3), 40 * cid % 255, np.uint8))
        for k, idx in enumerate(np.flatnonzero(inside)):
            observations.setdefault(int(idx), []).append((cid, k))
    for idx, elems in sorted(observations.items()):
        track = pycolmap.Track()
        for cid, k in elems:
            track.add_element(cid, k)
        rec.add_point3D(points[idx], track)
    (rec.write_binary if binary else rec.write_text)(str(sparse))
    return root


@pytest.mark.parametrize("binary", [True, False])
def test_colmap_model_gives_the_same_cameras_and_a_sensible_depth_range(tmp_path, binary):
    rng = np.random.default_rng(0)
    cams = ring_cameras()
    points = rng.uniform(-0.2, 0.2, size=(400, 3))
    write_colmap(tmp_path, cams, points, binary=binary)
    assert detect_format(str(tmp_path)) == "colmap"
    scene = load_scene(tmp_path)
    assert len(scene.views) == len(cams)
    for vid, (K, E) in enumerate(cams):
        cam = scene.views[vid].camera
        assert np.allclose(cam.K, K) and np.allclose(cam.extrinsic, E, atol=1e-9)
        z = (points @ E[:3, :3].T + E[:3, 3])[:, 2]
        # the range covers the true depths and is not absurdly wider
        assert cam.depth_min <= z.min() * 1.01 and cam.depth_max >= z.max() * 0.99
        assert cam.depth_min > 0.7 * z.min() and cam.depth_max < 1.3 * z.max()
    # neighbours on the ring are chosen first
    n = len(cams)
    assert set(scene.pairs[0][:2]) == {1, n - 1}
    assert "sparse covisibility" in " ".join(scene.notes)


def test_distorted_colmap_camera_is_undistorted_on_load(tmp_path):
    cams = ring_cameras(n=4)
    K = cams[0][0]
    write_colmap(tmp_path, cams, np.random.default_rng(1).uniform(-0.2, 0.2, (100, 3)), model="OPENCV",
                 params=[K[0, 0], K[1, 1], K[0, 2], K[1, 2], -0.2, 0.05, 0.0, 0.0])
    scene = read_colmap_scene(tmp_path)
    view = scene.views[0]
    assert np.allclose(view.distortion, [-0.2, 0.05, 0, 0])
    # a checkerboard bends under undistortion: the loaded image differs from the file
    board = (np.indices((240, 320)).sum(0) // 16 % 2 * 255).astype(np.uint8)
    cv2.imwrite(view.image_path, np.dstack([board] * 3))
    img, cam = base_image(view)
    assert np.array_equal(cam.K, view.camera.K)
    assert np.mean(np.abs(img[..., 0] - board / 255.0)) > 0.05


def test_fisheye_is_refused_and_truncation_is_reported(tmp_path):
    cams = ring_cameras(n=3)
    write_colmap(tmp_path, cams, np.zeros((0, 3)), model="OPENCV_FISHEYE", params=[300, 300, 160, 120, 0.1, 0, 0, 0])
    with pytest.raises(InputError, match="OPENCV_FISHEYE is not supported; undistort first"):
        read_colmap_scene(tmp_path)
    good = tmp_path / "good"
    write_colmap(good, cams, np.random.default_rng(2).uniform(-0.1, 0.1, (50, 3)))
    images_bin = good / "sparse" / "0" / "images.bin"
    images_bin.write_bytes(images_bin.read_bytes()[:-7])
    with pytest.raises(InputError, match="truncated COLMAP binary") as e:
        read_colmap_scene(good)
    assert e.value.path == str(images_bin)


def write_par(root, cams):
    lines = [str(len(cams))]
    for i, (K, E) in enumerate(cams):
        name = f"view{i:04d}.png"
        cv2.imwrite(str(root / name), np.zeros((240, 320, 3), np.uint8))
        vals = list(K.ravel()) + list(E[:3, :3].ravel()) + list(E[:3, 3])
        lines.append(name + " " + " ".join(f"{v:.17g}" for v in vals))
    (root / "scene_par.txt").write_text("\n".join(lines) + "\n")


def test_middlebury_needs_a_range_and_takes_a_bbox(tmp_path):
    cams = ring_cameras(n=6)
    write_par(tmp_path, cams)
    assert detect_format(str(tmp_path)) == "middlebury"
    with pytest.raises(InputError, match="give --depth-range MIN MAX or --bbox"):
        load_scene(tmp_path)
    bbox = (-0.2, -0.2, -0.2, 0.2, 0.2, 0.2)
    scene = load_scene(tmp_path, bbox=bbox)
    for vid, (K, E) in enumerate(cams):
        assert np.allclose(scene.views[vid].camera.extrinsic, E)
        lo, hi = scene.views[vid].camera.depth_min, scene.views[vid].camera.depth_max
        assert (lo, hi) == range_from_bbox(scene.views[vid].camera, bbox)
    assert set(scene.pairs[0][:2]) == {1, 5}


def test_par_file_errors(tmp_path):
    p = tmp_path / "x_par.txt"
    p.write_text("2\nimg.png 1 2 3\n")
    with pytest.raises(InputError, match="says 2 images but has 1"):
        read_par_file(str(p))
    p.write_text("1\nimg.png " + " ".join(["1"] * 20) + " x\n")
    with pytest.raises(InputError, match="non-numeric"):
        read_par_file(str(p))


def test_temple_middlebury_matches_its_mvsnet_copy():
    root = shared_path("data", "middlebury", "templeSparseRing")
    mvs = shared_path("data", "mvsnet_format", "temple")
    bbox = (-0.073568, 0.021728, -0.012445, 0.028855, 0.181892, 0.062736)
    scene = load_scene(root, bbox=bbox)
    ref = load_scene(mvs)
    pairs = read_pair_file(mvs / "pair.txt")
    for vid in range(16):
        assert np.allclose(scene.views[vid].camera.K, ref.views[vid].camera.K)
        assert np.allclose(scene.views[vid].camera.extrinsic, ref.views[vid].camera.extrinsic, atol=1e-9)
        # the box's depth range contains the cam file's hypotheses span within a few percent
        cam, rc = scene.views[vid].camera, ref.views[vid].camera
        assert cam.depth_min <= rc.depth_min * 1.03 and cam.depth_max >= rc.depth_max * 0.97
        # geometric view selection agrees with the dataset's pair.txt on the best two
        assert set(scene.pairs[vid][:2]) & set(pairs[vid][:2])


def test_temple_cameras_as_a_colmap_model(tmp_path):
    root = shared_path("data", "middlebury", "templeSparseRing")
    bbox = (-0.073568, 0.021728, -0.012445, 0.028855, 0.181892, 0.062736)
    mb = load_scene(root, bbox=bbox)
    cams = [(mb.views[v].camera.K, mb.views[v].camera.extrinsic) for v in sorted(mb.views)]
    pts = np.random.default_rng(0).uniform(bbox[:3], bbox[3:], size=(2000, 3))
    write_colmap(tmp_path, cams, pts, model="PINHOLE")
    # PINHOLE params are (fx, fy, cx, cy): write_colmap takes them from each K
    scene = load_scene(tmp_path)
    assert scene.format == "colmap" and len(scene.views) == 16
    for v in range(16):
        c, m = scene.views[v].camera, mb.views[v].camera
        assert np.allclose(c.K, m.K) and np.allclose(c.extrinsic, m.extrinsic, atol=1e-9)
        # sparse-point range within 15% of the box's range at both ends
        assert abs(c.depth_min / m.depth_min - 1) < 0.15 and abs(c.depth_max / m.depth_max - 1) < 0.15
    assert set(scene.pairs[0][:3]) & set(mb.pairs[0][:3])
