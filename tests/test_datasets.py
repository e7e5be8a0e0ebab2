"""Dataset readers: the synthetic/MVSNet, DTU training and BlendedMVS layouts give the same samples."""
from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest

from pvamvs.core.errors import InputError
from pvamvs.core.hypotheses import depth_hypotheses

pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")

from pvamvs.models.datasets import Augment, BlendedMVSDataset, DTUDataset, SyntheticDataset
from pvamvs.synthetic import generate_dtu_layout, generate_scene

SIZE = (96, 64)  # rendered; samples are cropped to 64x32 or 96x64


@pytest.fixture(scope="module")
def scene_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("synthetic")
    scene = generate_scene(root / "scene_a", seed=3, n_views=3, size=SIZE, depth_num=16, ss=1)
    (root / "train.txt").write_text("scene_a\n")
    return root, scene


def _backproject(proj: np.ndarray, x, y, d) -> np.ndarray:
    pix = np.stack([x * d, y * d, d, np.ones_like(d)])
    return (np.linalg.inv(proj.astype(np.float64)) @ pix)[:3].T


def test_synthetic_sample_shapes_and_hypotheses(scene_root):
    root, scene = scene_root
    ds = SyntheticDataset(root, n_views=3, depth_num=16, depth_sampling="linear")
    assert len(ds) == 3
    s = ds[0]
    assert s["imgs"].shape == (3, 3, 64, 96) and s["imgs"].dtype == np.float32
    assert s["proj"].shape == (3, 4, 4) and s["depth"].shape == (16, 24) and s["mask"].shape == (16, 24)
    np.testing.assert_allclose(s["depth_values"], depth_hypotheses(scene.cameras[0], 16, "linear"), rtol=1e-6)
    np.testing.assert_array_equal(s["depth"], scene.depths[0][::4, ::4])
    assert s["mask"].all()  # every pixel has depth inside the hypotheses' span
    ds_inv = SyntheticDataset(root, n_views=2, depth_num=8, depth_sampling="inverse")
    dv = ds_inv[1]["depth_values"]
    assert dv.shape == (8,) and np.all(np.diff(dv) > 0)
    np.testing.assert_allclose(1 / dv, np.linspace(1 / scene.cameras[1].depth_min, 1 / scene.cameras[1].depth_max, 8, endpoint=False), rtol=1e-5)


def test_random_crops_keep_depth_and_cameras_consistent(scene_root):
    """A cropped sample's (pixel, depth) back-projects to the same world point as the full image's."""
    root, scene = scene_root
    ds = SyntheticDataset(root, n_views=3, depth_num=16, size=(64, 32), augment=Augment(crop=True))
    full = scene.cameras[0]
    P_full = full.scaled(0.25).projection()
    offsets = set()
    for epoch in range(6):
        ds.set_epoch(epoch)
        s = ds[0]
        ys, xs = np.mgrid[0:8, 0:16]
        pts = _backproject(s["proj"][0], xs.ravel().astype(float), ys.ravel().astype(float), s["depth"].ravel().astype(float))
        # Which window was cut: read it off the principal point's shift.
        k_crop = s["proj"][0][:3, :3] @ np.linalg.inv(P_full[:3, :3])
        dx, dy = -k_crop[0, 2], -k_crop[1, 2]  # quarter-pixel shift of the crop
        assert dx == pytest.approx(round(dx), abs=1e-3) and dy == pytest.approx(round(dy), abs=1e-3)
        qx, qy = int(round(dx)), int(round(dy))
        offsets.add((qx, qy))
        d_full = scene.depths[0][::4, ::4][qy : qy + 8, qx : qx + 16]
        np.testing.assert_array_equal(s["depth"], d_full)
        ref = _backproject(P_full, (xs + qx).ravel().astype(float), (ys + qy).ravel().astype(float), d_full.ravel().astype(float))
        np.testing.assert_allclose(pts, ref, atol=1e-4)
    assert len(offsets) > 1  # the window moves between epochs


def test_augmentation_is_per_view_and_reproducible(scene_root):
    root, _ = scene_root
    ds = SyntheticDataset(root, n_views=3, depth_num=16, augment=Augment(crop=False), seed=1)
    plain = SyntheticDataset(root, n_views=3, depth_num=16)
    a, b = ds[0], ds[0]
    np.testing.assert_array_equal(a["imgs"], b["imgs"])
    ratio = a["imgs"].mean(axis=(1, 2, 3)) / plain[0]["imgs"].mean(axis=(1, 2, 3))
    assert np.ptp(ratio) > 0.01  # views are jittered differently
    ds.set_epoch(1)
    assert not np.array_equal(ds[0]["imgs"], a["imgs"])
    np.testing.assert_array_equal(ds[0]["depth"], a["depth"])  # geometry untouched


def test_dtu_layout_reader_matches_the_scene(tmp_path):
    root = tmp_path / "dtu"
    scenes = generate_dtu_layout(root, seeds=[4, 5], n_views=3, size=(64, 64), n_lights=2, depth_num=16, ss=1)
    ds = DTUDataset(root, n_views=3, depth_num=16)
    assert len(ds) == 2 * 3 * 2  # scans x views x lightings
    s = ds[0]
    assert s["imgs"].shape == (3, 3, 64, 64) and s["depth"].shape == (16, 16)
    np.testing.assert_array_equal(s["depth"], scenes[0].depths[0][::4, ::4])
    cam = scenes[0].cameras[0]
    np.testing.assert_allclose(s["proj"][0], cam.scaled(0.25).projection(), rtol=1e-5, atol=1e-6)
    only = DTUDataset(root, n_views=3, depth_num=16, lights=(1,))
    assert len(only) == 6


def test_blendedmvs_layout_reader(scene_root, tmp_path):
    root, scene = scene_root
    pid = "5a3ca9cb270f0e3f14d0eddb"
    src, dst = root / "scene_a", tmp_path / "bmvs" / pid
    for sub in ("blended_images", "cams", "rendered_depth_maps"):
        (dst / sub).mkdir(parents=True)
    for v in range(3):
        img = cv2.imread(str(src / "images" / f"{v:08d}.png"))
        cv2.imwrite(str(dst / "blended_images" / f"{v:08d}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 98])
        shutil.copy(src / "cams" / f"{v:08d}_cam.txt", dst / "cams")
        shutil.copy(src / "depths" / f"{v:08d}.pfm", dst / "rendered_depth_maps" / f"{v:08d}.pfm")
    shutil.copy(src / "pair.txt", dst / "cams" / "pair.txt")
    (tmp_path / "bmvs" / "training_list.txt").write_text(pid + "\n")
    b = BlendedMVSDataset(tmp_path / "bmvs", n_views=3, depth_num=16)[2]
    s = SyntheticDataset(root, n_views=3, depth_num=16)[2]
    np.testing.assert_array_equal(b["depth"], s["depth"])
    np.testing.assert_allclose(b["proj"], s["proj"])
    assert np.abs(b["imgs"] - s["imgs"]).mean() < 0.02  # JPEG


def test_missing_files_are_named(scene_root, tmp_path):
    root, _ = scene_root
    bad = tmp_path / "bad"
    shutil.copytree(root / "scene_a", bad / "scene_a")
    (bad / "train.txt").write_text("scene_a\n")
    (bad / "scene_a" / "depths" / "00000001.pfm").unlink()
    with pytest.raises(InputError) as e:
        SyntheticDataset(bad, n_views=3, depth_num=16)
    assert e.value.path.endswith("00000001.pfm")
    with pytest.raises(InputError, match="list file"):
        SyntheticDataset(bad, list_file=str(bad / "nope.txt"), n_views=3, depth_num=16)
    with pytest.raises(InputError) as e:
        DTUDataset(tmp_path, n_views=3, depth_num=16)
    assert e.value.path.endswith("pair.txt")


def test_training_chooses_sources_by_pva_infers_rule(tmp_path):
    root = tmp_path / "data"
    generate_scene(root / "scene_a", seed=3, n_views=4, size=SIZE, depth_num=16, ss=1)
    (root / "train.txt").write_text("scene_a\n")
    # view 0's last source scores 1e-4 of its best
    (root / "scene_a" / "pair.txt").write_text("1\n0\n3 1 2.0 2 1.5 3 0.0002\n")
    first = SyntheticDataset(root, n_views=4, depth_num=16)
    kept = SyntheticDataset(root, n_views=4, depth_num=16, min_source_score=0.05)
    name = lambda p: int(p.rsplit("/", 1)[1].split(".")[0])  # noqa: E731
    assert [name(p) for p in first.specs[0].images] == [0, 1, 2, 3]
    assert [name(p) for p in kept.specs[0].images] == [0, 1, 2, 1]
