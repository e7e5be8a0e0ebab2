"""Reprojection between depth-map cameras and the multi-view geometric consistency check.

A reference pixel ``(x, y)`` with depth ``d`` is projected into a source view, the
source depth map is sampled there (bilinear, ``cv2.remap``), the sampled source
point is projected back into the reference, and the pixel is *consistent* with
that source when

    sqrt((x' - x)^2 + (y' - y)^2) < reproj    and    |d' - d| / d < rel_depth

with ``(x', y')`` the reprojected pixel and ``d'`` its depth in the reference.

Conventions (those of MVSNet_pytorch's ``eval.py``, which the golden cloud comes
from):

* pixel ``(x, y)`` is the point ``(x, y)`` of the image plane of the camera whose
  ``K`` belongs to the depth map (no half-pixel shift); ``cv2.remap`` uses the same
  convention for sampling;
* camera matrices are rounded to float32 and inverted/composed in float32, as the
  reference reads them, then applied to the pixels in float64;
* the source depth is sampled with ``cv2.remap(INTER_LINEAR)`` and a zero border, at
  the float32-rounded source coordinates;
* the reprojected depth and pixel are rounded to float32 before the tests; the
  relative depth test is done in float32.

What is exact and what is not. The float64 geometry is arranged for speed (one
composed 3x4 matrix per direction and source, applied to ``[x, y, 1, 1/d]`` and
``[h0, h1, h2, h2/d_src]``), so its float64 values differ from the reference's in
the last bits; the values rounded to float32 (the sampling coordinates, x', y', d')
are the reference's except when a float64 value lies within those last bits of a
float32 rounding boundary, which did not happen on the golden temple cloud (18,744
points, identical to the last bit) nor on the tests' and the bench's clouds
(identical to ``tests/naive_fusion.py``). Given those float32 values, the two tests decide
exactly as the reference's: the reprojection error is computed in float32 and
trusted only outside 1e-5 of the threshold (the reference's float64 test is redone
inside), and ``|d' - d| < T`` uses the float32 ``T`` with ``fl32(a / d) < tol``
exactly when ``a < T``. A zero depth sample (outside the source image) never counts;
the reference counts it only if the source camera centre itself reprojects onto the
pixel within tolerance, which needs a scene point at the source camera.

Public functions (plain NumPy):

``prepare_depth(depth) -> float32 [H,W]``
    A depth map ready to be sampled as a source: contiguous float32, non-finite
    values turned into NaN so that any bilinear sample touching one fails the test.

``check_consistency(ref_camera, x, y, depth, sources, reproj, rel_depth, *, want_sum=True,
        workspace=None) -> (counts int32 [N], depth_sum float32 [N] | None)``
    For N reference pixels, how many of ``sources`` (a sequence of
    ``(Camera, prepared depth map)``) each is consistent with, and the sum (in source
    order, float32) of the reprojected depths over the consistent sources.
    ``workspace`` (a :class:`Workspace`, one per thread) lends it its work arrays.

``backproject(camera, x, y, depth) -> float64 [N,3]``
    World coordinates of pixels ``(x, y)`` at ``depth``.
"""
from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from pvamvs.core.camera import Camera

# Pixel-source pairs per chunk: a chunk of CHUNK // S pixels is checked against all
# S sources at once, in [S, m] arrays. Few NumPy calls per pair are what let two
# fusion threads run at once (with 12k pixels against one source at a time, a second
# thread only added GIL contention); about 90 bytes of work arrays per pair (24 MB).
CHUNK = 262144

# cv2.remap refuses maps with a side >= SHRT_MAX; flat pixel lists are sampled in
# rows of at most this width (one row per call: OpenCV parallelises a multi-row
# remap on its own threads, which then compete with the fusion threads).
_REMAP_ROW = 32000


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


def _transforms(ref: Camera, cams: Sequence[Camera]) -> tuple[np.ndarray, np.ndarray]:
    """``[pixel_transform(ref, c) for c in cams]`` and ``[pixel_transform(c, ref) ...]``
    stacked, [S,3,4] each: the same products, each camera's inverses taken once."""
    S = len(cams)
    K_r, E_r = _f32_factors(ref)
    Ks = np.stack([c.K for c in cams]).astype(np.float32)
    Es = np.stack([c.extrinsic for c in cams]).astype(np.float32)
    k_inv_r = np.eye(4)
    k_inv_r[:3, :3] = np.linalg.inv(K_r).astype(np.float64)
    e_inv_r = np.linalg.inv(E_r)
    k_inv_s = np.zeros((S, 4, 4))
    k_inv_s[:, 3, 3] = 1.0
    k_inv_s[:, :3, :3] = np.linalg.inv(Ks)
    e_inv_s = np.linalg.inv(Es)
    k_r = np.eye(4)
    k_r[:3, :3] = K_r
    fwd = np.empty((S, 3, 4))
    back = np.empty((S, 3, 4))
    k_s = np.eye(4)
    for s in range(S):
        k_s[:3, :3] = Ks[s]
        fwd[s] = (k_s @ (Es[s] @ e_inv_r).astype(np.float64) @ k_inv_r)[:3]
        back[s] = (k_r @ (E_r @ e_inv_s[s]).astype(np.float64) @ k_inv_s[s])[:3]
    return fwd, back


def _rel_threshold(d32: np.ndarray, rel_depth: float, work: dict | None = None) -> np.ndarray | None:
    """float32 ``T`` with ``fl32(a / d) < tol  <=>  a < T`` for every float32 ``a >= 0``
    (``tol = float32(rel_depth)``), i.e. the reference's relative-depth test as one
    comparison; ``None`` where the depths or ``tol`` are outside the range it is exact on.

    ``fl32(a / d)`` reaches ``tol`` once ``a / d`` passes the midpoint ``mid`` between
    ``tol`` and the float32 below it (at ``mid`` itself the tie goes to the even one), so
    ``T`` is the first float32 at or above ``mid * d`` -- a product of 25 and 24 bits,
    exact in float64. With ``work`` (``Workspace.views``), the result and the scratch are its arrays.
    """
    tol = np.float32(rel_depth)
    if not (1e-30 < tol < 1e3) or d32.size == 0:
        return None
    if not (np.all(d32 > np.float32(1e-30)) and np.all(d32 < np.float32(1e30))):
        return None  # also catches NaN
    below = np.nextafter(tol, np.float32(0))
    mid = (np.float64(below) + np.float64(tol)) / 2
    m = d32.shape[0]
    if work is None:
        p, t, up, tie = np.empty(m), np.empty(m, np.float32), np.empty(m, bool), np.empty(m, bool)
    else:
        p, t, (up, tie) = work["w"].reshape(-1)[:m], work["thr"], (a.reshape(-1)[:m] for a in work["ok"])
    np.multiply(d32, mid, out=p, dtype=np.float64)
    t[...] = p
    np.less(t, p, out=up)
    if int(tol.view(np.int32)) & 1:  # odd tol: a tie rounds down to `below`, a == p fails
        np.equal(t, p, out=tie)
        up |= tie
    t.view(np.int32)[...] += up  # the next float32 up (t > 0)
    return t


class Workspace:
    """Work arrays for :func:`check_consistency`: room for ``size`` pixel-source pairs
    (a chunk of ``size // S`` pixels against all S sources at once).

    One call allocates its own; a caller that checks many views passes one in (one per
    thread), so that the arrays are allocated once: fresh multi-megabyte arrays per view
    cost a page fault per 4 KiB, which took a fifth of fusion's time.
    """

    def __init__(self, size: int = CHUNK):
        c = self.size = int(size)
        self.h = np.empty(4 * c)  # per pair [h0, h1, h2, k], then q's rows
        self.q = np.empty(3 * c)
        self.w = np.empty(c)
        self.f32 = [np.empty(c, np.float32) for _ in range(6)]
        self.ok = [np.empty(c, bool) for _ in range(2)]
        self.r = np.empty(4 * c)  # [x, y, 1, 1/d] of the chunk's pixels
        self.xy64 = np.empty(2 * c)
        self.xyd32 = np.empty(3 * c, np.float32)
        self.thr = np.empty(c, np.float32)  # the chunk's relative-depth thresholds
        self.count = np.empty(c, np.int32)

    def views(self, n_src: int, m: int) -> dict:
        """The arrays shaped for ``n_src`` sources and ``m`` pixels (``n_src * m <= size``)."""
        sm = n_src * m
        return {
            "h": self.h[: 4 * sm].reshape(n_src, 4, m),
            "q": self.q[: 3 * sm].reshape(n_src, 3, m),
            "w": self.w[:sm].reshape(n_src, m),
            "f32": [a[:sm].reshape(n_src, m) for a in self.f32],
            "ok": [a[:sm].reshape(n_src, m) for a in self.ok],
            "r": self.r[: 4 * m].reshape(4, m),
            "xy64": self.xy64[: 2 * m].reshape(2, m),
            "xyd32": self.xyd32[: 3 * m].reshape(3, m),
            "thr": self.thr[:m],
            "count": self.count[:m],
        }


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
    workspace: Workspace | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    n = int(np.shape(x)[0])
    counts = np.zeros(n, np.int32)
    sums = np.zeros(n, np.float32) if want_sum else None
    if n == 0 or len(sources) == 0:
        return counts, sums
    fwd, back = _transforms(ref_camera, [cam for cam, _ in sources])
    maps = [d for _, d in sources]
    n_src = len(sources)
    xs, ys, ds = np.asarray(x), np.asarray(y), np.asarray(depth)
    tol_px2 = float(reproj) ** 2
    ws = workspace if workspace is not None else Workspace(n_src * min(n, max(1, CHUNK // n_src)))
    per = ws.size // n_src  # pixels per chunk
    if per < 1:
        raise ValueError(f"a workspace of {ws.size} pixel-source pairs cannot hold one pixel against {n_src} sources")
    chunk = -(-n // -(-n // per))  # equal chunks of at most `per`
    # Pairs that miss the source (zero or NaN samples) become inf/NaN and fail the
    # tests, silently.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for lo in range(0, n, chunk):
            hi = min(n, lo + chunk)
            wk = ws.views(n_src, hi - lo)
            x64, y64 = wk["xy64"]
            x32, y32, d32 = wk["xyd32"]
            x64[...], y64[...], d32[...] = xs[lo:hi], ys[lo:hi], ds[lo:hi]
            x32[...], y32[...] = x64, y64
            # The float32 reprojection test needs pixel coordinates exact in float32.
            band = 1e-30 < tol_px2 < 1e30 and np.array_equal(x32, x64) and np.array_equal(y32, y64)
            thr = _rel_threshold(d32, rel_depth, wk)
            # [x, y, 1, 1/d]: the reference's [x d, y d, d, 1] divided by d, for every source.
            r = wk["r"]
            r[0] = x32
            r[1] = y32
            r[2] = 1.0
            np.divide(1.0, d32, out=r[3], dtype=np.float64)
            _check_sources(
                fwd, back, maps, r, x64, y64, x32, y32, d32, thr, float(reproj), band, np.float32(rel_depth),
                counts[lo:hi], None if sums is None else sums[lo:hi], wk,
            )  # fmt: skip
    return counts, sums


def _check_sources(fwd, back, maps, r, x64, y64, x32, y32, d32, thr, reproj, band, tol_rel, counts, sums, wk):
    """Every source against one chunk of reference pixels (``r`` = their [x, y, 1, 1/d]);
    the arrays are [S, m], so that each NumPy call covers all S sources (few calls per
    pixel is what lets two fusion threads run at once)."""
    tol_px2 = reproj * reproj
    h, q = wk["h"], wk["q"]
    u32, v32, ds, dp, e, t = wk["f32"]
    ok, ok2 = wk["ok"]
    m = x32.shape[0]
    px2_lo, px2_hi = np.float32(tol_px2 * (1 - 1e-5)), np.float32(tol_px2 * (1 + 1e-5))
    k = h[:, 3]
    # The float64 element-wise steps run through OpenCV: the same IEEE results
    # (round to nearest, inf/NaN on zero divisors) as NumPy's, 1.5-2x faster where
    # NumPy casts float64 to float32 or mixes the two. Coordinates are one float64
    # division rounded to float32, as the reference's (no reciprocal-then-multiply:
    # one pass fewer over the float64 arrays, and one rounding fewer).
    # h[:, :3] = (d_src / d) [u, v, 1]; the float32 (u, v) are the reference's.
    np.matmul(fwd, r, out=h[:, :3])
    cv2.divide(h[:, 0], h[:, 2], dst=u32, dtype=cv2.CV_32F)
    cv2.divide(h[:, 1], h[:, 2], dst=v32, dtype=cv2.CV_32F)
    for s, src in enumerate(maps):
        for a in range(0, m, _REMAP_ROW):
            b = min(m, a + _REMAP_ROW)
            cv2.remap(src, u32[s, a:b].reshape(1, -1), v32[s, a:b].reshape(1, -1), cv2.INTER_LINEAR, dst=ds[s, a:b].reshape(1, -1))
    # The reference goes back from [u ds, v ds, ds, 1] = (ds / h2) [h0, h1, h2, k]
    # with k = h2 / ds, so q = back @ [h0, h1, h2, k] = k d' [x', y', 1].
    cv2.divide(h[:, 2], ds, dst=k, dtype=cv2.CV_64F)
    np.matmul(back, h, out=q)
    # x', y' and d' rounded to float32 before the tests, as the reference does.
    cv2.divide(q[:, 0], q[:, 2], dst=u32, dtype=cv2.CV_32F)
    cv2.divide(q[:, 1], q[:, 2], dst=v32, dtype=cv2.CV_32F)
    cv2.divide(q[:, 2], k, dst=dp, dtype=cv2.CV_32F)
    # The reference's test is sqrt(e) < reproj with e in float64 from the float32
    # x', y'; away from the threshold, e < reproj**2 decides the same.
    if band:
        # e in float32: within 4 float32 roundings (2.4e-7) of the float64 value,
        # so its decision is the reference's except within 1e-5 of the threshold,
        # where the reference's test is redone.
        np.subtract(u32, x32, out=e)
        e *= e
        np.subtract(v32, y32, out=t)
        t *= t
        e += t
        np.less(e, px2_lo, out=ok)
        np.less(e, px2_hi, out=ok2)
        if np.count_nonzero(ok2) != np.count_nonzero(ok):
            si, i = np.nonzero(ok2 & ~ok)
            ok[si, i] = np.sqrt((u32[si, i] - x64[i]) ** 2 + (v32[si, i] - y64[i]) ** 2) < reproj
    else:
        np.less(np.sqrt((u32 - x64) ** 2 + (v32 - y64) ** 2), reproj, out=ok)
    # |d' - d| in float32 as the reference, then one comparison with the exact
    # threshold (or the reference's division where it has none).
    np.subtract(dp, d32, out=t)
    np.abs(t, out=t)
    if thr is not None:
        np.less(t, thr, out=ok2)
    else:
        t /= d32
        np.less(t, tol_rel, out=ok2)
    ok &= ok2
    cnt = wk["count"]
    np.add.reduce(ok, axis=0, dtype=np.int32, out=cnt)
    counts += cnt
    if sums is not None:
        # In source order, in float32, as the reference sums.
        # As 1 x m rows: OpenCV 5 reads a 1-D array of up to 512 values as one
        # pixel with that many channels, which a mask cannot have.
        mask = ok.view(np.uint8)
        row = sums.reshape(1, -1)
        for s in range(len(maps)):
            cv2.add(row, dp[s].reshape(1, -1), dst=row, mask=mask[s].reshape(1, -1))


def backproject(camera: Camera, x: np.ndarray, y: np.ndarray, depth: np.ndarray) -> np.ndarray:
    K, E = _f32_factors(camera)
    k_inv = np.eye(4)
    k_inv[:3, :3] = np.linalg.inv(K).astype(np.float64)
    e_inv = np.linalg.inv(E).astype(np.float64)
    x, y, depth = np.asarray(x), np.asarray(y), np.asarray(depth)
    n = depth.shape[0]
    out = np.empty((n, 3))
    # Two steps (camera, then world), as the reference applies them; in blocks that
    # keep OpenBLAS single-threaded and the temporaries small.
    step = 8192
    pix = np.empty((4, min(n, step)))
    for lo in range(0, n, step):
        hi = min(n, lo + step)
        p = pix[:, : hi - lo]
        p[2] = depth[lo:hi]
        np.multiply(x[lo:hi], p[2], out=p[0])
        np.multiply(y[lo:hi], p[2], out=p[1])
        p[3] = 1.0
        out[lo:hi] = (e_inv @ (k_inv @ p))[:3].T
    return out
