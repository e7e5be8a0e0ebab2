"""Point clouds as PLY, with NumPy alone.

``write_ply(path, points, colors=None, normals=None) -> None``
    Binary little-endian PLY: one ``vertex`` element with ``x y z`` float32, then
    ``nx ny nz`` float32 when normals are given, then ``red green blue`` uchar when
    colours are given, followed by an empty ``face`` element (so mesh viewers accept
    the file). The body is one structured array, written in one call. Written to a
    temporary name and renamed, so a crash never leaves half a file. The bytes are
    those this function has always written, header comment included.
``read_ply(path) -> (points float32 [N,3], colors uint8 [N,3] | None)``
    ``binary_little_endian``, ``binary_big_endian`` or ``ascii`` PLY whose ``vertex``
    element has ``x y z`` and any scalar properties (``char uchar short ushort int
    uint float double`` or ``int8 ... float64``); ``colors`` holds ``red green blue``
    when the vertices have them (cast to uint8), else None. Elements after the
    vertices, list properties included, are skipped; elements before them may hold
    scalar properties only. Anything else - not a PLY, a malformed or truncated file,
    a header declaring more data than the file holds (refused before allocating) -
    raises ``InputError`` naming the file with a one-line reason.
"""
from __future__ import annotations

import os

import numpy as np

from pvamvs.core.atomic import atomic_path
from pvamvs.core.errors import InputError

# Header of the files earlier versions wrote (through a mesh library whose comment
# line is kept), so that today's files are identical byte for byte to those.
_HEADER_HEAD = b"ply\nformat binary_little_endian 1.0\ncomment https://github.com/mikedh/trimesh\n"
_HEADER_TAIL = b"element face 0\nproperty list uchar int vertex_indices\nend_header\n"

_TYPES = {
    "char": "i1", "int8": "i1",
    "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4",
    "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4",
    "double": "f8", "float64": "f8",
}
_FORMATS = {"binary_little_endian": "<", "binary_big_endian": ">", "ascii": "ascii"}
_MAX_HEADER = 1 << 20  # bytes searched for end_header


def write_ply(
    path: str | os.PathLike,
    points: np.ndarray,
    colors: np.ndarray | None = None,
    normals: np.ndarray | None = None,
) -> None:
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    rgb = nrm = None
    if colors is not None:
        rgb = np.asarray(colors)
        if rgb.shape != pts.shape:
            raise ValueError(f"colors must be [N,3] like points {pts.shape}, got {rgb.shape}")
        rgb = rgb.astype(np.uint8)
    if normals is not None:
        nrm = np.asarray(normals, dtype=np.float32)
        if nrm.shape != pts.shape:
            raise ValueError(f"normals must be [N,3] like points {pts.shape}, got {nrm.shape}")
    fields = [("xyz", "<f4", (3,))]
    props = [b"property float x\n", b"property float y\n", b"property float z\n"]
    if nrm is not None:
        fields.append(("nrm", "<f4", (3,)))
        props += [b"property float nx\n", b"property float ny\n", b"property float nz\n"]
    if rgb is not None:
        fields.append(("rgb", "u1", (3,)))
        props += [b"property uchar red\n", b"property uchar green\n", b"property uchar blue\n"]
    body = np.empty(len(pts), dtype=np.dtype(fields))  # packed: no padding between fields
    body["xyz"] = pts
    if nrm is not None:
        body["nrm"] = nrm
    if rgb is not None:
        body["rgb"] = rgb
    header = _HEADER_HEAD + b"element vertex %d\n" % len(pts) + b"".join(props) + _HEADER_TAIL
    with atomic_path(path, suffix=".ply") as tmp:
        with open(tmp, "wb") as f:
            f.write(header)
            f.write(body.view(np.uint8).data)  # not tofile(): its errors carry no errno


class _Element:
    def __init__(self, name: str, count: int):
        self.name = name
        self.count = count
        self.scalars: list[tuple[str, str]] = []  # (name, numpy type code without byte order)
        self.lists: list[tuple[str, str, str]] = []  # (name, count type, item type)

    def min_entry_bytes(self) -> int:
        """Bytes one entry takes at least in a binary file (every list empty)."""
        return sum(np.dtype(t).itemsize for _, t in self.scalars) + sum(np.dtype(c).itemsize for _, c, _ in self.lists)


def _read_header(path: str, f) -> tuple[str, list[_Element], int]:
    """(format, elements, offset of the body) from the open file ``f``."""
    buf = b""
    pos = 0
    lines: list[str] = []
    while True:
        nl = buf.find(b"\n", pos)
        if nl < 0:
            if len(buf) >= _MAX_HEADER:
                raise InputError(path, f"no end_header in the first {_MAX_HEADER} bytes")
            more = f.read(65536)
            if more:
                buf += more
                continue
            nl = len(buf)  # last line without a newline
            if pos >= nl:
                raise InputError(path, "truncated PLY header (no end_header)" if lines else "empty file, not a PLY")
        line = buf[pos:nl].rstrip(b"\r").decode("latin-1")
        pos = nl + 1
        if not lines:
            if line.strip() != "ply":
                raise InputError(path, "not a PLY file (no 'ply' magic line)")
            lines.append(line)
            continue
        if line.strip() == "end_header":
            break
        lines.append(line)
    body_offset = min(pos, len(buf))

    fmt = None
    elements: list[_Element] = []
    for number, line in enumerate(lines[1:], start=2):
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        key = tok[0]
        if key == "format":
            if len(tok) != 3 or tok[1] not in _FORMATS:
                raise InputError(path, f"PLY header line {number}: unsupported format {line.strip()[:60]!r}")
            if fmt is not None:
                raise InputError(path, f"PLY header line {number}: second format line")
            fmt = tok[1]
        elif key == "element":
            if len(tok) != 3 or not (tok[2].isascii() and tok[2].isdigit()):
                raise InputError(path, f"PLY header line {number}: malformed element {line.strip()[:60]!r}")
            elements.append(_Element(tok[1], int(tok[2])))
        elif key == "property":
            if not elements:
                raise InputError(path, f"PLY header line {number}: property before any element")
            el = elements[-1]
            if len(tok) == 3 and tok[1] in _TYPES:
                name = tok[2]
                if name in [n for n, _ in el.scalars] or name in [n for n, _, _ in el.lists]:
                    raise InputError(path, f"PLY header line {number}: duplicate property {name[:40]!r}")
                el.scalars.append((name, _TYPES[tok[1]]))
            elif len(tok) == 5 and tok[1] == "list" and tok[2] in _TYPES and tok[3] in _TYPES:
                if _TYPES[tok[2]][0] == "f":
                    raise InputError(path, f"PLY header line {number}: list count of type {tok[2]}")
                el.lists.append((tok[4], _TYPES[tok[2]], _TYPES[tok[3]]))
            else:
                raise InputError(path, f"PLY header line {number}: malformed property {line.strip()[:60]!r}")
        else:
            raise InputError(path, f"PLY header line {number}: unknown keyword {key[:30]!r}")
    if fmt is None:
        raise InputError(path, "PLY header has no format line")
    return fmt, elements, body_offset


def read_ply(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(path, "no such PLY file")
    try:
        with open(path, "rb") as f:
            fmt, elements, offset = _read_header(path, f)
            size = os.fstat(f.fileno()).st_size
            names = [e.name for e in elements]
            if "vertex" not in names:
                raise InputError(path, "PLY has no vertex element")
            vi = names.index("vertex")
            vertex = elements[vi]
            if vertex.lists:
                raise InputError(path, f"PLY vertex element has a list property ({vertex.lists[0][0][:40]!r})")
            have = {n for n, _ in vertex.scalars}
            missing = [c for c in "xyz" if c not in have]
            if missing:
                raise InputError(path, f"PLY vertex element lacks {'/'.join(missing)}")
            for e in elements[:vi]:
                if e.lists:
                    raise InputError(path, f"PLY element {e.name[:40]!r} before the vertices has a list property (unsupported)")
            data: dict[str, np.ndarray] | np.ndarray
            if fmt == "ascii":
                data = _ascii_vertices(path, f, offset, size, elements[:vi], vertex)
            else:
                data = _binary_vertices(path, f, _FORMATS[fmt], offset, size, elements, vi)
    except OSError as e:
        raise InputError(path, f"cannot read PLY ({e.strerror or type(e).__name__})") from None
    except (ValueError, OverflowError, MemoryError) as e:  # a last guard: this reads untrusted files
        raise InputError(path, f"cannot read PLY ({type(e).__name__}: {str(e)[:80]})") from None

    n = vertex.count
    with np.errstate(all="ignore"):  # double -> float32 overflow, NaN colours: no warnings
        pts = np.empty((n, 3), np.float32)
        for i, c in enumerate("xyz"):
            pts[:, i] = data[c]
        colors = None
        if {"red", "green", "blue"} <= have:
            colors = np.empty((n, 3), np.uint8)
            for i, c in enumerate(("red", "green", "blue")):
                v = data[c]
                if v.dtype.kind == "f":
                    v = np.clip(np.nan_to_num(v), 0, 255)
                colors[:, i] = v.astype(np.uint8)
    return pts, colors


def _binary_vertices(path: str, f, order: str, offset: int, size: int, elements: list[_Element], vi: int) -> np.ndarray:
    vertex = elements[vi]
    before = sum(e.count * e.min_entry_bytes() for e in elements[:vi])
    dtype = np.dtype([(n, order + t) for n, t in vertex.scalars])
    need = vertex.count * dtype.itemsize
    if offset + before + need > size:
        raise InputError(
            path,
            f"truncated PLY: header declares {vertex.count} vertices ({need} bytes) but the file holds {max(size - offset - before, 0)} bytes for them",
        )
    after = sum(e.count * e.min_entry_bytes() for e in elements[vi + 1:])
    if offset + before + need + after > size:
        raise InputError(path, f"truncated PLY: the elements after the vertices need at least {after} bytes, the file ends before")
    f.seek(offset + before)
    raw = f.read(need)
    if len(raw) != need:
        raise InputError(path, "truncated PLY: the file ended while reading the vertices")
    return np.frombuffer(raw, dtype=dtype, count=vertex.count)


def _ascii_vertices(path: str, f, offset: int, size: int, before: list[_Element], vertex: _Element) -> dict[str, np.ndarray]:
    skip = sum(e.count * len(e.scalars) for e in before)
    per = len(vertex.scalars)
    need = vertex.count * per
    # Every value takes at least one character and one separator (the last may have none).
    if 2 * (skip + need) - 1 > size - offset:
        raise InputError(path, f"truncated PLY: header declares {vertex.count} vertices, the file is too short for them")
    f.seek(offset)
    text = f.read()
    tokens = text.split(None, skip + need)  # stops splitting after the vertices
    if len(tokens) < skip + need:
        raise InputError(path, f"truncated PLY: {vertex.count} vertices declared, values for {max(len(tokens) - skip, 0) // max(per, 1)} found")
    values = tokens[skip: skip + need]
    data: dict[str, np.ndarray] = {}
    for i, (name, t) in enumerate(vertex.scalars):
        col = values[i::per]
        try:
            if t[0] == "f":
                data[name] = np.array(list(map(float, col)), dtype=np.float64).reshape(-1)
            else:
                try:
                    data[name] = np.array(list(map(int, col)), dtype=np.int64).reshape(-1)
                except ValueError:  # "1.0" or "nan" for an integer property
                    data[name] = np.array(list(map(float, col)), dtype=np.float64).reshape(-1)
        except (ValueError, OverflowError) as e:
            raise InputError(path, f"malformed ASCII PLY value for {name[:40]!r} ({str(e)[:60]})") from None
    return data
