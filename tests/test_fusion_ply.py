"""PLY output and input: NumPy-written binary x y z [+ nx ny nz] [+ red green blue], atomic,
byte-identical to the trimesh-written files of earlier versions; a reader for any binary or ASCII PLY."""
from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh

from pvamvs.core.errors import InputError
from pvamvs.core.ply import read_ply, write_ply


def header(path) -> list[str]:
    with open(path, "rb") as f:
        data = f.read()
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


# --- the NumPy reader and writer, side by side with trimesh ---------------------

def trimesh_bytes(pts, rgb=None, nrm=None) -> bytes:
    """What the trimesh-based writer of earlier versions produced."""
    attrs = {} if rgb is None else {"red": rgb[:, 0], "green": rgb[:, 1], "blue": rgb[:, 2]}
    kwargs = {} if nrm is None else {"vertex_normals": nrm}
    mesh = trimesh.Trimesh(vertices=pts, faces=np.zeros((0, 3), np.int64), process=False, validate=False, vertex_attributes=attrs, **kwargs)
    return trimesh.exchange.ply.export_ply(mesh, encoding="binary", vertex_normal=nrm is not None)


@pytest.mark.parametrize("with_colors", [False, True])
@pytest.mark.parametrize("with_normals", [False, True])
@pytest.mark.parametrize("n", [0, 1, 257])
def test_round_trip_all_layouts(tmp_path, n, with_colors, with_normals):
    rng = np.random.default_rng(n)
    pts = rng.normal(size=(n, 3)).astype(np.float32)
    rgb = rng.integers(0, 256, (n, 3)).astype(np.uint8) if with_colors else None
    nrm = rng.normal(size=(n, 3)).astype(np.float32) if with_normals else None
    path = tmp_path / "c.ply"
    write_ply(path, pts, rgb, normals=nrm)
    p, c = read_ply(path)
    assert p.dtype == np.float32 and p.shape == (n, 3) and np.array_equal(p, pts)
    if with_colors:
        assert c.dtype == np.uint8 and c.shape == (n, 3) and np.array_equal(c, rgb)
    else:
        assert c is None
    if n:  # (trimesh's own writer cannot write 0 points with normals)
        assert path.read_bytes() == trimesh_bytes(pts, rgb, nrm)  # the files of earlier versions, byte for byte
    assert header(path)[-2:] == ["element face 0", "property list uchar int vertex_indices"]


def test_nan_inf_and_input_casts(tmp_path):
    pts = np.array([[np.nan, np.inf, -np.inf], [1e300, 0, -0.0]])  # float64 in, float32 out
    with np.errstate(over="ignore"):
        write_ply(tmp_path / "c.ply", pts, np.array([[1, 2, 3], [4, 5, 6]], np.int64))
        expect = pts.astype(np.float32)
    p, c = read_ply(tmp_path / "c.ply")
    assert np.array_equal(p, expect, equal_nan=True) and np.array_equal(c, [[1, 2, 3], [4, 5, 6]]) and c.dtype == np.uint8
    with pytest.raises(ValueError, match="normals"):
        write_ply(tmp_path / "d.ply", np.ones((2, 3)), normals=np.zeros((3, 3)))


def test_big_endian_file_written_by_hand(tmp_path):
    # A scalar element before the vertices, doubles, ushort colours plus extra
    # properties, and a face element with lists after them.
    pts = np.array([[1.5, -2.25, 3.0], [4.0, 5.0, -6.125], [7.0, 8.0, 9.0]])
    head = (
        b"ply\nformat binary_big_endian 1.0\ncomment by hand\nobj_info nothing\n"
        b"element camera 1\nproperty float32 fx\nproperty int16 w\n"
        b"element vertex 3\nproperty double x\nproperty char flag\nproperty float64 y\nproperty double z\n"
        b"property uint8 red\nproperty uchar green\nproperty ushort blue\nproperty float confidence\n"
        b"element face 2\nproperty list uint8 int32 vertex_indices\nproperty uchar k\nend_header\n"
    )
    vdt = np.dtype([("x", ">f8"), ("flag", "i1"), ("y", ">f8"), ("z", ">f8"), ("red", "u1"), ("green", "u1"), ("blue", ">u2"), ("confidence", ">f4")])
    v = np.zeros(3, vdt)
    v["x"], v["y"], v["z"] = pts.T
    v["red"], v["green"], v["blue"] = [10, 20, 30], [40, 50, 60], [70, 80, 90]
    v["flag"], v["confidence"] = -1, 0.5
    cam = np.array([(500.0, 640)], np.dtype([("fx", ">f4"), ("w", ">i2")]))
    faces = b"\x03" + np.array([0, 1, 2], ">i4").tobytes() + b"\x07" + b"\x00" + b"\x01"
    path = tmp_path / "be.ply"
    path.write_bytes(head + cam.tobytes() + v.tobytes() + faces)
    p, c = read_ply(path)
    assert np.array_equal(p, pts.astype(np.float32))
    assert np.array_equal(c, [[10, 40, 70], [20, 50, 80], [30, 60, 90]])


def test_ascii_file_written_by_hand(tmp_path):
    text = (
        "ply\r\nformat ascii 1.0\r\ncomment CRLF line ends, ints given as floats, a face list after\r\n"
        "element vertex 3\r\nproperty float x\r\nproperty float y\r\nproperty float z\r\nproperty int intensity\r\n"
        "property uchar red\r\nproperty uchar green\r\nproperty uchar blue\r\n"
        "element face 1\r\nproperty list uchar int vertex_indices\r\nend_header\r\n"
        "0.5 -1 2e3 7 255 0 10\r\n"
        "1 2 3 -4 1.0 2 3\r\n"
        "  nan inf -inf 0 0 0 0   \r\n"
        "3 0 1 2\r\n"
    )
    path = tmp_path / "a.ply"
    path.write_bytes(text.encode())
    p, c = read_ply(path)
    assert np.array_equal(p, np.array([[0.5, -1, 2000], [1, 2, 3], [np.nan, np.inf, -np.inf]], np.float32), equal_nan=True)
    assert np.array_equal(c, [[255, 0, 10], [1, 2, 3], [0, 0, 0]])
    # no colours, no trailing newline, 0 vertices
    path.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 2\nproperty double x\nproperty double y\nproperty double z\nend_header\n1 2 3\n4 5 6")
    p, c = read_ply(path)
    assert c is None and np.array_equal(p, [[1, 2, 3], [4, 5, 6]])
    path.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n")
    assert read_ply(path)[0].shape == (0, 3)


@pytest.mark.parametrize("encoding", ["binary", "ascii"])
def test_files_trimesh_writes_read_back_equal(tmp_path, encoding):
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(40, 3))
    rgba = rng.integers(0, 256, (40, 4)).astype(np.uint8)
    cloud = trimesh.PointCloud(pts, colors=rgba)  # red green blue alpha
    path = tmp_path / "cloud.ply"
    path.write_bytes(trimesh.exchange.ply.export_ply(cloud, encoding=encoding))
    p, c = read_ply(path)
    back = trimesh.load(path, process=False)
    assert np.array_equal(p, np.asarray(back.vertices, np.float32)) and np.allclose(p, pts, atol=1e-6)
    assert np.array_equal(c, rgba[:, :3])
    mesh = trimesh.creation.icosphere(subdivisions=1)  # vertices, then faces (lists)
    path.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding=encoding))
    p, c = read_ply(path)
    assert c is None and np.array_equal(p, np.asarray(trimesh.load(path, process=False).vertices, np.float32))


def test_truncated_file_names_the_file(tmp_path):
    path = tmp_path / "c.ply"
    write_ply(path, np.ones((100, 3)), np.ones((100, 3), np.uint8))
    data = path.read_bytes()
    start = data.index(b"end_header\n") + len(b"end_header\n")
    for cut in (len(data) - 1, start + 15 * 50 + 7, start, start - 3, 40, 3, 0):
        bad = tmp_path / f"cut{cut}.ply"
        bad.write_bytes(data[:cut])
        with pytest.raises(InputError) as e:
            read_ply(bad)
        assert str(bad) in str(e.value) and "\n" not in str(e.value)
    ascii_ = tmp_path / "cut.ply"
    ascii_.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5 6\n7 8\n")
    with pytest.raises(InputError, match="truncated"):
        read_ply(ascii_)


@pytest.mark.parametrize("fmt", ["binary_little_endian", "binary_big_endian", "ascii"])
def test_huge_vertex_count_is_refused_before_allocating(tmp_path, fmt):
    import time

    path = tmp_path / "huge.ply"
    path.write_bytes(f"ply\nformat {fmt} 1.0\nelement vertex {10**12}\nproperty float x\nproperty float y\nproperty float z\nend_header\n".encode() + b"\x00" * 64)
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="truncated") as e:
        read_ply(path)
    assert time.perf_counter() - t0 < 1.0 and str(path) in str(e.value)
    # as is a face element after the vertices that cannot fit
    path.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
                     b"element face 1000000000000\nproperty list uchar int vertex_indices\nend_header\n" + b"\x00" * 12)
    with pytest.raises(InputError, match="truncated"):
        read_ply(path)


XYZ = b"property float x\nproperty float y\nproperty float z\n"


@pytest.mark.parametrize(
    "data, reason",
    [
        (b"", "not a PLY"),
        (b"PK\x03\x04 zip file", "not a PLY"),
        (b"ply\nformat binary_little_endian 1.0\nelement vertex 1\n" + XYZ, "end_header"),
        (b"ply\nformat binary_middle_endian 1.0\nelement vertex 0\n" + XYZ + b"end_header\n", "format"),
        (b"ply\nelement vertex 0\n" + XYZ + b"end_header\n", "no format"),
        (b"ply\nformat ascii 1.0\nelement vertex -1\n" + XYZ + b"end_header\n", "element"),
        (b"ply\nformat ascii 1.0\nelement vertex \xb2\n" + XYZ + b"end_header\n", "element"),
        (b"ply\nformat ascii 1.0\nproperty float x\nend_header\n", "before any element"),
        (b"ply\nformat ascii 1.0\nelement vertex 0\nproperty half x\nend_header\n", "property"),
        (b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float x\nend_header\n", "duplicate"),
        (b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nend_header\n", "lacks z"),
        (b"ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n", "no vertex"),
        (b"ply\nformat ascii 1.0\nelement vertex 0\n" + XYZ + b"property list uchar float extra\nend_header\n", "list"),
        (b"ply\nformat ascii 1.0\nelement e 0\nproperty list uchar int i\nelement vertex 0\n" + XYZ + b"end_header\n", "before the vertices"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\n" + XYZ + b"end_header\n1 2 zz\n", "malformed ASCII"),
        (b"ply\nformat ascii 1.0\nvertex 1\n" + XYZ + b"end_header\n", "unknown keyword"),
    ],
)
def test_malformed_headers_raise_input_error(tmp_path, data, reason):
    path = tmp_path / "bad.ply"
    path.write_bytes(data)
    with pytest.raises(InputError, match=reason) as e:
        read_ply(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_reader_fuzz_never_raises_another_type(tmp_path):
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    rng = np.random.default_rng(5)
    seeds = []
    for i, layout in enumerate([dict(), dict(colors=rng.integers(0, 256, (6, 3))), dict(normals=rng.normal(size=(6, 3)))]):
        write_ply(tmp_path / f"s{i}.ply", rng.normal(size=(6, 3)), **layout)
        seeds.append((tmp_path / f"s{i}.ply").read_bytes())
    seeds.append(b"ply\nformat ascii 1.0\nelement vertex 2\n" + XYZ + b"property uchar red\nproperty uchar green\nproperty uchar blue\n"
                 b"element face 1\nproperty list uchar int vertex_indices\nend_header\n1 2 3 4 5 6\n7 8 9 1 2 3\n3 0 1 1\n")
    path = tmp_path / "fuzz.ply"

    @settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(st.sampled_from(seeds), st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=6), st.integers(0, 600))
    def check(seed, edits, cut):
        data = bytearray(seed)
        for pos, value in edits:
            data[pos % len(data)] = value
        path.write_bytes(bytes(data[: max(len(data) - cut, 0)] if cut % 3 == 0 else data))
        try:
            p, c = read_ply(path)
        except InputError as e:
            assert str(path) in str(e) and "\n" not in str(e)
            return
        assert p.dtype == np.float32 and p.ndim == 2 and p.shape[1] == 3
        assert c is None or (c.dtype == np.uint8 and c.shape == p.shape)

    check()


def test_reading_and_writing_does_not_import_trimesh(tmp_path):
    import subprocess
    import sys

    code = (
        "import sys, numpy as np; from pvamvs.core.ply import write_ply, read_ply; "
        f"p = {str(tmp_path / 'c.ply')!r}; "
        "write_ply(p, np.ones((4, 3)), np.ones((4, 3), np.uint8), normals=np.ones((4, 3))); pts, rgb = read_ply(p); "
        "assert pts.shape == (4, 3) and rgb.shape == (4, 3); print('trimesh' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
