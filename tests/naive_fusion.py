"""The fusion rule written the straightforward way: one reference view at a time, one
source at a time, every pixel of the map, float64 matrix products with per-pair
matrix inverses -- the shape of MVSNet_pytorch's ``eval.py``.

It is the oracle the tests hold ``filter_fuse.fuse_depth_maps`` to and the baseline of
``bench/bench_fusion.py``; nothing else should use it.

``naive_fuse(cameras, depths, confs, pairs, conf=0.9, min_views=3, reproj=1.0,
rel_depth=0.01, max_sources=None) -> (points float32 [M,3], final masks dict[int, bool [h,w]])``
"""
from __future__ import annotations

from typing import Mapping, Sequence

import cv2
import numpy as np

from pvamvs.core.camera import Camera


def _reproject(depth_ref, K_ref, E_ref, depth_src, K_src, E_src):
    h, w = depth_ref.shape
    xs, ys = np.meshgrid(np.arange(w), np.arange(h))
    xs, ys = xs.ravel(), ys.ravel()
    pix = np.vstack([xs, ys, np.ones_like(xs)])
    pts_ref = np.linalg.inv(K_ref) @ (pix * depth_ref.ravel())
    pts_src = (E_src @ np.linalg.inv(E_ref)) @ np.vstack([pts_ref, np.ones_like(xs)])
    proj = K_src @ pts_src[:3]
    uv = proj[:2] / proj[2:3]
    u = uv[0].reshape(h, w).astype(np.float32)
    v = uv[1].reshape(h, w).astype(np.float32)
    sampled = cv2.remap(depth_src, u, v, interpolation=cv2.INTER_LINEAR)
    back_src = np.linalg.inv(K_src) @ (np.vstack([uv, np.ones_like(xs)]) * sampled.ravel())
    back_ref = (E_ref @ np.linalg.inv(E_src)) @ np.vstack([back_src, np.ones_like(xs)])
    depth_back = back_ref[2].reshape(h, w).astype(np.float32)
    proj_ref = K_ref @ back_ref[:3]
    x_back = (proj_ref[0] / proj_ref[2]).reshape(h, w).astype(np.float32)
    y_back = (proj_ref[1] / proj_ref[2]).reshape(h, w).astype(np.float32)
    return depth_back, x_back, y_back


def naive_fuse(
    cameras: Mapping[int, Camera],
    depths: Mapping[int, np.ndarray],
    confs: Mapping[int, np.ndarray],
    pairs: Mapping[int, Sequence[int]],
    conf: float = 0.9,
    min_views: int = 3,
    reproj: float = 1.0,
    rel_depth: float = 0.01,
    max_sources: int | None = None,
) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    points = []
    finals = {}
    for ref, srcs in pairs.items():
        if ref not in depths:
            continue
        K_r = cameras[ref].K.astype(np.float32)
        E_r = cameras[ref].extrinsic.astype(np.float32)
        d_ref = np.asarray(depths[ref], np.float32)
        h, w = d_ref.shape
        xs, ys = np.meshgrid(np.arange(w), np.arange(h))
        srcs = [s for s in srcs if s != ref and s in depths]
        if max_sources is not None:
            srcs = srcs[:max_sources]
        count = np.zeros((h, w), np.int32)
        total = np.zeros((h, w), np.float32)
        for s in srcs:
            d_src = np.asarray(depths[s], np.float32).copy()
            d_src[~np.isfinite(d_src)] = np.nan
            depth_back, x_back, y_back = _reproject(
                d_ref, K_r, E_r, d_src, cameras[s].K.astype(np.float32), cameras[s].extrinsic.astype(np.float32)
            )
            dist = np.sqrt((x_back - xs) ** 2 + (y_back - ys) ** 2)
            rel = np.abs(depth_back - d_ref) / d_ref
            ok = (dist < reproj) & (rel < np.float32(rel_depth))
            count += ok
            total += np.where(ok, depth_back, np.float32(0))
        c = np.asarray(confs[ref], np.float32)
        final = (c > np.float32(conf)) & (count >= min_views) & np.isfinite(d_ref) & (d_ref > 0)
        finals[ref] = final
        fused = (total + d_ref) / (count + 1)
        x, y, d = xs[final], ys[final], fused[final]
        cam_pts = np.linalg.inv(K_r) @ (np.vstack([x, y, np.ones_like(x)]) * d)
        world = np.linalg.inv(E_r) @ np.vstack([cam_pts, np.ones_like(x)])
        points.append(world[:3].T.astype(np.float32))
    pts = np.concatenate(points) if points else np.zeros((0, 3), np.float32)
    return pts, finals
