"""Photometric + geometric filtering of depth maps and their fusion into one coloured cloud.

API (plain functions over NumPy arrays; ``pva-infer`` calls these)::

    fuse_depth_maps(cameras, depths, confs, images, pairs, options=None)
        -> (points float32 [M,3], colors uint8 [M,3], stats list[ViewStats])

* ``cameras: Mapping[int, Camera]`` -- the camera **of each depth map** (K at the
  map's resolution; ``map_camera`` makes it from the image camera).
* ``depths``/``confs: Mapping[int, ndarray]`` -- [h,w] depth and confidence per view
  (cast to float32). A view is a reference when it is a key of ``pairs`` and has a
  depth map; non-finite depths are dropped and counted, depths <= 0 mean "none".
* ``images`` -- ``Mapping[int, ndarray]``, a callable ``view_id -> ndarray`` (called
  once per view that yields points, so images can be loaded lazily), or ``None``
  (colours 0). [H,W,3] RGB float in [0,1] or uint8, covering the same field as the
  depth map at any resolution; see ``colors.sample_colors``.
* ``pairs: Mapping[int, Sequence[int]]`` -- source ids per reference, best first
  (pair.txt order). All of them are checked (``options.max_sources`` caps them);
  sources without a depth map are skipped and listed in the view's stats.

Rule, per reference pixel (MVSNet_pytorch's, which PVA-MVSNet also uses):

* photometric: confidence > ``conf``;
* geometric: consistent (``geometry.check_consistency``: reprojection < ``reproj``
  px, relative depth difference < ``rel_depth``) with >= ``min_views`` sources;
* fused depth = (reference depth + the consistent sources' reprojected depths) /
  (1 + their count); the point is that depth back-projected along the pixel's ray.

Only photometrically valid pixels go through the geometric check (the others can
never be kept); ``geo_all_pixels=True`` checks every pixel so that the stats' ``geo``
fraction and the masks are those of the reference's ``mask/*_geo.png``.

``upsample=f`` fuses maps bilinearly upsampled by ``f`` with the cameras scaled to
match (PVA-MVSNet fuses at twice the map size with halved thresholds: pass
``reproj=0.5, rel_depth=0.005`` too). ``voxel`` down-samples the cloud at the end.

Work is vectorised over pixels and over each view's sources, in blocks of bounded
size; only one reference image is held at a time. ``workers=N`` fuses N reference
views at once in threads (NumPy and OpenCV release the GIL; the output is the same,
in the same order); ``images``, when a callable, is then called from those threads.
"""
from __future__ import annotations

import queue
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence, Union

import numpy as np

from pvamvs.core.camera import Camera
from pvamvs.core.options import FINITE, NONNEG_INT, POSITIVE, POSITIVE_INT, check_options, option
from pvamvs.fusion.colors import sample_colors
from pvamvs.fusion.geometry import Workspace, backproject, check_consistency, prepare_depth
from pvamvs.fusion.resample import upsample_bilinear
from pvamvs.fusion.voxel import voxel_downsample

ImageSource = Union[Mapping[int, np.ndarray], Callable[[int], np.ndarray], None]


@dataclass(frozen=True)
class FusionOptions:
    conf: float = option(0.9, "photometric threshold: keep confidence > this", FINITE)
    min_views: int = option(3, "keep pixels consistent in >= this many sources", NONNEG_INT)
    reproj: float = option(1.0, "geometric check: reprojection error < this, map pixels", POSITIVE)
    rel_depth: float = option(0.01, "geometric check: relative depth difference < this", POSITIVE)
    max_sources: int | None = option(None, "check at most this many listed sources per view (default all)", POSITIVE_INT)
    upsample: int = option(1, "fuse maps upsampled by this factor (PVA-MVSNet: 2, with --reproj 0.5 --rel-depth 0.005)", POSITIVE_INT)
    voxel: float | None = option(None, "down-sample the cloud to one point per voxel of this size", POSITIVE)
    geo_all_pixels: bool = option(False, "run the geometric check on every pixel, not only photometric survivors", cli=False)
    keep_masks: bool = option(False, "keep each view's photo/geo/final masks in its stats", cli=False)
    workers: int = option(1, "reference views fused at once, in threads", POSITIVE_INT)

    def __post_init__(self) -> None:
        check_options(self)


@dataclass
class ViewStats:
    """Per reference view; fractions are of the view's ``pixels``."""

    view: int
    sources: list[int]
    missing_sources: list[int]
    pixels: int
    nonfinite_depth: int
    nonfinite_conf: int
    photo: float
    geo: float | None
    final: float
    points: int
    masks: dict[str, np.ndarray] | None = field(default=None, repr=False)

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "masks"}


def map_camera(image_camera: Camera, image_size: tuple[int, int], map_shape: tuple[int, int]) -> Camera:
    """The camera of a depth map of ``map_shape`` (h, w) made from an image of
    ``image_size`` (w, h): K's rows scaled by map_w / img_w and map_h / img_h."""
    return image_camera.scaled(map_shape[1] / image_size[0], map_shape[0] / image_size[1]).with_size((map_shape[1], map_shape[0]))


def _image_for(images: ImageSource, view: int) -> np.ndarray | None:
    if images is None:
        return None
    if callable(images):
        return images(view)
    return images[view]


def _as_map(a: np.ndarray, what: str, view: int) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{what} of view {view} must be a 2-D map, got shape {a.shape}")
    return a.astype(np.float32, copy=False)


def fuse_depth_maps(
    cameras: Mapping[int, Camera],
    depths: Mapping[int, np.ndarray],
    confs: Mapping[int, np.ndarray],
    images: ImageSource,
    pairs: Mapping[int, Sequence[int]],
    options: FusionOptions | None = None,
) -> tuple[np.ndarray, np.ndarray, list[ViewStats]]:
    opt = options or FusionOptions()
    f = int(opt.upsample)
    maps: dict[int, np.ndarray] = {}
    cams: dict[int, Camera] = {}
    for v, d in depths.items():
        d = _as_map(d, "depth", v)
        if v not in cameras:
            raise ValueError(f"view {v} has a depth map but no camera")
        cams[v] = cameras[v].scaled(f) if f > 1 else cameras[v]
        maps[v] = upsample_bilinear(d, f) if f > 1 else d
    refs = []
    for ref in pairs:
        if ref not in maps:
            continue
        if ref not in confs:
            raise ValueError(f"view {ref} has a depth map but no confidence map")
        c = np.asarray(confs[ref])
        if c.shape != np.shape(depths[ref]):
            raise ValueError(f"view {ref}: confidence {c.shape} and depth {np.shape(depths[ref])} differ in shape")
        refs.append(ref)
    # Every map that is some view's source, ready for sampling (done up front so that
    # worker threads only read shared data).
    needed = {s for r in refs for s in pairs[r] if s in maps and s != r}
    prepared = {v: prepare_depth(maps[v]) for v in needed}

    # One workspace per thread, reused view after view (see geometry.Workspace).
    spaces: queue.SimpleQueue = queue.SimpleQueue()
    for _ in range(max(1, min(opt.workers, len(refs)))):
        spaces.put(Workspace())

    def one_view(ref: int) -> tuple[np.ndarray, np.ndarray, ViewStats]:
        ws = spaces.get()
        try:
            return _fuse_view(ref, pairs[ref], maps, cams, prepared, confs[ref], images, opt, ws)
        finally:
            spaces.put(ws)

    if opt.workers > 1 and len(refs) > 1:
        with ThreadPoolExecutor(max_workers=opt.workers) as pool:
            results = list(pool.map(one_view, refs))
    else:
        results = [one_view(r) for r in refs]
    stats = [r[2] for r in results]
    points = np.concatenate([r[0] for r in results]) if results else np.zeros((0, 3), np.float32)
    colors = np.concatenate([r[1] for r in results]) if results else np.zeros((0, 3), np.uint8)
    if opt.voxel is not None:
        points, colors = voxel_downsample(points, colors, opt.voxel)
    return points, colors, stats


def _fuse_view(ref, listed, maps, cams, prepared, conf, images, opt, workspace):
    depth = maps[ref]
    conf = _as_map(conf, "confidence", ref)
    if opt.upsample > 1:
        conf = upsample_bilinear(conf, int(opt.upsample))
    listed = [s for s in listed if s != ref]
    if opt.max_sources is not None:
        listed = listed[: opt.max_sources]
    used = [s for s in listed if s in maps]
    missing = [s for s in listed if s not in maps]

    finite_d = np.isfinite(depth)
    finite_c = np.isfinite(conf)
    photo = finite_c & (conf > np.float32(opt.conf))
    valid = finite_d & (depth > 0)
    cand = valid if opt.geo_all_pixels else (valid & photo)
    # Row-major like np.nonzero, a few times faster on a 2-D mask.
    flat = np.flatnonzero(cand)
    ys = flat // depth.shape[1]
    xs = flat - ys * depth.shape[1]
    d_c = depth.reshape(-1)[flat]
    counts, sums = check_consistency(
        cams[ref], xs, ys, d_c, [(cams[s], prepared[s]) for s in used], opt.reproj, opt.rel_depth, workspace=workspace
    )
    geo_c = counts >= opt.min_views
    # The candidates are photometrically valid already unless all pixels were checked.
    keep = geo_c & photo.reshape(-1)[flat] if opt.geo_all_pixels else geo_c
    # One index list for the five gathers (boolean masks would scan `keep` five times).
    kept = np.flatnonzero(keep)
    # Float32 sum then a float64 division by the count, as the reference averages.
    fused = (sums.take(kept) + d_c.take(kept)) / (counts.take(kept).astype(np.int64) + 1)
    kx, ky = xs.take(kept), ys.take(kept)
    pts = backproject(cams[ref], kx, ky, fused).astype(np.float32)
    img = _image_for(images, ref) if len(pts) else None
    if img is not None:
        rgb = sample_colors(img, kx, ky, depth.shape)
    else:
        rgb = np.zeros((len(pts), 3), np.uint8)

    npx = depth.size
    masks = None
    if opt.keep_masks:
        geo_m = np.zeros(depth.shape, bool)
        geo_m[ys, xs] = geo_c
        final_m = np.zeros(depth.shape, bool)
        final_m[ky, kx] = True
        masks = {"photo": photo, "geo": geo_m, "final": final_m}
    stats = ViewStats(
        view=ref,
        sources=used,
        missing_sources=missing,
        pixels=npx,
        nonfinite_depth=int(npx - finite_d.sum()),
        nonfinite_conf=int(npx - finite_c.sum()),
        photo=float(photo.sum() / npx),
        geo=float(geo_c.sum() / npx) if opt.geo_all_pixels else None,
        final=float(keep.sum() / npx),
        points=int(len(pts)),
        masks=masks,
    )
    return pts, rgb, stats
