"""Multi-metric pyramid depth aggregation (MMP, PVA-MVSNet sec. 3.4).

API::

    mmp_aggregate(cameras, levels, pairs, options=None)
        -> (depths dict[int, float32 [h0,w0]], confs dict[int, float32 [h0,w0]],
            stats list[MMPViewStats])

* ``cameras: Mapping[int, Camera]`` -- the camera of each view's **level-0** depth
  map; level k's camera is it scaled by (w_k / w_0, h_k / h_0).
* ``levels: Sequence[(depths, confs)]`` -- level 0 (finest) first, each a pair of
  ``Mapping[int, ndarray]``; each coarser level half the size of the one before.
* ``pairs`` -- source ids per reference, best first (``options.max_sources`` caps).

From the coarsest level to the finest, level k+1 (already refined) fills level k:
a level-k pixel is replaced by its level-(k+1) pixel when

* level k's confidence < ``eps_low`` (or its depth/confidence is not finite), and
* level k+1's confidence > ``eps_high``, and
* level k+1's depth passes the geometric check against the other views' level-(k+1)
  maps (``geometry.check_consistency`` with ``reproj``/``rel_depth`` in level-(k+1)
  pixels, consistent with >= ``min_views`` sources), as PVA-MVSNet's MMP uses the
  coarse level's own filter mask.

Depth and confidence are both replaced. Upsampling is nearest (each level-k pixel
takes the level-(k+1) pixel it falls in): interpolating would invent depths across
depth edges that the check never saw. The returned level 0 is what fusion uses.
Inputs are not modified.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ..runtime.camera import Camera
from .geometry import check_consistency, prepare_depth
from .resample import nearest_index


@dataclass(frozen=True)
class MMPOptions:
    eps_low: float = 0.5
    eps_high: float = 0.9
    reproj: float = 1.0
    rel_depth: float = 0.01
    min_views: int = 3
    max_sources: int | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.eps_low) and np.isfinite(self.eps_high)):
            raise ValueError(f"eps_low/eps_high must be numbers, got {self.eps_low}, {self.eps_high}")
        if not self.reproj > 0 or not self.rel_depth > 0:
            raise ValueError(f"reproj and rel_depth must be > 0, got {self.reproj}, {self.rel_depth}")
        if self.min_views < 0:
            raise ValueError(f"min_views must be >= 0, got {self.min_views}")
        if self.max_sources is not None and self.max_sources < 1:
            raise ValueError(f"max_sources must be >= 1, got {self.max_sources}")


@dataclass
class MMPViewStats:
    """``candidates``: level-k pixels with low confidence under a confident level-(k+1)
    pixel; ``replaced``: those whose level-(k+1) depth passed the geometric check."""

    level: int
    view: int
    candidates: int
    replaced: int


def mmp_aggregate(
    cameras: Mapping[int, Camera],
    levels: Sequence[tuple[Mapping[int, np.ndarray], Mapping[int, np.ndarray]]],
    pairs: Mapping[int, Sequence[int]],
    options: MMPOptions | None = None,
) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray], list[MMPViewStats]]:
    opt = options or MMPOptions()
    if len(levels) == 0:
        raise ValueError("mmp_aggregate needs at least one level")
    base = levels[0][0]
    for v in base:
        if v not in cameras:
            raise ValueError(f"view {v} has a level-0 depth map but no camera")

    def level_maps(k: int) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
        d_k, c_k = levels[k]
        out_d, out_c = {}, {}
        for v, d in d_k.items():
            if v not in base:
                continue  # no level-0 map, hence no camera scale for it
            if v not in c_k:
                raise ValueError(f"level {k}, view {v}: depth map without confidence map")
            d = np.array(d, dtype=np.float32)
            c = np.array(c_k[v], dtype=np.float32)
            if d.ndim != 2 or d.shape != c.shape:
                raise ValueError(f"level {k}, view {v}: depth {d.shape} and confidence {c.shape} must be equal 2-D maps")
            out_d[v], out_c[v] = d, c
        return out_d, out_c

    def camera_at(v: int, shape: tuple[int, int]) -> Camera:
        h0, w0 = base[v].shape
        return cameras[v].scaled(shape[1] / w0, shape[0] / h0)

    eps_low, eps_high = np.float32(opt.eps_low), np.float32(opt.eps_high)
    stats: list[MMPViewStats] = []
    cur_d, cur_c = level_maps(len(levels) - 1)
    for k in range(len(levels) - 2, -1, -1):
        fine_d, fine_c = level_maps(k)
        coarse_cams = {v: camera_at(v, d.shape) for v, d in cur_d.items()}
        prepared: dict[int, np.ndarray] = {}
        for ref, listed in pairs.items():
            if ref not in fine_d or ref not in cur_d:
                continue
            fd, fc = fine_d[ref], fine_c[ref]
            cd, cc = cur_d[ref], cur_c[ref]
            iy = nearest_index(fd.shape[0], cd.shape[0])
            ix = nearest_index(fd.shape[1], cd.shape[1])
            # NaN confidence or depth at level k is a hole too: "not >= eps_low".
            low = ~(fc >= eps_low) | ~np.isfinite(fd)
            good = (cc > eps_high) & np.isfinite(cd) & (cd > 0)
            need = low & good[iy[:, None], ix[None, :]]
            n_need = int(need.sum())
            replaced = 0
            if n_need:
                fy, fx = np.nonzero(need)
                flat = np.unique(iy[fy] * cd.shape[1] + ix[fx])
                cy, cx = np.divmod(flat, cd.shape[1])
                srcs = [s for s in listed if s != ref]
                if opt.max_sources is not None:
                    srcs = srcs[: opt.max_sources]
                srcs = [s for s in srcs if s in cur_d]
                for s in srcs:
                    if s not in prepared:
                        prepared[s] = prepare_depth(cur_d[s])
                counts, _ = check_consistency(
                    coarse_cams[ref],
                    cx,
                    cy,
                    cd[cy, cx],
                    [(coarse_cams[s], prepared[s]) for s in srcs],
                    opt.reproj,
                    opt.rel_depth,
                    want_sum=False,
                )
                ok_coarse = np.zeros(cd.size, bool)
                ok_coarse[flat[counts >= opt.min_views]] = True
                take = ok_coarse.reshape(cd.shape)[iy[fy], ix[fx]]
                ty, tx = fy[take], fx[take]
                sy, sx = iy[ty], ix[tx]
                fd[ty, tx] = cd[sy, sx]
                fc[ty, tx] = cc[sy, sx]
                replaced = int(take.sum())
            stats.append(MMPViewStats(level=k, view=ref, candidates=n_need, replaced=replaced))
        cur_d, cur_c = fine_d, fine_c
    return cur_d, cur_c, stats
