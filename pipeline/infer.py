"""Whole-scene inference: scene -> per-view inputs -> network -> depth maps on disk.

Source rule (:mod:`pvamvs.core.source_choice`): each reference uses the first N-1
sources of its pair list that score at least ``min_source_score`` times its best
source's view-selection score, repeated to fill N-1 when fewer; a view with none
is skipped. Both are reported in the summary. The fusion's geometric check still
uses every listed source.

Output layout (view ids as ``%08d``)::

    OUT/depth_est/, OUT/confidence/   level-0 maps (PFM)
    OUT/cams/                          the camera of each level-0 map
    OUT/levels/k/{depth_est,confidence,cams}/   every level, when levels > 1
    OUT/preview/                       image | depth | confidence panels
    OUT/pair.txt, OUT/summary.json
"""
from __future__ import annotations

import json
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field

import numpy as np

from pvamvs.core.atomic import write_bytes_atomic
from pvamvs.core.camera import Camera
from pvamvs.core.errors import InputError
from pvamvs.core.hypotheses import depth_hypotheses
from pvamvs.core.images import image_size
from pvamvs.core.mvsnet_files import read_cam_file, write_cam, write_pair_file
from pvamvs.core.onnx_contract import FEATURE_STRIDE
from pvamvs.core.pfm import read_pfm, write_pfm
from pvamvs.core.progress import Progress
from pvamvs.core.source_choice import select_sources
from pvamvs.pipeline.options import InferOptions
from pvamvs.pipeline.preview import preview_panel, write_preview
from pvamvs.pipeline.resume import (
    MARKER,
    check_output_folder,
    is_complete,
    is_started,
    locked_output,
    mark_complete,
    mark_started,
    remove_partials,
    view_key,
)
from pvamvs.runtime.memory import RunShape, available_bytes, current_rss_bytes, gib, run_bytes
from pvamvs.runtime.onnx_model import DepthModel, DepthResult
from pvamvs.runtime.orientation import group_turns, quarter_turns, scene_up, turn_view, unturn_map
from pvamvs.runtime.pyramid import base_image, capped_size, level_image, level_size, resize_to
from pvamvs.runtime.scene import Scene


@dataclass
class ViewRecord:
    ref: int
    name: str
    sources: list[int]
    seconds: float
    depth_range: tuple[float, float]
    note: str = ""
    turns: int = 0  # quarter turns counter-clockwise before the network (runtime.orientation)


@dataclass
class SceneResult:
    out_dir: str
    views: list[ViewRecord] = field(default_factory=list)
    skipped: dict[int, str] = field(default_factory=dict)
    resumed: list[int] = field(default_factory=list)  # views a previous identical run completed
    warnings: list[str] = field(default_factory=list)
    memory: dict = field(default_factory=dict)  # the estimate checked before the run (pipeline.infer.check_memory)
    # level -> ref -> (depth, confidence, camera at the map's resolution)
    maps: dict[int, dict[int, tuple[np.ndarray, np.ndarray, Camera]]] = field(default_factory=dict)


def source_scores(scene: Scene, ref: int) -> list[float] | None:
    """The view-selection score of each of ``scene.pairs[ref]``, None where unknown."""
    known = dict((scene.pair_scores or {}).get(ref, []))
    srcs = scene.pairs.get(ref, [])
    return [known[s] for s in srcs] if srcs and all(s in known for s in srcs) else None


def plan_sources(scene: Scene, ref: int, num: int, options: InferOptions) -> tuple[list[int], str]:
    """The network's sources for ``ref`` under ``options.min_source_score``."""
    return select_sources(scene.pairs[ref], num, source_scores(scene, ref), options.min_source_score)


def map_folders(out_dir: str, level: int, levels: int) -> list[str]:
    """Where level ``level``'s maps go: OUT itself for level 0, and OUT/levels/k
    for every level of a pyramid."""
    folders = [out_dir] if level == 0 else []
    if levels > 1:
        folders.append(os.path.join(out_dir, "levels", str(level)))
    return folders


def outputs_of(out_dir: str, ref: int, options: "InferOptions") -> list[str]:
    files = [
        os.path.join(folder, sub, name)
        for k in range(options.levels)
        for folder in map_folders(out_dir, k, options.levels)
        for sub, name in (("depth_est", f"{ref:08d}.pfm"), ("confidence", f"{ref:08d}.pfm"), ("cams", f"{ref:08d}_cam.txt"))
    ]
    if options.previews:
        files.append(os.path.join(out_dir, "preview", f"{ref:08d}.png"))
    return files


def prepare_output(out_dir: str, keys: dict[int, str], options: InferOptions) -> set[int]:
    """Create the folders; return the views a previous identical run completed.
    The caller holds the folder's lock (this removes other runs' temporary files).

    Refuses (without --overwrite) a non-empty folder pva-infer did not make, and
    outputs that a run with another model or other parameters made.
    """
    check_output_folder(out_dir, options.overwrite)
    subs = ["depth_est", "confidence", "cams"]
    try:
        for k in range(options.levels):
            for folder in map_folders(out_dir, k, options.levels):
                for sub in subs:
                    os.makedirs(os.path.join(folder, sub), exist_ok=True)
        if options.previews:
            os.makedirs(os.path.join(out_dir, "preview"), exist_ok=True)
        os.makedirs(os.path.join(out_dir, MARKER, "views"), exist_ok=True)
    except OSError as e:
        raise InputError(out_dir, f"cannot create output folder ({e.strerror or e})") from None
    if not os.access(out_dir, os.W_OK):
        raise InputError(out_dir, "output folder is not writable")
    remove_partials(out_dir)
    done = set() if options.overwrite else {r for r, key in keys.items() if is_complete(out_dir, r, key)}
    if not options.overwrite:
        clash = [
            p for r, key in keys.items() if not is_started(out_dir, r, key)
            for p in outputs_of(out_dir, r, options) if os.path.exists(p)
        ]
        if clash:
            raise InputError(
                clash[0],
                f"output exists ({len(clash)} files) from a run with another model or other parameters; pass --overwrite to replace them",
            )
    return done


def load_done_view(out_dir: str, ref: int, levels: int) -> dict[int, tuple[np.ndarray, np.ndarray, Camera]]:
    """The maps of a view a previous run completed, as infer_scene returns them."""
    out = {}
    for k in range(levels):
        folder = map_folders(out_dir, k, levels)[0]
        out[k] = (
            read_pfm(os.path.join(folder, "depth_est", f"{ref:08d}.pfm")),
            read_pfm(os.path.join(folder, "confidence", f"{ref:08d}.pfm")),
            read_cam_file(os.path.join(folder, "cams", f"{ref:08d}_cam.txt")),
        )
    return out


class ImageCache:
    """Each view's level images, made once and shared by every reference using them.

    Thread-safe: a prefetching thread (:meth:`prefetch`) may fill it while the
    network runs; an image being made is waited for, never made twice."""

    def __init__(self, scene: Scene, max_size: int | None):
        self.scene = scene
        self.max_size = max_size
        self.base: dict[int, tuple[np.ndarray, Camera]] = {}
        self.levels: dict[tuple[int, int], tuple[np.ndarray, Camera]] = {}
        self._lock = threading.Lock()

    def get(self, vid: int, level: int = -1) -> tuple[np.ndarray, Camera]:
        with self._lock:
            if vid not in self.base:
                self.base[vid] = base_image(self.scene.views[vid], self.max_size)
            if level < 0:
                return self.base[vid]
            key = (vid, level)
            if key not in self.levels:
                self.levels[key] = level_image(*self.base[vid], level)
            return self.levels[key]

    def prefetch(self, ids: list[int], levels: int) -> None:
        """Make the images of ``ids`` at every level (in a background thread)."""
        for vid in ids:
            for k in range(levels):
                self.get(vid, k)

    def release(self, keep: set[int]) -> None:
        """Drop images no remaining reference needs (bounded memory on big scenes)."""
        with self._lock:
            for vid in [v for v in self.base if v not in keep]:
                del self.base[vid]
            for key in [k for k in self.levels if k[0] not in keep]:
                del self.levels[key]


def infer_view(
    model: DepthModel, cache: ImageCache, ids: list[int], level: int, sampling: str, interval_scale: float,
    turns: list[int] | None = None,
):
    """One reference (``ids[0]``) at one level -> (DepthResult, hypotheses).
    ``turns``: each view's quarter turns before the network (:mod:`runtime.orientation`);
    the result is in the reference's own orientation."""
    pairs = [cache.get(v, level) for v in ids]
    imgs, cams = [p[0] for p in pairs], [p[1] for p in pairs]
    if turns and any(turns):
        for j, k in enumerate(turns):
            imgs[j], cams[j] = turn_view(imgs[j], cams[j], k, FEATURE_STRIDE)
    h, w = imgs[0].shape[:2]
    for j in range(1, len(imgs)):
        if imgs[j].shape[:2] != (h, w):  # views of different sizes: bring sources to the reference's
            imgs[j], cams[j] = resize_to(imgs[j], cams[j], w, h)
    hyp = depth_hypotheses(cams[0], model.info.depth_at(level), sampling, interval_scale)
    res = model.infer(imgs, cams, hyp)
    if turns and turns[0]:
        # the maps on the reference's own grid (exact, see runtime.orientation): its camera at map size
        res = DepthResult(unturn_map(res.depth, turns[0]), unturn_map(res.confidence, turns[0]), pairs[0][1].scaled(1.0 / FEATURE_STRIDE))
    return res, hyp


def run_shape(model: DepthModel, scene: Scene, levels: int, max_size: int | None) -> RunShape | None:
    """What the run's memory depends on (:mod:`runtime.memory`), from the image
    headers; None for a scene with nothing to run."""
    refs = [r for r in scene.reference_ids() if scene.pairs[r]]
    if not refs:
        return None
    # every view the first N-1 sources name (an upper bound where weak sources are left out)
    used = set(refs) | {s for r in refs for s in select_sources(scene.pairs[r], model.views - 1)[0]}
    sizes = {v: scene.views[v].camera.size or image_size(scene.views[v].image_path) for v in used}
    capped = {v: capped_size(*sizes[v], max_size) for v in used}
    net = max((level_size(*capped[r], 0) for r in refs), key=lambda wh: wh[0] * wh[1])
    return RunShape(
        width=net[0], height=net[1], views=model.views, depth=model.info.depth_at(0), levels=levels,
        scene_views=len(used), source_pixels=max(w * h for w, h in sizes.values()),
        base_pixels=max(w * h for w, h in capped.values()), format=model.info.format,
        feature_cache=model.feature_cache_size if model.caches_features else 0, arch=model.info.arch,
    )


def check_memory(model: DepthModel, scene: Scene, options: InferOptions) -> dict:
    """Refuse, before anything is written, a run whose estimated peak does not fit
    in the memory the process may still take; the message names the largest
    ``--max-size`` (a multiple of 32) that fits. Returns the estimate (for the
    summary): the process's RSS now, what the run adds at its peak, what is free."""
    have, where = available_bytes()
    shape = run_shape(model, scene, options.levels, options.max_size)
    if shape is None:
        return {}
    need = run_bytes(shape)
    rss = current_rss_bytes()
    record = {"rss_before_bytes": rss, "run_bytes": need, "estimated_peak_bytes": rss + need, "free_bytes": have, "free_from": where}
    if have is None or need <= have:
        return record
    longest = max(max(scene.views[v].camera.size or image_size(scene.views[v].image_path)) for v in scene.views)
    if options.max_size:
        longest = min(longest, options.max_size)
    fits = None
    lo, hi = 1, longest // 32  # multiples of 32: largest k with run_bytes(k * 32) <= have
    while lo <= hi:
        mid = (lo + hi) // 2
        trial = run_shape(model, scene, options.levels, mid * 32)
        if trial is not None and run_bytes(trial) <= have:
            fits, lo = mid * 32, mid + 1
        else:
            hi = mid - 1
    what = f"a view at {shape.width}x{shape.height} (N={shape.views}, D={shape.depth}) needs about {gib(need)}, {gib(have)} is free ({where})"
    hint = f"--max-size {fits} fits" if fits else "it does not fit even at --max-size 32"
    raise InputError(scene.root, f"not enough memory: {what}; {hint}")


@dataclass
class ScenePlan:
    """What a run of one scene does: each reference's sources, the completion keys,
    the views a previous identical run finished. Made by :func:`plan_scene`."""

    out_dir: str
    refs: list[int]
    sources: dict[int, tuple[list[int], str]]  # ref -> (sources, note)
    keys: dict[int, str]
    done: set[int]
    sampling: str
    warnings: list[str]
    # the scene's up (runtime.orientation) when some view is to be turned to show it upright, else None
    up: np.ndarray | None = None

    def todo(self) -> list[int]:
        """References still to run, in scene order."""
        return [r for r in self.refs if self.sources[r][0] and r not in self.done]


def plan_scene(model: DepthModel, scene: Scene, out_dir: str, options: InferOptions) -> ScenePlan:
    """Choose sources, key every view, prepare OUT (folders, pair.txt); nothing is inferred."""
    sampling = options.depth_sampling or model.info.depth_sampling
    num_src = model.views - 1
    refs = scene.reference_ids()
    plan = {ref: plan_sources(scene, ref, num_src, options) for ref in refs}
    most = max((len(scene.pairs[r]) for r in refs), default=0)
    if most == 0:
        raise InputError(scene.root, "no view of the scene has a source view to match against")
    warnings = []
    if most < num_src:
        # The released aggregation averages over sources, so a repeated source is a sound stand-in.
        warnings.append(f"the model takes N={model.views} views but no view has more than {most} sources; sources are repeated to fill {num_src}")
    settings = {
        "levels": options.levels, "sampling": sampling, "interval_scale": options.interval_scale,
        "max_size": options.max_size, "previews": options.previews, "format": model.info.format,
    }
    up = scene_up([v.camera for v in scene.views.values()]) if options.orient == "auto" else None
    turns = {v: quarter_turns(view.camera, up) for v, view in scene.views.items()}
    if any(turns.values()):
        settings["turns"] = sorted(turns.items())
    else:
        up = None
    model_sha = model.sha256
    keys = {ref: view_key(model_sha, settings, scene, [ref] + plan[ref][0]) for ref in refs if plan[ref][0]}
    done = prepare_output(out_dir, keys, options)
    write_pair_file(os.path.join(out_dir, "pair.txt"), scored_pairs(scene))
    return ScenePlan(out_dir, refs, plan, keys, done, sampling, warnings, up)


def run_view(
    model: DepthModel, cache: ImageCache, plan: ScenePlan, ref: int, options: InferOptions, name: str = ""
) -> tuple[ViewRecord, dict[int, tuple[np.ndarray, np.ndarray, Camera]]]:
    """One reference view at every level: write its files atomically, then its
    completion record; return its record and maps. The local loop and a cluster
    worker both call this, so both write the same bytes."""
    out_dir = plan.out_dir
    sources, note = plan.sources[ref]
    maps = {}
    turns = group_turns([cache.scene.views[v].camera for v in [ref] + sources], plan.up)
    t0 = time.perf_counter()
    mark_started(out_dir, ref, plan.keys[ref])
    for k in range(options.levels):
        res, hyp = infer_view(model, cache, [ref] + sources, k, plan.sampling, options.interval_scale, turns)
        maps[k] = (res.depth, res.confidence, res.camera)
        for folder in map_folders(out_dir, k, options.levels):
            write_pfm(os.path.join(folder, "depth_est", f"{ref:08d}.pfm"), res.depth)
            write_pfm(os.path.join(folder, "confidence", f"{ref:08d}.pfm"), res.confidence)
            write_cam(os.path.join(folder, "cams", f"{ref:08d}_cam.txt"), res.camera, hyp)
        if k == 0:
            rng = (float(hyp[0]), float(hyp[-1]))
            depth0, conf0 = res.depth, res.confidence
    dt = time.perf_counter() - t0
    if options.previews:
        panel = preview_panel(cache.get(ref)[0], depth0, conf0, rng)
        write_preview(os.path.join(out_dir, "preview", f"{ref:08d}.png"), panel)
    mark_complete(out_dir, ref, plan.keys[ref], outputs_of(out_dir, ref, options))
    return ViewRecord(ref, name or f"{ref:08d}", sources, dt, rng, note, turns[0]), maps


def infer_scene(
    model: DepthModel,
    scene: Scene,
    out_dir: str | os.PathLike,
    options: InferOptions | None = None,
    progress: Progress | None = None,
) -> SceneResult:
    """Run every reference view of ``scene`` at each pyramid level; write the
    layout in the module docstring; return the maps too.

    Holds the output folder's lock (:func:`pipeline.resume.locked_output`)
    throughout; refuses, before writing anything, a scene whose largest view
    would not fit in memory (:mod:`runtime.memory`)."""
    options = options or InferOptions()
    out_dir = os.fspath(out_dir)
    estimate = check_memory(model, scene, options)
    with locked_output(out_dir, options.overwrite):
        result = _run_scene(model, scene, out_dir, options, progress)
    result.memory = estimate
    return result


def _run_scene(model: DepthModel, scene: Scene, out_dir: str, options: InferOptions, progress: Progress | None) -> SceneResult:
    plan = plan_scene(model, scene, out_dir, options)
    refs = plan.refs
    result = SceneResult(out_dir, warnings=plan.warnings)
    result.resumed = sorted(plan.done)
    cache = ImageCache(scene, options.max_size)
    progress = progress or Progress(len(refs), enabled=False)
    todo = plan.todo()
    # On a GPU the next view's images are read and resized while the network runs
    # (onnxruntime and OpenCV release the GIL); on a CPU they would compete with it.
    prefetcher = ThreadPoolExecutor(1, thread_name_prefix="pva-prefetch") if model.on_gpu else None
    try:
        for i, ref in enumerate(refs):
            sources, note = plan.sources[ref]
            if not sources:
                result.skipped[ref] = note
                progress.step(f"view {ref} skipped")
                continue
            if ref in plan.done:
                for k, maps in load_done_view(out_dir, ref, options.levels).items():
                    result.maps.setdefault(k, {})[ref] = maps
                progress.step(f"view {ref} done before")
                continue
            nxt = todo.index(ref) + 1
            if prefetcher is not None and nxt < len(todo):
                # errors surface where the main loop makes the same image
                prefetcher.submit(cache.prefetch, [todo[nxt]] + plan.sources[todo[nxt]][0], options.levels)
            record, view_maps = run_view(model, cache, plan, ref, options, scene.view_name(ref))
            for k, maps in view_maps.items():
                result.maps.setdefault(k, {})[ref] = maps
            result.views.append(record)
            progress.step(f"view {ref}")
            upcoming = {v for r in refs[i + 1:] for v in [r] + plan.sources[r][0]}
            cache.release(upcoming)
    finally:
        if prefetcher is not None:
            prefetcher.shutdown(wait=True, cancel_futures=True)
    return result


def scored_pairs(scene: Scene) -> dict[int, list[tuple[int, float]]]:
    """The scene's pair lists with their selection scores (0 where the scene's own pair file gave none)."""
    scores = scene.pair_scores or {}
    return {ref: [(s, dict(scores.get(ref, [])).get(s, 0.0)) for s in srcs] for ref, srcs in scene.pairs.items()}


def write_summary(path: str, model: DepthModel, scene: Scene, result: SceneResult, extra: dict | None = None) -> dict:
    secs = [v.seconds for v in result.views]
    summary = {
        "model": {"path": model.path, **asdict(model.info)},
        "provider": model.provider,
        "graph": model.graph_record(),
        "scene": {"root": os.path.abspath(scene.root), "format": scene.format, "views": len(scene.views), "notes": scene.notes},
        "views": [asdict(v) for v in result.views],
        "skipped": {str(k): v for k, v in result.skipped.items()},
        "resumed": result.resumed,
        "warnings": result.warnings,
        "seconds_per_view_median": float(np.median(secs)) if secs else None,
        "seconds_network_total": float(np.sum(secs)),
        "memory_estimate": result.memory,
        **(extra or {}),
    }
    write_bytes_atomic(path, (json.dumps(summary, indent=1) + "\n").encode())
    return summary
