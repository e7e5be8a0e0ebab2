"""PLY output: trimesh-written binary x y z + red green blue, atomic."""
from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh

from pvamvs.core.errors import InputError
from pvamvs.core.ply import read_ply, write_ply


def header(path) -> list[str]:
    data = open(path, "rb").read()
    return data[: data.index(b"end_header")].decode().splitlines()


def test_round_trip_and_header(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(50, 3)).astype(np.float32)
    rgb = rng.integers(0, 256, (50, 3)).astype(np.uint8)
    path = tmp_path / "c.ply"
    write_ply(path, pts, rgb)
    lines = header(path)
    assert lines[1] == "format binary_little_endian 1.0"
    props = [ln.split()[-1] for ln in lines if ln.startswith("property") and "list" not in ln]
    assert props == ["x", "y", "z", "red", "green", "blue"]
    assert "element vertex 50" in lines
    p, c = read_ply(path)
    assert np.array_equal(p, pts) and np.array_equal(c, rgb)
    # trimesh itself sees a coloured point cloud
    cloud = trimesh.load(path, process=False)
    assert len(cloud.vertices) == 50 and np.array_equal(np.asarray(cloud.colors)[:, :3], rgb)


def test_normals_and_empty(tmp_path):
    pts = np.eye(3, dtype=np.float32)
    write_ply(tmp_path / "n.ply", pts, np.zeros((3, 3), np.uint8), normals=pts)
    props = [ln.split()[-1] for ln in header(tmp_path / "n.ply") if ln.startswith("property") and "list" not in ln]
    assert props == ["x", "y", "z", "nx", "ny", "nz", "red", "green", "blue"]
    write_ply(tmp_path / "e.ply", np.zeros((0, 3)), np.zeros((0, 3), np.uint8))
    p, _ = read_ply(tmp_path / "e.ply")
    assert p.shape == (0, 3)


def test_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "c.ply"
    write_ply(path, np.ones((2, 3)), np.ones((2, 3), np.uint8))
    before = path.read_bytes()
    with pytest.raises(ValueError):
        write_ply(path, np.ones((3, 3)), np.ones((2, 3), np.uint8))
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["c.ply"]  # no temporary left behind


def test_bad_ply_names_the_file(tmp_path):
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\nend_header\n\x00")
    with pytest.raises(InputError) as e:
        read_ply(bad)
    assert str(bad) in str(e.value)
    with pytest.raises(InputError, match="no such PLY"):
        read_ply(tmp_path / "missing.ply")
