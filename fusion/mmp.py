"""Multi-metric pyramid depth aggregation (MMP, PVA-MVSNet sec. 3.4).

API::

    mmp_aggregate(cameras, levels, pairs, options=None)
        -> (depths dict[int, float32 [h0,w0]], confs dict[int, float32 [h0,w0]],
            stats list[MMPViewStats])

* ``cameras: Mapping[int, Camera]`` -- the camera of each view's **level-0** depth
  map; level k's camera is it scaled by (w_k / w_0, h_k / h_0).
* ``levels: Sequence[(depths, confs)]`` -- level 0 (finest) first, each a pair of
  ``Mapping[int, ndarray]``; each coarser level smaller than the one before (about half:
  pva-infer rounds every level's image to multiples of 32).
* ``pairs`` -- source ids per reference, best first (``options.max_sources`` caps).

From the coarsest level to the finest, level k+1 (already refined) fills level k:
a level-k pixel takes the (upsampled) level-(k+1) depth and confidence when

* level k's confidence < ``eps_low`` (or its depth/confidence is not finite), and
* level k+1's confidence > ``eps_high``, and
* level k+1's depth passes the geometric check against the other views' level-(k+1)
  maps (``geometry.check_consistency`` with ``reproj``/``rel_depth`` in level-(k+1)
  pixels, consistent with >= ``min_views`` sources), as PVA-MVSNet's MMP uses the
  coarse level's own filter mask.

Thresholds left None come from the photometric threshold (``MMPOptions.for_threshold``;
``eps_high`` the threshold, ``eps_low`` 5/9 of it: PVA-MVSNet's 0.5 and 0.9 at 0.9,
which this function assumes when none was given).

Depth and confidence are both replaced. Upsampling is edge-aware bilinear (in the
pixel-index convention of ``Camera.scaled``): a level-k pixel is filled only when
the level-(k+1) pixels around it (those with non-zero bilinear weight) all passed
and their depths differ by at most ``edge_rel`` (0.05: a slope of a few pixels'
worth, not a depth edge). At a depth edge the pixel's own surface is unknown, so it
stays a hole: copying the nearest coarse depth there put points on the wrong
surface (34% depth errors in the synthetic test). The returned level 0 is
what fusion uses. Inputs are not modified.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from pvamvs.core.camera import Camera
from pvamvs.core.options import FINITE, NONNEG_INT, POSITIVE, POSITIVE_INT, check_options, option
from pvamvs.fusion.geometry import check_consistency, prepare_depth

LOW_SHARE = 0.5 / 0.9  # PVA-MVSNet's eps_low over its eps_high
DEFAULT_THRESHOLD = 0.9  # the photometric threshold assumed when a caller gives none


@dataclass(frozen=True)
class MMPOptions:
    eps_low: float | None = option(
        None, "MMP: replace level-k pixels with confidence < this (default: 5/9 of the photometric threshold, 0.5 at 0.9)", FINITE, flag="--mmp-low"
    )
    eps_high: float | None = option(
        None, "MMP: by level-k+1 pixels with confidence > this (default: the photometric threshold)", FINITE, flag="--mmp-high"
    )
    reproj: float = option(1.0, "MMP: reprojection error limit, map pixels", POSITIVE, cli=False)
    rel_depth: float = option(0.01, "MMP: relative depth difference limit", POSITIVE, cli=False)
    min_views: int = option(3, "MMP: consistent sources needed", NONNEG_INT, cli=False)
    max_sources: int | None = option(None, "MMP: sources checked per view", POSITIVE_INT, cli=False)
    edge_rel: float = option(0.05, "MMP: coarse neighbours differing in depth by more than this fraction straddle an edge", POSITIVE, flag="--mmp-edge-rel")

    def __post_init__(self) -> None:
        check_options(self)

    def for_threshold(self, conf: float) -> "MMPOptions":
        """The thresholds left None set from a model's photometric threshold
        ``conf``: PVA-MVSNet's 0.5 and 0.9 belong to a confidence whose fusion
        threshold is 0.9, so a model calibrated to another threshold scales them."""
        return dataclasses.replace(
            self,
            eps_low=LOW_SHARE * conf if self.eps_low is None else self.eps_low,
            eps_high=conf if self.eps_high is None else self.eps_high,
        )


class _Upsampling:
    """Where the pixels of a level-k map fall in the level-(k+1) map.

    Level-k pixel (X, Y) is point (X * wc / wf, Y * hc / hf) of the coarse map (the
    pixel-index convention of ``Camera.scaled``): its 2x2 coarse neighbours and their
    bilinear weights.
    """

    def __init__(self, fine: tuple[int, int], coarse: tuple[int, int]):
        self.hc, self.wc = coarse

        def axis(n_f: int, n_c: int):
            pos = np.arange(n_f, dtype=np.float64) * n_c / n_f
            lo = np.minimum(np.floor(pos).astype(np.int64), n_c - 1)
            hi = np.minimum(lo + 1, n_c - 1)
            return lo, hi, pos - lo

        self.y0, self.y1, self.ty = axis(fine[0], coarse[0])
        self.x0, self.x1, self.tx = axis(fine[1], coarse[1])

    def neighbourhood(self, fy: np.ndarray, fx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat coarse indices [4, N] of the bilinear neighbours and their weights [4, N]."""
        y0, y1, x0, x1 = self.y0[fy], self.y1[fy], self.x0[fx], self.x1[fx]
        ty, tx = self.ty[fy], self.tx[fx]
        w = self.wc
        idx = np.stack([y0 * w + x0, y0 * w + x1, y1 * w + x0, y1 * w + x1])
        wts = np.stack([(1 - ty) * (1 - tx), (1 - ty) * tx, ty * (1 - tx), ty * tx])
        return idx, wts

    @staticmethod
    def fill(idx, wts, accepted, cd, cc, edge_rel):
        """Values for level-k pixels from their accepted coarse neighbours.

        A pixel is filled only when every neighbour that carries weight was accepted
        and their depths differ by at most ``edge_rel`` (relative; more is taken for
        a depth edge); the value is then bilinear. At a depth edge the pixel's own
        surface is unknown -- any coarse value might belong to the other side -- so
        it is left alone. Returns (depths, confs, taken mask).
        """
        used = wts > 0
        d4 = cd.ravel()[idx]
        c4 = cc.ravel()[idx]
        ok = (accepted[idx] | ~used).all(axis=0)
        with np.errstate(invalid="ignore"):
            hi = np.where(used, d4, -np.inf).max(axis=0)
            lo = np.where(used, d4, np.inf).min(axis=0)
            take = ok & (hi - lo <= edge_rel * lo)
        d = (wts * np.where(used, d4, 0)).sum(axis=0)
        c = (wts * np.where(used, c4, 0)).sum(axis=0)
        return d[take].astype(np.float32), c[take].astype(np.float32), take


@dataclass
class MMPViewStats:
    """``candidates``: level-k holes whose level-(k+1) neighbours are all confident;
    ``replaced``: those filled (neighbours passed the check, no depth edge)."""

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

    opt = opt.for_threshold(DEFAULT_THRESHOLD)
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
            grid = _Upsampling(fd.shape, cd.shape)
            # NaN confidence or depth at level k is a hole too: "not >= eps_low".
            low = ~(fc >= eps_low) | ~np.isfinite(fd)
            good = (cc > eps_high) & np.isfinite(cd) & (cd > 0)
            # Candidates: holes whose every weighted coarse neighbour is confident.
            gy, gx = np.nonzero(low)
            idx, wts = grid.neighbourhood(gy, gx)
            cand = (good.ravel()[idx] | (wts == 0)).all(axis=0)
            fy, fx, idx, wts = gy[cand], gx[cand], idx[:, cand], wts[:, cand]
            n_need = int(cand.sum())
            replaced = 0
            if n_need:
                flat = np.unique(idx[wts > 0])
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
                accepted = np.zeros(cd.size, bool)
                accepted[flat[counts >= opt.min_views]] = True
                depth_new, conf_new, take = grid.fill(idx, wts, accepted, cd, cc, opt.edge_rel)
                fd[fy[take], fx[take]] = depth_new
                fc[fy[take], fx[take]] = conf_new
                replaced = int(take.sum())
            stats.append(MMPViewStats(level=k, view=ref, candidates=n_need, replaced=replaced))
        cur_d, cur_c = fine_d, fine_c
    return cur_d, cur_c, stats
