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

# Pixel-source pairs per block: bounds the temporaries (about 20 float64 arrays of
# this many elements, ~40 MB) whatever the map size, and keeps them near cache size.
BLOCK_ELEMENTS = 1 << 18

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
    back = np.stack([pixel_transform(cam, ref_camera) for cam, _ in sources])  # [S,3,4]
    fwd_rot = np.ascontiguousarray(fwd[:, :, :3].reshape(3 * n_src, 3))
    fwd_t = fwd[:, :, 3].reshape(3 * n_src, 1)
    back_rot = np.ascontiguousarray(back[:, :, :3])
    back_t = back[:, :, 3:]
    tol_rel = np.float32(rel_depth)
    block = max(1, BLOCK_ELEMENTS // n_src)
    for lo in range(0, n, block):
        hi = min(n, lo + block)
        m = hi - lo
        xb = np.asarray(x[lo:hi], dtype=np.float64)
        yb = np.asarray(y[lo:hi], dtype=np.float64)
        d32 = np.asarray(depth[lo:hi], dtype=np.float32)
        ray = np.empty((3, m))
        ray[0], ray[1], ray[2] = xb, yb, 1.0
        # Into every source at once: one matrix product for all S sources.
        h = fwd_rot @ ray
        h *= d32.astype(np.float64)
        h += fwd_t
        h = h.reshape(n_src, 3, m)
        uv1 = np.empty((n_src, 3, m))
        np.divide(h[:, 0], h[:, 2], out=uv1[:, 0])
        np.divide(h[:, 1], h[:, 2], out=uv1[:, 1])
        uv1[:, 2] = 1.0
        sampled = np.empty((n_src, 1, m))
        for s, (_, src_depth) in enumerate(sources):
            sampled[s, 0] = remap_flat(src_depth, uv1[s, 0].astype(np.float32), uv1[s, 1].astype(np.float32))
        # ...and back into the reference with the sampled source depths.
        q = np.matmul(back_rot, uv1)
        q *= sampled
        q += back_t
        z = q[:, 2]
        xr = (q[:, 0] / z).astype(np.float32)
        yr = (q[:, 1] / z).astype(np.float32)
        zr = z.astype(np.float32)
        dist = np.sqrt((xr - xb) ** 2 + (yr - yb) ** 2)
        rel = np.abs(zr - d32) / d32
        ok = (dist < reproj) & (rel < tol_rel)
        counts[lo:hi] = ok.sum(axis=0, dtype=np.int32)
        if sums is not None:
            acc = sums[lo:hi]
            # Source by source, in order: the float32 sum is then the reference's exactly.
            for s in range(n_src):
                acc += np.where(ok[s], zr[s], np.float32(0))
    return counts, sums


def backproject(camera: Camera, x: np.ndarray, y: np.ndarray, depth: np.ndarray) -> np.ndarray:
    K, E = _f32_factors(camera)
    k_inv = np.eye(4)
    k_inv[:3, :3] = np.linalg.inv(K).astype(np.float64)
    e_inv = np.linalg.inv(E).astype(np.float64)
    d = np.asarray(depth, dtype=np.float64)
    pix = np.stack([np.asarray(x, np.float64) * d, np.asarray(y, np.float64) * d, d, np.ones_like(d)])
    # Two steps (camera, then world), as the reference applies them.
    return (e_inv @ (k_inv @ pix))[:3].T
