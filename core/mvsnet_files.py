"""MVSNet scene files, read and written side by side: ``cams/%08d_cam.txt``, ``pair.txt``, ``images/%08d.*``.

Cam file::

    extrinsic
    <4x4 world-to-camera>
    <blank>
    intrinsic
    <3x3 K>
    <blank>
    depth_min depth_interval [depth_num [depth_max]]
"""
from __future__ import annotations

import os

import numpy as np

from pvamvs.core.atomic import write_bytes_atomic
from pvamvs.core.camera import Camera
from pvamvs.core.errors import InputError

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".JPG", ".PNG", ".tif", ".tiff", ".bmp")


def _numbers(path: str, tokens: list[str], what: str) -> list[float]:
    try:
        values = [float(t) for t in tokens]
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise InputError(path, f"non-numeric value {bad[:20]!r} in {what}") from None
    if not all(np.isfinite(values)):
        raise InputError(path, f"non-finite value in {what}")
    return values


def _is_float(t: str) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False


def read_cam_file(path: str | os.PathLike) -> Camera:
    """Parse an MVSNet cam file; raises :class:`InputError` naming the problem."""
    path = os.fspath(path)
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as f:
            lines = [ln.strip() for ln in f.read().splitlines()]
    except OSError as e:
        raise InputError(path, f"cannot read cam file ({e.strerror})") from None
    words = [ln for ln in lines if ln]
    if "extrinsic" not in words:
        raise InputError(path, "not an MVSNet cam file (no 'extrinsic' header)")
    if "intrinsic" not in words:
        raise InputError(path, f"cam file has too few lines ({len(lines)}; no 'intrinsic' block)")
    e_at = words.index("extrinsic")
    i_at = words.index("intrinsic")
    ext_rows = words[e_at + 1 : e_at + 5]
    int_rows = words[i_at + 1 : i_at + 4]
    if len(ext_rows) < 4 or len(int_rows) < 3 or i_at < e_at + 5:
        raise InputError(path, "cam file has too few lines (need 4 extrinsic and 3 intrinsic rows)")
    ext = [_numbers(path, r.split(), "extrinsic") for r in ext_rows]
    intr = [_numbers(path, r.split(), "intrinsic") for r in int_rows]
    if any(len(r) != 4 for r in ext) or any(len(r) != 3 for r in intr):
        raise InputError(path, "extrinsic rows need 4 values and intrinsic rows 3")
    E = np.array(ext, dtype=np.float64)
    K = np.array(intr, dtype=np.float64)
    R = E[:3, :3]
    if abs(np.linalg.det(R)) < 1e-6 or not np.allclose(R @ R.T, np.eye(3), atol=1e-3):
        raise InputError(path, f"extrinsic rotation is not a rotation (det {np.linalg.det(R):.3g})")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(path, f"intrinsic focal lengths must be positive, got {K[0, 0]:g}, {K[1, 1]:g}")
    cam = Camera(K, E)
    depth_line = words[i_at + 4] if len(words) > i_at + 4 else None
    if depth_line is not None:
        vals = _numbers(path, depth_line.split(), "the depth line")
        if len(vals) < 2:
            raise InputError(path, "depth line needs at least 'depth_min depth_interval'")
        if vals[0] <= 0:
            raise InputError(path, f"depth_min must be > 0, got {vals[0]:g}")
        if vals[1] <= 0:
            raise InputError(path, f"depth interval must be > 0, got {vals[1]:g}")
        cam.depth_min, cam.depth_interval = vals[0], vals[1]
        if len(vals) >= 3:
            if vals[2] < 1 or vals[2] != int(vals[2]):
                raise InputError(path, f"depth plane count must be a positive integer, got {vals[2]:g}")
            cam.depth_num = int(vals[2])
        if len(vals) >= 4:
            if vals[3] <= vals[0]:
                raise InputError(path, f"depth_max {vals[3]:g} must exceed depth_min {vals[0]:g}")
            cam.depth_max = vals[3]
    return cam


def read_pair_file(path: str | os.PathLike) -> dict[int, list[int]]:
    """``pair.txt``: a count, then per view its id and ``n  id score  id score ...``;
    the source ids per view, in the file's order (:func:`read_scored_pair_file` keeps
    the scores)."""
    return {ref: [s for s, _ in srcs] for ref, srcs in read_scored_pair_file(path).items()}


def read_scored_pair_file(path: str | os.PathLike) -> dict[int, list[tuple[int, float]]]:
    """``pair.txt`` as :func:`write_pair_file` takes it: per view, its (source id,
    view-selection score) pairs in the file's order."""
    path = os.fspath(path)
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as f:
            tokens = f.read().split()
    except OSError as e:
        raise InputError(path, f"cannot read pair file ({e.strerror})") from None
    pos = 0

    def take_int(what: str) -> int:
        nonlocal pos
        if pos >= len(tokens):
            raise InputError(path, f"pair file ends early (expected {what})")
        tok = tokens[pos]
        pos += 1
        try:
            value = int(tok)
        except ValueError:
            raise InputError(path, f"expected an integer {what}, got {tok[:20]!r}") from None
        if value < 0:
            raise InputError(path, f"negative {what} {value}")
        return value

    count = take_int("view count")
    pairs: dict[int, list[tuple[int, float]]] = {}
    for _ in range(count):
        ref = take_int("reference view id")
        n = take_int(f"source count for view {ref}")
        srcs = []
        for _ in range(n):
            src = take_int(f"source id for view {ref}")
            if pos >= len(tokens):
                raise InputError(path, f"pair file ends early (score for view {ref})")
            if not _is_float(tokens[pos]):
                raise InputError(path, f"non-numeric score {tokens[pos][:20]!r} for view {ref}")
            srcs.append((src, float(tokens[pos])))
            pos += 1
        if ref in pairs:
            raise InputError(path, f"view {ref} is listed twice")
        pairs[ref] = srcs
    if pos != len(tokens):
        raise InputError(path, f"pair file says {count} views but has more entries")
    return pairs


def find_image(folder: str, view_id: int) -> str | None:
    for ext in IMAGE_EXTENSIONS:
        p = os.path.join(folder, f"{view_id:08d}{ext}")
        if os.path.isfile(p):
            return p
    return None

def format_cam(cam: Camera, depth_values: np.ndarray | None = None) -> str:
    lines = ["extrinsic"]
    lines += [" ".join(repr(float(v)) for v in row) for row in cam.extrinsic]
    lines += ["", "intrinsic"]
    lines += [" ".join(repr(float(v)) for v in row) for row in cam.K]
    lines.append("")
    if depth_values is not None and len(depth_values) > 1:
        d = np.asarray(depth_values, dtype=np.float64)
        lines.append(f"{float(d[0])!r} {float(d[1] - d[0])!r} {len(d)} {float(d[-1])!r}")
    return "\n".join(lines) + "\n"


def write_cam(path: str | os.PathLike, cam: Camera, depth_values: np.ndarray | None = None) -> None:
    write_bytes_atomic(path, format_cam(cam, depth_values).encode())


def format_pair_file(pairs: dict[int, list[tuple[int, float]]]) -> str:
    """``pair.txt`` text: per reference, its sources best first with their view-selection scores."""
    lines = [str(len(pairs))]
    for ref in sorted(pairs):
        lines.append(str(ref))
        lines.append(" ".join([str(len(pairs[ref]))] + [f"{src} {score:.6f}" for src, score in pairs[ref]]))
    return "\n".join(lines) + "\n"


def write_pair_file(path: str | os.PathLike, pairs: dict[int, list[tuple[int, float]]]) -> None:
    write_bytes_atomic(path, format_pair_file(pairs).encode())
