"""Whole-scene inference: scene -> per-view inputs -> network -> depth maps on disk.

Source rule: each reference uses the first N-1 sources of its pair list. A
view with fewer (but at least one) repeats its sources in order to fill the
N-1 slots; a view with none is skipped. Both are reported in the summary.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .atomic import write_bytes_atomic
from .cam_writer import write_cam
from .errors import InputError
from .hypotheses import depth_hypotheses
from .images import load_image
from .onnx_model import DepthModel
from .pfm import write_pfm
from .progress import Progress
from .pyramid import level_image
from .scene import Scene


@dataclass
class InferOptions:
    levels: int = 1
    depth_sampling: str | None = None  # None: the model's pva.depth_sampling
    interval_scale: float = 1.0
    depth_range: tuple[float, float] | None = None
    overwrite: bool = False


@dataclass
class ViewRecord:
    ref: int
    sources: list[int]
    seconds: float
    depth_range: tuple[float, float]
    note: str = ""


@dataclass
class SceneResult:
    out_dir: str
    views: list[ViewRecord] = field(default_factory=list)
    skipped: dict[int, str] = field(default_factory=dict)
    # level -> ref -> (depth, confidence, camera at depth-map resolution)
    maps: dict = field(default_factory=dict)


def select_sources(pairs: list[int], num: int) -> tuple[list[int], str]:
    """The first ``num`` sources; fewer are cycled (see module docstring)."""
    if not pairs:
        return [], "no source views"
    if len(pairs) >= num:
        return pairs[:num], ""
    chosen = [pairs[i % len(pairs)] for i in range(num)]
    return chosen, f"only {len(pairs)} sources, repeated to fill {num}"


def level_dir(out_dir: str, level: int, levels: int) -> str:
    """Level 0 goes to OUT/ itself; with a pyramid every level also to OUT/levels/k."""
    return os.path.join(out_dir, "levels", str(level))


def _outputs_of(out_dir: str, ref: int, levels: int) -> list[str]:
    paths = [os.path.join(out_dir, sub, f"{ref:08d}.pfm") for sub in ("depth_est", "confidence")]
    if levels > 1:
        for k in range(levels):
            paths += [os.path.join(level_dir(out_dir, k, levels), sub, f"{ref:08d}.pfm") for sub in ("depth_est", "confidence")]
    return paths


def prepare_output(out_dir: str, refs: list[int], levels: int, overwrite: bool) -> None:
    try:
        os.makedirs(out_dir, exist_ok=True)
        for sub in ("depth_est", "confidence", "cams"):
            os.makedirs(os.path.join(out_dir, sub), exist_ok=True)
        for k in range(levels if levels > 1 else 0):
            for sub in ("depth_est", "confidence"):
                os.makedirs(os.path.join(level_dir(out_dir, k, levels), sub), exist_ok=True)
    except OSError as e:
        raise InputError(out_dir, f"cannot create output folder ({e.strerror})") from None
    if not os.access(out_dir, os.W_OK):
        raise InputError(out_dir, "output folder is not writable")
    if not overwrite:
        existing = [p for r in refs for p in _outputs_of(out_dir, r, levels) if os.path.exists(p)]
        if existing:
            raise InputError(existing[0], f"output exists ({len(existing)} files); pass --overwrite to replace them")


def infer_scene(
    model: DepthModel,
    scene: Scene,
    out_dir: str | os.PathLike,
    options: InferOptions | None = None,
    progress: Progress | None = None,
) -> SceneResult:
    """Run every reference view of ``scene`` at each pyramid level and write
    ``OUT/depth_est``, ``OUT/confidence``, ``OUT/cams`` (level 0) and, for
    ``levels > 1``, ``OUT/levels/k/{depth_est,confidence,cams}``."""
    options = options or InferOptions()
    out_dir = os.fspath(out_dir)
    sampling = options.depth_sampling or model.info.depth_sampling
    num_src = model.views - 1
    refs = scene.reference_ids()
    prepare_output(out_dir, refs, options.levels, options.overwrite)
    result = SceneResult(out_dir)
    cache: dict[int, np.ndarray] = {}

    def image(vid: int) -> np.ndarray:
        if vid not in cache:
            cache[vid] = load_image(scene.views[vid].image_path)
        return cache[vid]

    progress = progress or Progress(len(refs), enabled=False)
    for ref in refs:
        sources, note = select_sources(scene.pairs[ref], num_src)
        if not sources:
            result.skipped[ref] = note
            progress.step(f"view {ref} skipped")
            continue
        ids = [ref] + sources
        cam_ref = scene.views[ref].camera
        if options.depth_range is None and cam_ref.depth_min is None:
            raise InputError(scene.views[ref].image_path, "no depth range for this view (its cam file has no depth line)")
        t0 = time.perf_counter()
        for k in range(options.levels):
            imgs, cams = [], []
            for vid in ids:
                im, cam = level_image(image(vid), scene.views[vid].camera, k)
                imgs.append(im)
                cams.append(cam)
            sizes = {im.shape[:2] for im in imgs}
            if len(sizes) > 1:
                # Views of different sizes: bring sources to the reference's size.
                import cv2

                h, w = imgs[0].shape[:2]
                for j in range(1, len(imgs)):
                    sh, sw = imgs[j].shape[:2]
                    imgs[j] = cv2.resize(imgs[j], (w, h), interpolation=cv2.INTER_AREA)
                    cams[j] = cams[j].scaled(w / sw, h / sh)
            d = model.info.depth_at(k)
            hyp = depth_hypotheses(cam_ref, d, sampling, options.interval_scale, options.depth_range)
            res = model.infer(imgs, cams, hyp)
            result.maps.setdefault(k, {})[ref] = (res.depth, res.confidence, res.camera)
            targets = [out_dir] if k == 0 else []
            if options.levels > 1:
                targets.append(level_dir(out_dir, k, options.levels))
            for folder in targets:
                write_pfm(os.path.join(folder, "depth_est", f"{ref:08d}.pfm"), res.depth)
                write_pfm(os.path.join(folder, "confidence", f"{ref:08d}.pfm"), res.confidence)
                os.makedirs(os.path.join(folder, "cams"), exist_ok=True)
                write_cam(os.path.join(folder, "cams", f"{ref:08d}_cam.txt"), res.camera, hyp)
            if k == 0:
                rng = (float(hyp[0]), float(hyp[-1]))
        dt = time.perf_counter() - t0
        result.views.append(ViewRecord(ref, sources, dt, rng, note))
        progress.step(f"view {ref}")
        # Images no later reference needs could be dropped here; scenes of
        # hundreds of views keep at most one copy of each image in memory.
    return result


def write_summary(path: str, model: DepthModel, scene: Scene, result: SceneResult, extra: dict | None = None) -> dict:
    summary = {
        "model": {"path": model.path, **asdict(model.info)},
        "provider": model.provider,
        "scene": {"root": scene.root, "format": scene.format, "views": len(scene.views)},
        "views": [asdict(v) for v in result.views],
        "skipped": {str(k): v for k, v in result.skipped.items()},
        "seconds_per_view_median": float(np.median([v.seconds for v in result.views])) if result.views else None,
        **(extra or {}),
    }
    write_bytes_atomic(path, (json.dumps(summary, indent=1) + "\n").encode())
    return summary
