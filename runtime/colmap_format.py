"""COLMAP sparse models (``cameras``, ``images``, ``points3D`` as .bin or .txt).

Accepted roots: a workspace with ``sparse/0/`` or ``sparse/`` and ``images/``, or
a sparse model folder itself (images then looked up in ``../images`` and
``../../images``). PINHOLE and SIMPLE_PINHOLE are used directly; SIMPLE_RADIAL,
RADIAL, OPENCV and FULL_OPENCV are undistorted with OpenCV when the image is
loaded; fisheye and other models are refused with a message.
"""
from __future__ import annotations

import os
import struct

import numpy as np

from pvamvs.core.camera import Camera
from pvamvs.core.errors import InputError
from pvamvs.runtime.scene import Scene, View

# id: (name, parameter count)
CAMERA_MODELS = {
    0: ("SIMPLE_PINHOLE", 3),
    1: ("PINHOLE", 4),
    2: ("SIMPLE_RADIAL", 4),
    3: ("RADIAL", 5),
    4: ("OPENCV", 8),
    5: ("OPENCV_FISHEYE", 8),
    6: ("FULL_OPENCV", 12),
    7: ("FOV", 5),
    8: ("SIMPLE_RADIAL_FISHEYE", 4),
    9: ("RADIAL_FISHEYE", 5),
    10: ("THIN_PRISM_FISHEYE", 12),
    11: ("RAD_TAN_THIN_PRISM_FISHEYE", 16),
}
MODEL_BY_NAME = {name: (mid, n) for mid, (name, n) in CAMERA_MODELS.items()}


class _Reader:
    """Little-endian struct reader that reports truncation against ``path``."""

    def __init__(self, path: str):
        self.path = path
        with open(path, "rb") as f:
            self.data = f.read()
        self.pos = 0

    def take(self, fmt: str):
        size = struct.calcsize("<" + fmt)
        if self.pos + size > len(self.data):
            raise InputError(self.path, f"truncated COLMAP binary (needs {self.pos + size} bytes, has {len(self.data)})")
        vals = struct.unpack_from("<" + fmt, self.data, self.pos)
        self.pos += size
        return vals

    def count(self, min_record: int) -> int:
        """A record count, checked against the bytes left (each record >= min_record)."""
        (n,) = self.take("Q")
        if n * min_record > len(self.data) - self.pos:
            raise InputError(self.path, f"truncated COLMAP binary (says {n} records, has bytes for fewer)")
        return int(n)

    def string(self) -> str:
        end = self.data.find(b"\0", self.pos)
        if end < 0:
            raise InputError(self.path, "truncated COLMAP binary (unterminated image name)")
        s = self.data[self.pos:end].decode("utf-8", errors="replace")
        self.pos = end + 1
        return s

    def array(self, fmt: str, count: int) -> np.ndarray:
        dtype = np.dtype([(f"f{i}", "<" + c) for i, c in enumerate(fmt)])
        size = dtype.itemsize * count
        if count < 0 or self.pos + size > len(self.data):
            raise InputError(self.path, "truncated COLMAP binary (point list cut short)")
        arr = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.pos)
        self.pos += size
        return arr


def _intrinsics(model: str, params: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """K and OpenCV distortion coefficients (None when there is none)."""
    p = params
    if model == "SIMPLE_PINHOLE":
        return np.array([[p[0], 0, p[1]], [0, p[0], p[2]], [0, 0, 1]]), None
    if model == "PINHOLE":
        return np.array([[p[0], 0, p[2]], [0, p[1], p[3]], [0, 0, 1]]), None
    if model == "SIMPLE_RADIAL":
        return np.array([[p[0], 0, p[1]], [0, p[0], p[2]], [0, 0, 1]]), np.array([p[3], 0, 0, 0])
    if model == "RADIAL":
        return np.array([[p[0], 0, p[1]], [0, p[0], p[2]], [0, 0, 1]]), np.array([p[3], p[4], 0, 0])
    if model == "OPENCV":
        return np.array([[p[0], 0, p[2]], [0, p[1], p[3]], [0, 0, 1]]), np.array(p[4:8])
    if model == "FULL_OPENCV":
        return np.array([[p[0], 0, p[2]], [0, p[1], p[3]], [0, 0, 1]]), np.array(p[4:12])
    raise ValueError(model)


def _quat_to_R(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def read_cameras_bin(path: str) -> dict[int, tuple[str, int, int, np.ndarray]]:
    r = _Reader(path)
    n = r.count(24)
    cams = {}
    for _ in range(n):
        cid, mid, w, h = r.take("iiQQ")
        if mid not in CAMERA_MODELS:
            raise InputError(path, f"unknown camera model id {mid}")
        name, count = CAMERA_MODELS[mid]
        cams[cid] = (name, int(w), int(h), np.array(r.take("d" * count)))
    return cams


def read_cameras_txt(path: str) -> dict[int, tuple[str, int, int, np.ndarray]]:
    cams = {}
    for i, line in _data_lines(path):
        parts = line.split()
        try:
            cid, model, w, h = int(parts[0]), parts[1], int(parts[2]), int(parts[3])
            params = np.array([float(v) for v in parts[4:]])
        except (ValueError, IndexError):
            raise InputError(path, f"line {i}: expected 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS...'") from None
        if model not in MODEL_BY_NAME:
            raise InputError(path, f"line {i}: unknown camera model {model!r}")
        if len(params) != MODEL_BY_NAME[model][1]:
            raise InputError(path, f"line {i}: {model} takes {MODEL_BY_NAME[model][1]} parameters, got {len(params)}")
        cams[cid] = (model, w, h, params)
    return cams


def _data_lines(path: str):
    with open(path, "r", encoding="utf-8", errors="replace") as f:
        for i, line in enumerate(f, start=1):
            if line.strip() and not line.lstrip().startswith("#"):
                yield i, line.rstrip("\n")


def read_images_bin(path: str) -> dict[int, dict]:
    r = _Reader(path)
    n = r.count(73)
    images = {}
    for _ in range(n):
        iid, qw, qx, qy, qz, tx, ty, tz, cid = r.take("idddddddi")
        name = r.string()
        (npts,) = r.take("Q")
        pts = r.array("ddq", int(npts))
        ids = pts["f2"].astype(np.int64) if npts else np.zeros(0, np.int64)
        images[iid] = {"q": np.array([qw, qx, qy, qz]), "t": np.array([tx, ty, tz]), "camera": cid, "name": name, "point3D_ids": ids[ids >= 0]}
    return images


def read_images_txt(path: str) -> dict[int, dict]:
    """Two lines per image (the second, its 2D points, may be empty)."""
    with open(path, "r", encoding="utf-8", errors="replace") as f:
        lines = [(i, ln.rstrip("\n")) for i, ln in enumerate(f, start=1) if not ln.lstrip().startswith("#")]
    while lines and not lines[-1][1].strip():
        lines.pop()
    images = {}
    for k in range(0, len(lines), 2):
        lineno, head = lines[k]
        parts = head.split()
        if len(parts) < 10:
            raise InputError(path, f"line {lineno}: expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME'")
        try:
            iid = int(parts[0])
            q = np.array([float(v) for v in parts[1:5]])
            t = np.array([float(v) for v in parts[5:8]])
            cid = int(parts[8])
        except ValueError:
            raise InputError(path, f"line {lineno}: non-numeric image pose") from None
        toks = lines[k + 1][1].split() if k + 1 < len(lines) else []
        if len(toks) % 3:
            raise InputError(path, f"line {lines[k + 1][0]}: POINTS2D needs triples 'X Y POINT3D_ID'")
        try:
            ids = np.array([int(v) for v in toks[2::3]], dtype=np.int64)
        except (ValueError, OverflowError):
            raise InputError(path, f"line {lines[k + 1][0]}: POINT3D_ID is not a 64-bit integer") from None
        images[iid] = {"q": q, "t": t, "camera": cid, "name": " ".join(parts[9:]), "point3D_ids": ids[ids >= 0]}
    return images


def read_points_bin(path: str) -> tuple[np.ndarray, np.ndarray]:
    r = _Reader(path)
    n = r.count(51)
    ids = np.zeros(n, np.int64)
    xyz = np.zeros((n, 3))
    for k in range(n):
        # The id as signed, as images.bin's POINT3D_IDs are read ('q'): the same
        # 64 bits match, and an id past int64 (a corrupt file) needs no special case.
        pid, x, y, z, _r, _g, _b, _err = r.take("qdddBBBd")
        (tl,) = r.take("Q")
        r.array("ii", int(tl))
        ids[k] = pid
        xyz[k] = (x, y, z)
    return ids, xyz


def read_points_txt(path: str) -> tuple[np.ndarray, np.ndarray]:
    ids, xyz = [], []
    for i, line in _data_lines(path):
        parts = line.split()
        try:
            if len(parts) < 4:
                raise ValueError
            pid = int(parts[0])
            if not -(2**63) <= pid < 2**63:
                raise ValueError
            ids.append(pid)
            xyz.append([float(v) for v in parts[1:4]])
        except ValueError:
            raise InputError(path, f"line {i}: expected 'POINT3D_ID X Y Z R G B ERROR TRACK...' (a 64-bit id)") from None
    return np.array(ids, np.int64), np.array(xyz, np.float64).reshape(-1, 3)


def find_sparse_model(root: str) -> str | None:
    for cand in (os.path.join(root, "sparse", "0"), os.path.join(root, "sparse"), root):
        if any(os.path.isfile(os.path.join(cand, f"cameras{ext}")) for ext in (".bin", ".txt")):
            return cand
    return None


def _find_images_dir(root: str, model_dir: str) -> str | None:
    for cand in (os.path.join(root, "images"), os.path.join(model_dir, "..", "images"), os.path.join(model_dir, "..", "..", "images")):
        if os.path.isdir(cand):
            return os.path.normpath(cand)
    return None


def read_colmap_scene(root: str | os.PathLike, image_dir: str | None = None) -> Scene:
    root = os.fspath(root)
    model_dir = find_sparse_model(root)
    if model_dir is None:
        raise InputError(root, "no COLMAP model (cameras.bin/.txt in sparse/0, sparse or here)")
    ext = ".bin" if os.path.isfile(os.path.join(model_dir, "cameras.bin")) else ".txt"
    paths = {k: os.path.join(model_dir, k + ext) for k in ("cameras", "images", "points3D")}
    for k in ("cameras", "images"):
        if not os.path.isfile(paths[k]):
            raise InputError(paths[k], "missing file of the COLMAP model")
    readers = {
        ".bin": (read_cameras_bin, read_images_bin, read_points_bin),
        ".txt": (read_cameras_txt, read_images_txt, read_points_txt),
    }[ext]
    cams = readers[0](paths["cameras"])
    imgs = readers[1](paths["images"])
    if os.path.isfile(paths["points3D"]):
        pids, xyz = readers[2](paths["points3D"])
    else:
        pids, xyz = np.zeros(0, np.int64), np.zeros((0, 3))
    image_dir = image_dir or _find_images_dir(root, model_dir)
    if image_dir is None:
        raise InputError(root, "no images/ folder found beside the COLMAP model")
    index = {int(p): k for k, p in enumerate(pids)}
    views = {}
    for vid, iid in enumerate(sorted(imgs)):
        im = imgs[iid]
        if im["camera"] not in cams:
            raise InputError(paths["images"], f"image {iid} uses camera {im['camera']}, which {os.path.basename(paths['cameras'])} lacks")
        model, w, h, params = cams[im["camera"]]
        if model not in ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "FULL_OPENCV"):
            raise InputError(
                paths["cameras"],
                f"camera model {model} is not supported; undistort first (colmap image_undistorter) to get PINHOLE cameras",
            )
        K, dist = _intrinsics(model, params)
        if dist is not None and not np.any(dist):
            dist = None
        E = np.eye(4)
        E[:3, :3] = _quat_to_R(im["q"])
        E[:3, 3] = im["t"]
        path = os.path.join(image_dir, im["name"])
        if not os.path.isfile(path):
            raise InputError(path, f"missing image {im['name']!r} of the COLMAP model")
        point_ids = np.array([index[p] for p in im["point3D_ids"] if p in index], dtype=np.int64)
        views[vid] = View(
            vid, path, Camera(K, E, size=(w, h)), name=os.path.splitext(os.path.basename(im["name"]))[0],
            distortion=dist, point_ids=point_ids,
        )
    return Scene(root=root, views=views, pairs={}, format="colmap", points=xyz)
