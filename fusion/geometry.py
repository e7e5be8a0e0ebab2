"""Reprojection between depth-map cameras and the multi-view geometric consistency check.

A reference pixel ``(x, y)`` with depth ``d`` is projected into a source view, the
source depth map is sampled there (bilinear, ``cv2.remap``), the sampled source
point is projected back into the reference, and the pixel is *consistent* with
that source when

    sqrt((x' - x)^2 + (y' - y)^2) < reproj    and    |d' - d| / d < rel_depth

with ``(x', y')`` the reprojected pixel and ``d'`` its depth in the reference.

Conventions (those of MVSNet_pytorch's ``eval.py``, which the golden cloud comes
from, so that this module reproduces it bit for bit):

* pixel ``(x, y)`` is the point ``(x, y)`` of the image plane of the camera whose
  ``K`` belongs to the depth map (no half-pixel shift); ``cv2.remap`` uses the same
  convention for sampling;
* camera matrices are rounded to float32 and inverted/composed in float32, as the
  reference reads them, then applied to the pixels in float64;
* the source depth is sampled with ``cv2.remap(INTER_LINEAR)`` and a zero border, at
  the float32-rounded source coordinates;
* the reprojected depth and pixel are rounded to float32 before the tests; the
  relative depth test is done in float32.

Public functions (plain NumPy):

``prepare_depth(depth) -> float32 [H,W]``
    A depth map ready to be sampled as a source: contiguous float32, non-finite
    values turned into NaN so that any bilinear sample touching one fails the test.

``check_consistency(ref_camera, x, y, depth, sources, reproj, rel_depth, *, want_sum=True)
        -> (counts int32 [N], depth_sum float32 [N] | None)``
    For N reference pixels, how many of ``sources`` (a sequence of
    ``(Camera, prepared depth map)``) each is consistent with, and the sum (in source
    order, float32) of the reprojected depths over the consistent sources.

``backproject(camera, x, y, depth) -> float64 [N,3]``
    World coordinates of pixels ``(x, y)`` at ``depth``.
"""
from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from ..runtime.camera import Camera

# Pixel-source pairs per block: bounds the temporaries (a dozen float64 arrays of
# this many elements, a few MB) whatever the map size; about the L2 size, where
# measured fastest (4x fewer or more elements: 10-50% slower).
BLOCK_ELEMENTS = 1 << 16

# cv2.remap refuses maps with a side >= SHRT_MAX; flat pixel lists are folded into
# rows of this width.
_REMAP_ROW = 8192


def _f32_factors(cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    return cam.K.astype(np.float32), cam.extrinsic.astype(np.float32)


def pixel_transform(ref: Camera, src: Camera) -> np.ndarray:
    """3x4 float64 ``T`` with ``T @ [x d, y d, d, 1] = d_src * [x_src, y_src, 1]``.

    Built from float32 factors (``inv(K_ref)``, ``E_src @ inv(E_ref)``, ``K_src``),
    the way the reference computes them; only the composition is float64.
    """
    K_r, E_r = _f32_factors(ref)
    K_s, E_s = _f32_factors(src)
    k_inv = np.eye(4)
    k_inv[:3, :3] = np.linalg.inv(K_r).astype(np.float64)
    rel = (E_s @ np.linalg.inv(E_r)).astype(np.float64)
    k_src = np.eye(4)
    k_src[:3, :3] = K_s.astype(np.float64)
    return (k_src @ rel @ k_inv)[:3]


def prepare_depth(depth: np.ndarray) -> np.ndarray:
    d = np.ascontiguousarray(depth, dtype=np.float32)
    bad = ~np.isfinite(d)
    if bad.any():
        d = d.copy()
        d[bad] = np.nan
    return d


def remap_flat(image: np.ndarray, u: np.ndarray, v: np.ndarray, border: int = cv2.BORDER_CONSTANT) -> np.ndarray:
    """Bilinear samples of ``image`` at float32 coordinates ``u``/``v`` (1-D, length N)."""
    n = u.shape[0]
    if n == 0:
        return np.empty((0,) + image.shape[2:], dtype=image.dtype)
    rows = -(-n // _REMAP_ROW)
    width = _REMAP_ROW if rows > 1 else n
    pad = rows * width - n
    if pad:
        u = np.concatenate([u, np.zeros(pad, np.float32)])
        v = np.concatenate([v, np.zeros(pad, np.float32)])
    out = cv2.remap(image, u.reshape(rows, width), v.reshape(rows, width), cv2.INTER_LINEAR, borderMode=border)
    return out.reshape((rows * width,) + image.shape[2:])[:n]


def check_consistency(
    ref_camera: Camera,
    x: np.ndarray,
    y: np.ndarray,
    depth: np.ndarray,
    sources: Sequence[tuple[Camera, np.ndarray]],
    reproj: float,
    rel_depth: float,
    *,
    want_sum: bool = True,
) -> tuple[np.ndarray, np.ndarray | None]:
    n = int(np.shape(x)[0])
    counts = np.zeros(n, np.int32)
    sums = np.zeros(n, np.float32) if want_sum else None
    n_src = len(sources)
    if n == 0 or n_src == 0:
        return counts, sums
    fwd = np.stack([pixel_transform(ref_camera, cam) for cam, _ in sources])  # [S,3,4]
    back = np.stack([pixel_transform(cam, ref_camera) for cam, _ in sources])
    tol_rel = np.float32(rel_depth)
    # sqrt(e) < reproj  <=>  e < reproj**2 (saves a pass over every pixel-source pair).
    tol_px2 = float(reproj) ** 2
    B = max(1, min(n, BLOCK_ELEMENTS // n_src))
    # Every work array is allocated once per call and reused by each block (fresh
    # arrays cost page faults); a view's last block uses their leading part.
    ray = np.empty((4, B))
    h, q, back_in = np.empty((n_src, 3, B)), np.empty((n_src, 3, B)), np.empty((n_src, 4, B))
    back_in[:, 3] = 1.0
    w, err, tmp = (np.empty((n_src, B)) for _ in range(3))
    u32, v32, d_src, zr, rel = (np.empty((n_src, B), np.float32) for _ in range(5))
    ok, ok2 = np.empty((n_src, B), bool), np.empty((n_src, B), bool)
    for lo in range(0, n, B):
        hi = min(n, lo + B)
        m = hi - lo
        xb = np.asarray(x[lo:hi], dtype=np.float64)
        yb = np.asarray(y[lo:hi], dtype=np.float64)
        d32 = np.asarray(depth[lo:hi], dtype=np.float32)
        r = ray[:, :m]
        r[2] = d32
        np.multiply(xb, r[2], out=r[0])
        np.multiply(yb, r[2], out=r[1])
        r[3] = 1.0
        hm, qm, bi = h[:, :, :m], q[:, :, :m], back_in[:, :, :m]
        wm, em, tm = w[:, :m], err[:, :m], tmp[:, :m]
        um, vm, dm, zm, rm = u32[:, :m], v32[:, :m], d_src[:, :m], zr[:, :m], rel[:, :m]
        okm, ok2m = ok[:, :m], ok2[:, :m]
        # h = d_src * [u, v, 1]: one stacked product, which NumPy runs as S small
        # ones; a single big one wakes OpenBLAS's threads, whose spinning then slows
        # everything else.
        np.matmul(fwd, r, out=hm)
        u, v, ds = bi[:, 0], bi[:, 1], bi[:, 2]
        # One division and two products instead of two divisions (the costliest
        # step); the float32 coordinates remap sees are the same.
        np.divide(1.0, hm[:, 2], out=wm)
        np.multiply(hm[:, 0], wm, out=u)
        np.multiply(hm[:, 1], wm, out=v)
        um[...] = u
        vm[...] = v
        for s, (_, src_depth) in enumerate(sources):
            dm[s] = remap_flat(src_depth, um[s], vm[s])
        ds[...] = dm
        # Back into the reference from [u ds, v ds, ds, 1]: q = d' * [x', y', 1].
        u *= ds
        v *= ds
        np.matmul(back, bi, out=qm)
        z = qm[:, 2]
        np.divide(1.0, z, out=wm)
        # x', y' and d' rounded to float32 before the tests, as the reference does.
        np.multiply(qm[:, 0], wm, out=um, casting="unsafe")
        np.multiply(qm[:, 1], wm, out=vm, casting="unsafe")
        zm[...] = z
        np.subtract(um, xb, out=em)
        em *= em
        np.subtract(vm, yb, out=tm)
        tm *= tm
        em += tm
        np.less(em, tol_px2, out=okm)
        np.subtract(zm, d32, out=rm)
        np.abs(rm, out=rm)
        rm /= d32
        np.less(rm, tol_rel, out=ok2m)
        okm &= ok2m
        counts[lo:hi] = okm.sum(axis=0, dtype=np.int32)
        if sums is not None:
            # NumPy reduces over the leading axis source by source, in order: the
            # float32 sum is the reference's exactly.
            np.logical_not(okm, out=ok2m)
            np.copyto(zm, 0, where=ok2m)
            np.add.reduce(zm, axis=0, out=sums[lo:hi])
    return counts, sums


def backproject(camera: Camera, x: np.ndarray, y: np.ndarray, depth: np.ndarray) -> np.ndarray:
    K, E = _f32_factors(camera)
    k_inv = np.eye(4)
    k_inv[:3, :3] = np.linalg.inv(K).astype(np.float64)
    e_inv = np.linalg.inv(E).astype(np.float64)
    d = np.asarray(depth, dtype=np.float64)
    pix = np.stack([np.asarray(x, np.float64) * d, np.asarray(y, np.float64) * d, d, np.ones_like(d)])
    out = np.empty((4, d.shape[0]))
    # Two steps (camera, then world), as the reference applies them; in blocks that
    # keep OpenBLAS single-threaded (see check_consistency).
    step = 8192
    for lo in range(0, d.shape[0], step):
        out[:, lo : lo + step] = e_inv @ (k_inv @ pix[:, lo : lo + step])
    return out[:3].T
