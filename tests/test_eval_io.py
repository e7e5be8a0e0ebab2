"""Reading clouds, meshes and depth maps; seeded area-uniform mesh sampling."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pvamvs.core.errors import InputError
from pvamvs.core.pfm import write_pfm
from pvamvs.evaluation.io import load_depth_map, load_points
from pvamvs.evaluation.mesh import sample_surface

# Two triangles in z = 0: a 2x2 one (area 2) and a 1x1 one (area 0.5) far from it.
VERTS = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [10, 0, 0], [11, 0, 0], [10, 1, 0]], dtype=float)
FACES = np.array([[0, 1, 2], [3, 4, 5]])


def test_samples_lie_on_the_faces_in_proportion_to_area():
    pts = sample_surface(VERTS, FACES, 20_000, seed=1)
    assert pts.shape == (20_000, 3)
    assert np.all(pts[:, 2] == 0.0)
    big = pts[:, 0] < 5
    # Inside the big triangle x, y >= 0 and x + y <= 2; inside the small one, shifted by 10.
    assert np.all(pts[big, :2] >= 0) and np.all(pts[big, :2].sum(1) <= 2 + 1e-12)
    small = pts[~big] - [10, 0, 0]
    assert np.all(small[:, :2] >= 0) and np.all(small[:, :2].sum(1) <= 1 + 1e-12)
    assert big.mean() == pytest.approx(0.8, abs=0.015)  # area 2 of 2.5
    # Uniform inside a face: a quarter of the big triangle's points lie in its corner
    # triangle x + y <= 1 (area 0.5 of 2).
    assert (pts[big, :2].sum(1) <= 1).mean() == pytest.approx(0.25, abs=0.02)


def test_sampling_is_seeded():
    a = sample_surface(VERTS, FACES, 100, seed=3)
    np.testing.assert_array_equal(a, sample_surface(VERTS, FACES, 100, seed=3))
    assert not np.array_equal(a, sample_surface(VERTS, FACES, 100, seed=4))


def test_degenerate_mesh_is_rejected():
    flat = np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2]], dtype=float)
    with pytest.raises(ValueError, match="no surface area"):
        sample_surface(flat, np.array([[0, 1, 2]]), 10)


def test_point_cloud_ply_keeps_vertices_exactly(tmp_path):
    pts = np.random.default_rng(0).normal(size=(50, 3))
    pts[1] = pts[0]  # a duplicate must survive (no vertex merging)
    trimesh.PointCloud(pts).export(tmp_path / "cloud.ply")
    loaded = load_points(tmp_path / "cloud.ply")
    assert loaded.shape == (50, 3) and loaded.dtype == np.float64
    np.testing.assert_allclose(loaded, pts, atol=1e-6)


def test_mesh_ply_is_sampled(tmp_path):
    trimesh.Trimesh(VERTS, FACES, process=False).export(tmp_path / "mesh.ply")
    pts = load_points(tmp_path / "mesh.ply", mesh_samples=500, seed=2)
    np.testing.assert_allclose(pts, sample_surface(VERTS, FACES, 500, seed=2), atol=1e-6)


def test_npy_cloud(tmp_path):
    np.save(tmp_path / "c.npy", np.ones((7, 3), np.float32))
    assert load_points(tmp_path / "c.npy").shape == (7, 3)
    np.save(tmp_path / "bad.npy", np.ones((7, 2)))
    with pytest.raises(InputError, match=r"\[N,3\]"):
        load_points(tmp_path / "bad.npy")


@pytest.mark.parametrize(
    "name, content, match",
    [
        ("missing.ply", None, "no such file"),
        ("garbage.ply", b"not a ply file", "cannot read point cloud or mesh"),
        ("empty.ply", b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n"
                      b"property float z\nend_header\n", "empty"),
        ("nan.ply", b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                    b"property float z\nend_header\n0 0 0\nnan 0 0\n", "1 of 2 points are not finite"),
        ("cloud.xyz9", b"1 2 3", "unsupported file type"),
    ],
)
def test_unreadable_clouds_are_input_errors(tmp_path, name, content, match):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError, match=match) as info:
        load_points(path)
    assert info.value.path == str(path)


def test_depth_maps(tmp_path):
    depth = np.arange(12, dtype=np.float32).reshape(3, 4)
    write_pfm(tmp_path / "d.pfm", depth)
    np.testing.assert_array_equal(load_depth_map(tmp_path / "d.pfm"), depth)
    np.save(tmp_path / "d.npy", depth.astype(np.float64)[:, :, None])  # [H,W,1] is accepted
    np.testing.assert_array_equal(load_depth_map(tmp_path / "d.npy"), depth)
    write_pfm(tmp_path / "rgb.pfm", np.zeros((3, 4, 3), np.float32))
    with pytest.raises(InputError, match="single-channel"):
        load_depth_map(tmp_path / "rgb.pfm")
    (tmp_path / "d.png").write_bytes(b"x")
    with pytest.raises(InputError, match="unsupported depth map type"):
        load_depth_map(tmp_path / "d.png")
    (tmp_path / "broken.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(InputError, match="cannot read .npy"):
        load_depth_map(tmp_path / "broken.npy")
