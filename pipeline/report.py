"""One offline HTML page per run: the fused cloud in 3D, each view's maps, the summary.

:func:`write_report` reads a ``pva-infer`` output folder (or a ``pva-demo`` folder,
whose run is in ``reconstruction/``) and writes one self-contained page, by default
``report.html`` in that folder:

* the fused cloud (``fused.ply``) as an interactive WebGL view (plotly's scatter3d:
  orbit, zoom, pan), coloured points, the cameras as frusta (views found weak in red);
  a cloud larger than ``max_points`` is shown as a seeded subsample, and the page says
  ``showing N of M points``;
* a row per view: photo (from the scene folder when it is still there, else the
  preview panel), depth and confidence thumbnails, the fraction of the map above the
  fusion threshold, fused points, seconds, sources;
* the run's summary (model, provider, timings, fusion settings), warnings and the views
  that did worst;
* with ground truth (``evaluation.json``, written by ``pva-demo`` and ``pva-eval
  --report``): precision, recall and F-score against the distance threshold.

plotly.js is embedded in the page (about 4.8 MB), thumbnails are data URIs: the file
opens from disk with no network and no server.
"""
from __future__ import annotations

import base64
import datetime
import html
import json
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from pvamvs.core.atomic import write_bytes_atomic
from pvamvs.core.camera import Camera
from pvamvs.core.errors import InputError
from pvamvs.core.mvsnet_files import read_cam_file
from pvamvs.core.options import NONNEG_INT, POSITIVE_INT, Rule, check_options, option
from pvamvs.core.pfm import read_pfm
from pvamvs.core.ply import read_ply
from pvamvs.pipeline.preview import colorize

REPORT_NAME = "report.html"
EVALUATION_NAME = "evaluation.json"  # ground-truth scores of a run's cloud, with the curve
SCENE_BG = "#2e323a"
FRUSTUM_COLOR = "#f2b134"
WEAK_COLOR = "#ff4d4d"
WEAK_RATIO = 0.5  # a view is weak below this fraction of the median view


@dataclass
class ReportOptions:
    max_points: int = option(200_000, "points drawn in the 3D view at most; a larger cloud is shown as a seeded subsample", POSITIVE_INT)
    thumb_height: int = option(120, "thumbnail height, pixels", Rule(int, 16), cli=False)
    seed: int = option(0, "seed of the subsample", NONNEG_INT, cli=False)

    def __post_init__(self) -> None:
        check_options(self)


@dataclass
class ReportResult:
    path: str
    bytes: int
    points: int  # in the cloud
    shown: int  # drawn in the 3D view
    views: int
    seconds: float


@dataclass
class ViewData:
    ref: int
    name: str
    seconds: float | None = None
    depth_range: tuple[float, float] | None = None
    sources: list[int] = field(default_factory=list)
    note: str = ""
    skipped: str = ""
    camera: Camera | None = None
    map_size: tuple[int, int] | None = None  # (w, h) of the level-0 maps
    photo: str | None = None  # data URIs
    depth: str | None = None
    confidence: str | None = None
    confident: float | None = None
    points: int | None = None
    depth_error: float | None = None  # median relative error against ground truth
    weak: list[str] = field(default_factory=list)


@dataclass
class RunData:
    folder: str  # the pva-infer output folder
    home: str  # where the report goes by default (the demo folder for a demo)
    summary: dict
    demo: dict | None
    evaluation: dict | None
    points: np.ndarray | None
    colors: np.ndarray | None
    conf: float
    views: list[ViewData]


# ----------------------------------------------------------------------------- reading


def _dict(value: Any) -> dict:
    return value if isinstance(value, dict) else {}


def _read_json(path: str, what: str) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except OSError as e:
        raise InputError(path, f"cannot read {what} ({e.strerror or e})") from None
    except ValueError as e:
        raise InputError(path, f"not a {what}: {e}") from None
    if not isinstance(data, dict):
        raise InputError(path, f"not a {what}: expected a JSON object")
    return data


def locate_run(folder: str | os.PathLike) -> tuple[str, str]:
    """(pva-infer output folder, folder the report goes in): a pva-demo folder's run is
    its ``reconstruction/``, and its report is the demo folder's."""
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise InputError(folder, "no such folder" if not os.path.exists(folder) else "not a folder")
    demo_run = os.path.join(folder, "reconstruction")
    if os.path.isfile(os.path.join(folder, "summary.json")) and os.path.isfile(os.path.join(demo_run, "summary.json")):
        return demo_run, folder
    if not os.path.isfile(os.path.join(folder, "summary.json")):
        raise InputError(folder, "not a pva-infer or pva-demo output folder (no summary.json)")
    return folder, folder


def _thumb(img_bgr: np.ndarray, height: int, interpolation: int) -> str:
    h, w = img_bgr.shape[:2]
    width = max(1, int(round(w * height / h)))
    small = cv2.resize(img_bgr, (width, height), interpolation=interpolation)
    ok, data = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 88])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return "data:image/jpeg;base64," + base64.b64encode(data.tobytes()).decode("ascii")


def _scene_images(summary: dict) -> dict[int, str]:
    """View id -> image file of the scene the run read, where it is still there."""
    from pvamvs.runtime.scene_loader import read_scene

    scene = _dict(summary.get("scene"))
    root = scene.get("root")
    if not isinstance(root, str) or not os.path.isdir(root):
        return {}
    try:
        views = read_scene(root, scene.get("format")).views
    except (InputError, OSError, ValueError):
        return {}
    return {vid: v.image_path for vid, v in views.items() if os.path.isfile(v.image_path)}


def _photo(image_path: str | None, preview_path: str, map_size: tuple[int, int] | None) -> np.ndarray | None:
    """BGR uint8 photo of a view: the scene's image, else the left panel of its preview."""
    if image_path is not None:
        data = np.fromfile(image_path, dtype=np.uint8)
        # as stored, like the maps and cameras (EXIF orientation ignored, as pva-infer reads it)
        img = cv2.imdecode(data, cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION) if data.size else None
        if img is not None:
            return img
    if os.path.isfile(preview_path) and map_size is not None:
        panel = cv2.imread(preview_path, cv2.IMREAD_COLOR)
        if panel is not None:
            # preview: photo | 4 px | depth | 4 px | confidence, all one height (pipeline.preview)
            h = panel.shape[0]
            map_w = int(round(map_size[0] * h / map_size[1]))
            photo_w = panel.shape[1] - 8 - 2 * map_w
            if photo_w > 0:
                return panel[:, :photo_w]
    return None


def _finite_pair(value: Any) -> tuple[float, float] | None:
    try:
        lo, hi = float(value[0]), float(value[1])
    except (TypeError, ValueError, IndexError):
        return None
    return (lo, hi) if math.isfinite(lo) and math.isfinite(hi) and hi > lo else None


def _fusion_conf(summary: dict) -> float:
    fusion = summary.get("fusion")
    if isinstance(fusion, dict) and isinstance(fusion.get("options"), dict) and isinstance(fusion["options"].get("conf"), (int, float)):
        return float(fusion["options"]["conf"])
    model = summary.get("model")
    if isinstance(model, dict) and isinstance(model.get("fusion_conf"), (int, float)):
        return float(model["fusion_conf"])
    return 0.9


def read_run(folder: str | os.PathLike, thumb_height: int = 120) -> RunData:
    """Everything the page shows, read from an output folder."""
    run_dir, home = locate_run(folder)
    summary = _read_json(os.path.join(run_dir, "summary.json"), "pva-infer summary.json")
    if not isinstance(summary.get("views", []), list):
        raise InputError(os.path.join(run_dir, "summary.json"), "not a pva-infer summary.json: 'views' is not a list")
    demo = _read_json(os.path.join(home, "summary.json"), "pva-demo summary.json") if home != run_dir else None
    eval_path = os.path.join(run_dir, EVALUATION_NAME)
    evaluation = _read_json(eval_path, "evaluation record") if os.path.isfile(eval_path) else None
    points = colors = None
    ply = os.path.join(run_dir, "fused.ply")
    if os.path.isfile(ply):
        points, colors = read_ply(ply)
        keep = np.isfinite(points).all(axis=1)
        if not keep.all():
            points, colors = points[keep], (None if colors is None else colors[keep])
    conf = _fusion_conf(summary)
    fused_views = {}
    if isinstance(summary.get("fusion"), dict):
        fused_views = {int(v["view"]): v for v in summary["fusion"].get("views", []) if isinstance(v, dict) and "view" in v}
    depth_errors = {}
    if evaluation and isinstance(evaluation.get("views"), dict):
        depth_errors = {int(k): v for k, v in evaluation["views"].items() if isinstance(v, (int, float))}
    images = _scene_images(summary)
    views = []
    for rec in summary.get("views", []):
        if not isinstance(rec, dict) or not isinstance(rec.get("ref"), int):
            continue
        ref = rec["ref"]
        v = ViewData(ref, str(rec.get("name") or f"{ref:08d}"), seconds=rec.get("seconds"), sources=list(rec.get("sources") or []),
                     note=str(rec.get("note") or ""), depth_range=_finite_pair(rec.get("depth_range")))
        _read_maps(v, run_dir, conf, thumb_height)
        photo = _photo(images.get(ref), os.path.join(run_dir, "preview", f"{ref:08d}.png"), v.map_size)
        if photo is not None:
            v.photo = _thumb(photo, thumb_height, cv2.INTER_AREA)
        if ref in fused_views:
            v.points = int(fused_views[ref].get("points", 0))
        v.depth_error = depth_errors.get(ref)
        views.append(v)
    for key, why in (summary.get("skipped") or {}).items():
        views.append(ViewData(int(key), f"{int(key):08d}", skipped=str(why)))
    views.sort(key=lambda v: v.ref)
    _mark_weak(views)
    return RunData(run_dir, home, summary, demo, evaluation, points, colors, conf, views)


def _read_maps(v: ViewData, run_dir: str, conf: float, thumb_height: int) -> None:
    name = f"{v.ref:08d}"
    depth_path = os.path.join(run_dir, "depth_est", name + ".pfm")
    conf_path = os.path.join(run_dir, "confidence", name + ".pfm")
    cam_path = os.path.join(run_dir, "cams", name + "_cam.txt")
    depth = read_pfm(depth_path) if os.path.isfile(depth_path) else None
    confidence = read_pfm(conf_path) if os.path.isfile(conf_path) else None
    if os.path.isfile(cam_path):
        v.camera = read_cam_file(cam_path)
    if depth is not None:
        v.map_size = (depth.shape[1], depth.shape[0])
        finite = np.isfinite(depth)
        lo_hi = v.depth_range
        if lo_hi is None and finite.any():
            lo_hi = (float(np.min(depth[finite])), float(np.max(depth[finite])))
        v.depth = _thumb(colorize(depth, *(lo_hi or (0.0, 1.0)), invalid=~finite), thumb_height, cv2.INTER_NEAREST)
    if confidence is not None:
        v.confidence = _thumb(colorize(confidence, 0.0, 1.0), thumb_height, cv2.INTER_NEAREST)
        c = confidence[np.isfinite(confidence)]
        v.confident = float(np.count_nonzero(c > conf) / c.size) if c.size else 0.0


def _mark_weak(views: list[ViewData]) -> None:
    """Views well below the median view: in confident fraction, fused points, depth error."""
    done = [v for v in views if not v.skipped]
    checks = (("confident", "confident", "{:.0%}".format), ("points", "fused points", lambda x: f"{int(round(x)):,}"))
    for attr, label, fmt in checks:
        values = [getattr(v, attr) for v in done if getattr(v, attr) is not None]
        if len(values) < 3:
            continue
        median = float(np.median(values))
        for v in done:
            value = getattr(v, attr)
            if value is not None and median > 0 and value < WEAK_RATIO * median:
                v.weak.append(f"{label} {fmt(value)} (median {fmt(median)})")
    errors = [v.depth_error for v in done if v.depth_error is not None]
    if len(errors) >= 3:
        median = float(np.median(errors))
        for v in done:
            if v.depth_error is not None and v.depth_error > 2 * median:
                v.weak.append(f"depth error {v.depth_error:.2%} (median {median:.2%})")
    # A view's note (sources left out or repeated) is shown with it, not counted as weak:
    # in a sparse ring every view has one.
    for v in views:
        if v.skipped:
            v.weak.append(f"skipped: {v.skipped}")


# ----------------------------------------------------------------------------- figures


def _typed(values: np.ndarray) -> dict:
    """A plotly.js typed array (base64 float32): a quarter of the size of a JSON list."""
    data = np.ascontiguousarray(values, dtype="<f4").tobytes()
    return {"dtype": "f4", "bdata": base64.b64encode(data).decode("ascii")}


_HEX = np.array([f"{i:02x}" for i in range(256)])


def _hex_colors(rgb: np.ndarray) -> list[str]:
    rgb = np.asarray(rgb, dtype=np.uint8)
    return np.char.add(np.char.add(np.char.add("#", _HEX[rgb[:, 0]]), _HEX[rgb[:, 1]]), _HEX[rgb[:, 2]]).tolist()


def subsample(count: int, max_points: int, seed: int = 0) -> np.ndarray | None:
    """Sorted indices of a seeded subsample of ``max_points`` of ``count``; None: keep all."""
    if count <= max_points:
        return None
    return np.sort(np.random.default_rng(seed).choice(count, size=max_points, replace=False))


def frustum_lines(cam: Camera, size: tuple[int, int], depth: float) -> np.ndarray:
    """[17, 3] polyline vertices (NaN rows end pieces, the last one included) of a
    camera's frustum: centre to the four image corners at ``depth``, then the far rectangle."""
    w, h = size
    corners = cam.unproject(np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=np.float64) - 0.5, np.full(4, depth))
    c = cam.center
    gap = np.full(3, np.nan)
    rows = [c, corners[0], gap, c, corners[1], gap, c, corners[2], gap, c, corners[3], gap, *corners, corners[0], gap]
    return np.array(rows)


def _look(views: list[ViewData]) -> tuple[np.ndarray, np.ndarray] | None:
    """(viewing direction, up) of the rig: the cameras' mean, or the first camera's where
    the views face each other (a ring)."""
    cams = [v.camera for v in views if v.camera is not None]
    if not cams:
        return None
    fwd = np.mean([c.R[2] for c in cams], axis=0)
    up = -np.mean([c.R[1] for c in cams], axis=0)
    if np.linalg.norm(fwd) < 0.5:
        fwd = cams[0].R[2]
    if np.linalg.norm(up) < 0.5:
        up = -cams[0].R[1]
    fwd = fwd / np.linalg.norm(fwd)
    up = up - fwd * (up @ fwd)
    if np.linalg.norm(up) < 1e-6:
        up = -cams[0].R[1]
    return fwd, up / np.linalg.norm(up)


def cloud_figure(run: RunData, options: ReportOptions) -> tuple[dict, int, int]:
    """The plotly figure (a plain dict) of the cloud and the cameras; (figure, shown, total)."""
    traces: list[dict] = []
    total = 0 if run.points is None else len(run.points)
    pts = np.zeros((0, 3), np.float32)
    if run.points is not None and total:
        idx = subsample(total, options.max_points, options.seed)
        pts = run.points if idx is None else run.points[idx]
        marker: dict[str, Any] = {"size": 2 if len(pts) > 20_000 else 3, "line": {"width": 0}}
        if run.colors is not None:
            marker["color"] = _hex_colors(run.colors if idx is None else run.colors[idx])
        else:
            marker.update(color=_typed(pts[:, 2]), colorscale="Viridis")
        name = f"cloud: {len(pts):,} of {total:,} points" if len(pts) < total else f"cloud: {total:,} points"
        traces.append({"type": "scatter3d", "mode": "markers", "name": name, "x": _typed(pts[:, 0]), "y": _typed(pts[:, 1]),
                       "z": _typed(pts[:, 2]), "marker": marker, "hoverinfo": "skip"})
    # Cameras: frusta reaching a tenth of the way to the cloud (or half the near depth).
    cams = [(v, v.camera) for v in run.views if v.camera is not None]
    centre = np.median(pts, axis=0) if len(pts) else None
    if cams:
        centres = np.array([c.center for _, c in cams])
        if centre is not None:
            reach = 0.1 * float(np.median(np.linalg.norm(centres - centre, axis=1)))
        else:
            near = [c.depth_min for _, c in cams if c.depth_min]
            reach = 0.5 * float(np.median(near)) if near else 1.0
        reach = reach if reach > 0 else 1.0
        for weak, color, label in ((False, FRUSTUM_COLOR, "cameras"), (True, WEAK_COLOR, "weak views")):
            group = [(v, c) for v, c in cams if bool(v.weak) == weak]
            if not group:
                continue
            lines, text = [], []
            for v, c in group:
                size = v.map_size or (int(round(2 * c.K[0, 2])), int(round(2 * c.K[1, 2])))
                seg = frustum_lines(c, size, reach)
                lines.append(seg)
                text += [f"view {v.ref} ({v.name})"] * len(seg)
            xyz = np.concatenate(lines)
            coords = {k: [None if not np.isfinite(a) else float(a) for a in xyz[:, i]] for i, k in enumerate("xyz")}
            traces.append({"type": "scatter3d", "mode": "lines", "name": f"{label} ({len(group)})", **coords,
                           "line": {"color": color, "width": 3}, "hovertext": text, "hoverinfo": "text"})
            labels = np.array([c.center for _, c in group])
            traces.append({"type": "scatter3d", "mode": "text", "showlegend": False, "x": labels[:, 0].tolist(),
                           "y": labels[:, 1].tolist(), "z": labels[:, 2].tolist(), "text": [str(v.ref) for v, _ in group],
                           "textfont": {"color": color, "size": 11}, "hoverinfo": "skip"})
    scene = _scene_layout(pts, [c for _, c in cams], _look(run.views))
    layout = {
        "height": 620, "margin": {"l": 0, "r": 0, "t": 0, "b": 0}, "paper_bgcolor": SCENE_BG, "scene": scene,
        "showlegend": True, "legend": {"x": 0.01, "y": 0.98, "font": {"color": "#e6e6e6"}, "bgcolor": "rgba(0,0,0,0)"},
        "uirevision": "report",
    }
    return {"data": traces, "layout": layout}, len(pts), total


def _scene_layout(pts: np.ndarray, cams: list[Camera], look: tuple[np.ndarray, np.ndarray] | None) -> dict:
    """Equal scale on the three axes; the view starts on the cloud, seen as the cameras see it."""
    axis = {"visible": False, "showspikes": False}
    scene: dict[str, Any] = {"bgcolor": SCENE_BG, "dragmode": "orbit", "xaxis": dict(axis), "yaxis": dict(axis), "zaxis": dict(axis)}
    everything = np.concatenate([pts.astype(np.float64).reshape(-1, 3), np.array([c.center for c in cams]).reshape(-1, 3)])
    if not len(everything):
        return scene
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    span = hi - lo
    pad = 0.02 * max(float(span.max()), 1e-9)
    lo, hi = lo - pad, hi + pad
    span = hi - lo
    big = float(span.max())
    for i, k in enumerate(("xaxis", "yaxis", "zaxis")):
        scene[k]["range"] = [float(lo[i]), float(hi[i])]
    scene["aspectmode"] = "manual"
    scene["aspectratio"] = {k: float(span[i] / big) for i, k in enumerate("xyz")}
    if look is not None and len(pts):
        # plotly's scene box spans aspectratio / 2 either side of 0, so a point p sits at (p - mid) / big.
        mid = (lo + hi) / 2
        centre = (np.median(pts, axis=0) - mid) / big
        radius = float(np.percentile(np.linalg.norm((pts - np.median(pts, axis=0)) / big, axis=1), 95))
        fwd, up = look
        # From behind the cameras and a little above them, so the frusta do not hide the cloud.
        back = fwd - 0.8 * up
        eye = centre - back / np.linalg.norm(back) * max(3.0 * radius, 0.05)
        scene["camera"] = {"center": dict(zip("xyz", map(float, centre))), "eye": dict(zip("xyz", map(float, eye))),
                           "up": dict(zip("xyz", map(float, up))), "projection": {"type": "perspective"}}
    return scene


def curve_figure(evaluation: dict) -> dict | None:
    curve = evaluation.get("curve")
    if not isinstance(curve, dict) or not curve.get("threshold"):
        return None
    t = curve["threshold"]
    traces = [
        {"type": "scatter", "mode": "lines", "name": name, "x": t, "y": curve[key], "line": {"color": color, "width": 2.5}}
        for key, name, color in (("precision", "precision", "#1f77b4"), ("recall", "recall", "#2ca02c"), ("fscore", "F-score", "#d62728"))
        if isinstance(curve.get(key), list)
    ]
    layout: dict[str, Any] = {
        "height": 340, "margin": {"l": 60, "r": 20, "t": 20, "b": 50},
        "xaxis": {"title": {"text": "distance threshold (scene units)"}, "rangemode": "tozero"},
        "yaxis": {"title": {"text": "fraction"}, "range": [0, 1.02]},
        "legend": {"orientation": "h", "y": 1.1}, "hovermode": "x unified",
    }
    tau = evaluation.get("tau")
    if isinstance(tau, (int, float)):
        layout["shapes"] = [{"type": "line", "x0": tau, "x1": tau, "y0": 0, "y1": 1, "yref": "paper",
                             "line": {"dash": "dash", "color": "#555", "width": 1.5}}]
        layout["annotations"] = [{"x": tau, "y": 1, "yref": "paper", "text": f"tau {tau:.3g}", "showarrow": False,
                                  "xanchor": "left", "yanchor": "top", "font": {"size": 12}}]
    return {"data": traces, "layout": layout}


# ----------------------------------------------------------------------------- page

_CSS = """
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#1b1e23;background:#f6f7f9}
main{max-width:1180px;margin:0 auto;padding:18px 22px 40px}
h1{font-size:22px;margin:4px 0 2px}h2{font-size:17px;margin:26px 0 8px}
.sub{color:#5a6270;margin:0 0 14px}
.card{background:#fff;border:1px solid #dde1e6;border-radius:8px;padding:12px 14px;margin:10px 0}
.cloud{padding:0;overflow:hidden;background:SCENE_BG}
.caption{color:#5a6270;font-size:13px;margin:6px 2px}
table{border-collapse:collapse}
.kv td{padding:2px 14px 2px 0;vertical-align:top}.kv td:first-child{color:#5a6270;white-space:nowrap}
.grid{display:grid;grid-template-columns:repeat(auto-fit,minmax(320px,1fr));gap:0 24px}
.views th{text-align:left;font-weight:600;color:#5a6270;padding:4px 10px 4px 0;border-bottom:1px solid #dde1e6}
.views td{padding:6px 10px 6px 0;border-bottom:1px solid #eef0f3;vertical-align:middle}
.wide{overflow-x:auto}.views{font-size:13px}
.views img{display:block;height:var(--th);border-radius:3px}
.views tr.weak td{background:#fff3f2}
.num,.nw{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}.nw{text-align:left}
.flag{color:#c0392b;font-size:12px}
.note{color:#666;font-size:12px}
.weaklist li{margin:2px 0}
.none{color:#8a929e;font-style:italic}
code{font-size:12.5px}
"""

_ERROR_HOOK = """window.addEventListener('error',function(e){var b=document.body;
if(b){b.dataset.errors=(b.dataset.errors?b.dataset.errors+' | ':'')+(e.message||'error');}});"""


def _e(value: Any) -> str:
    return html.escape(str(value))


def _near(path: Any, home: str) -> Any:
    """``path`` relative to the report's folder when it lies inside it (the page travels with it)."""
    if not isinstance(path, str):
        return path
    rel = os.path.relpath(os.path.abspath(path), os.path.abspath(home))
    return rel + "/" if not rel.startswith("..") else path


def _secs(value: Any) -> str:
    return f"{value:.2f} s" if isinstance(value, (int, float)) else "-"


def _kv(rows: list[tuple[str, Any]]) -> str:
    body = "".join(f"<tr><td>{_e(k)}</td><td>{v if isinstance(v, _Html) else _e(v)}</td></tr>" for k, v in rows if v is not None)
    return f'<table class="kv">{body}</table>'


class _Html(str):
    """Text already escaped."""


def _summary_rows(run: RunData, shown: int, total: int) -> tuple[list, list]:
    s = run.summary
    model = _dict(s.get("model"))
    scene = _dict(s.get("scene"))
    depths = model.get("depths")
    left: list[tuple[str, Any]] = [
        ("scene", _near(scene.get("root"), run.home)),
        ("layout", f"{scene.get('format', '?')}, {scene.get('views', '?')} views"),
        ("model", os.path.basename(str(model.get("path", "?")))),
        ("network", f"{model.get('arch', '?')}, N={model.get('views', '?')}, D={','.join(map(str, depths)) if isinstance(depths, list) else '?'}"),
        ("provider", s.get("provider")),
        ("views", f"{sum(1 for v in run.views if not v.skipped)} reconstructed, {len(s.get('resumed') or [])} resumed, {len(s.get('skipped') or {})} skipped"),
        ("network time", f"{_secs(s.get('seconds_network_total'))} in all, {_secs(s.get('seconds_per_view_median'))} per view (median)"),
    ]
    fusion = s.get("fusion") if isinstance(s.get("fusion"), dict) else None
    right: list[tuple[str, Any]] = []
    if fusion:
        o = _dict(fusion.get("options"))
        right += [
            ("fused points", f"{fusion.get('points', 0):,}"),
            ("shown in 3D", f"{shown:,} of {total:,}"),
            ("fusion time", _secs(fusion.get("seconds"))),
            ("photometric", f"confidence > {o.get('conf', run.conf):g}"),
            ("geometric", f">= {o.get('min_views')} consistent views, reprojection < {o.get('reproj')} px, relative depth < {o.get('rel_depth')}"),
            ("sources checked", "all listed" if o.get("max_sources") is None else o.get("max_sources")),
        ]
        if o.get("upsample", 1) != 1:
            right.append(("upsampled", f"x{o.get('upsample')}"))
        if o.get("voxel"):
            right.append(("voxel", o.get("voxel")))
        if fusion.get("mmp_replaced_pixels") is not None:
            right.append(("MMP", f"{fusion['mmp_replaced_pixels']:,} pixels replaced from coarser levels"))
    else:
        right.append(("fusion", "not run (no fused.ply)"))
    if run.demo:
        d = run.demo
        secs = _dict(d.get("seconds"))
        size = d.get("size")
        if not (isinstance(size, list) and len(size) == 2):
            size = ["?", "?"]
        left.insert(0, ("demo", f"seed {d.get('seed')}, {d.get('mix')} mix, {d.get('rig')} rig, {d.get('views')} views at {size[0]}x{size[1]}"))
        left.append(("demo time", f"scene {_secs(secs.get('generate'))}, reconstruction {_secs(secs.get('reconstruct'))}"))
    return left, right


def _evaluation_html(ev: dict, figure_html: str) -> str:
    m = _dict(ev.get("metrics"))
    tau = ev.get("tau")
    rows: list[tuple[str, Any]] = [("ground truth", ev.get("gt")), ("tau", f"{tau:.4g}" if isinstance(tau, (int, float)) else None)]
    for key in ("precision", "recall", "fscore"):
        if isinstance(m.get(key), (int, float)):
            rows.append(({"fscore": "F-score"}.get(key, key), f"{m[key]:.3f}"))
    for key in ("accuracy", "completeness", "overall"):
        if isinstance(m.get(key), (int, float)):
            rows.append((key, f"{m[key]:.4g}"))
    if isinstance(ev.get("depth_median_relative_error"), (int, float)):
        rows.append(("depth maps", f"median relative error {ev['depth_median_relative_error']:.2%}"))
    note = _e(ev.get("note", ""))
    return f'<h2>Against ground truth</h2><div class="card grid"><div>{_kv(rows)}<p class="caption">{note}</p></div><div>{figure_html}</div></div>'


def _views_html(run: RunData, height: int) -> str:
    has_err = any(v.depth_error is not None for v in run.views)
    head = ["view", "photo", "depth", "confidence", f"conf. &gt; {run.conf:g}", "fused points", "seconds"]
    head += ["depth error"] if has_err else []
    head += ["sources", "depth range"]
    rows = []
    for v in run.views:
        def img(uri: str | None, what: str, v: ViewData = v) -> str:
            return f'<img src="{uri}" alt="{what} of view {v.ref}">' if uri else f'<span class="none">no {what}</span>'

        flag = "".join(f'<div class="flag">{_e(w)}</div>' for w in v.weak)
        if v.note and not v.skipped:
            flag += f'<div class="note">{_e(v.note)}</div>'
        cells = [f"<b>{v.ref}</b><br><small>{_e(v.name)}</small>{flag}"]
        if v.skipped:
            cells += ['<span class="none">skipped</span>'] + [""] * (len(head) - 2)
        else:
            cells += [img(v.photo, "photo"), img(v.depth, "depth"), img(v.confidence, "confidence"),
                      f"{v.confident:.1%}" if v.confident is not None else "-",
                      f"{v.points:,}" if v.points is not None else "-", _secs(v.seconds).replace(" s", "")]
            if has_err:
                cells.append(f"{v.depth_error:.2%}" if v.depth_error is not None else "-")
            cells += [_e(" ".join(map(str, v.sources))), f"{v.depth_range[0]:.4g} to {v.depth_range[1]:.4g}" if v.depth_range else "-"]
        last = len(cells) - 1
        tds = "".join(f'<td class="num">{c}</td>' if 4 <= i < last - 1 else f'<td class="nw">{c}</td>' if i == last else f"<td>{c}</td>"
                      for i, c in enumerate(cells))
        rows.append(f'<tr class="{"weak" if v.weak else ""}" id="view-{v.ref}">{tds}</tr>')
    ths = "".join(f'<th class="num">{h}</th>' if 4 <= i < len(head) - 2 else f"<th>{h}</th>" for i, h in enumerate(head))
    return (f'<table class="views" style="--th:{height}px"><thead><tr>{ths}</tr></thead><tbody>{"".join(rows)}</tbody></table>'
            '<p class="caption">Depth: TURBO colour map over the view\'s hypothesis range (blue near, red far; black: no depth). '
            "Confidence: 0 blue to 1 red. The confident fraction is of the level-0 map, before the geometric check.</p>")


def render(run: RunData, options: ReportOptions) -> tuple[str, int, int]:
    """The page, and (shown, total) points."""
    import plotly.io as pio
    from plotly.offline import get_plotlyjs

    config = {"displaylogo": False, "responsive": True, "toImageButtonOptions": {"filename": "pva-cloud"}}
    figure, shown, total = cloud_figure(run, options)
    # The ready mark goes up after plotly's first frames: a test (or a person) knows the cloud is drawn.
    ready = "requestAnimationFrame(function(){requestAnimationFrame(function(){document.body.dataset.cloud='drawn';});});"
    cloud_html = pio.to_html(figure, config=config, include_plotlyjs=False, full_html=False, validate=False,
                             div_id="cloud", default_height="620px", post_script=ready)
    if total == 0:
        caption = "No fused cloud in this folder (run without --no-fusion); the cameras alone are drawn."
    elif shown < total:
        caption = f"Showing {shown:,} of {total:,} points (a seeded random subsample; pva-report --max-points N draws more)."
    else:
        caption = f"Showing all {total:,} points."
    caption += " Drag to orbit, scroll to zoom, right-drag to pan; double-click resets the view."
    eval_html = ""
    if run.evaluation:
        fig = curve_figure(run.evaluation)
        fig_html = pio.to_html(fig, config={"displayModeBar": False, "responsive": True}, include_plotlyjs=False, full_html=False,
                               validate=False, div_id="curve", default_height="340px") if fig else ""
        eval_html = _evaluation_html(run.evaluation, fig_html)
    left, right = _summary_rows(run, shown, total)
    s = run.summary
    notes = [*(s.get("warnings") or []), *((s.get("scene") or {}).get("notes") or [])]
    weak = [v for v in run.views if v.weak]
    weak_html = ("<ul class=\"weaklist\">" + "".join(f'<li><a href="#view-{v.ref}">view {v.ref}</a>: {_e("; ".join(v.weak))}</li>' for v in weak) + "</ul>"
                 if weak else '<p class="none">No view is far below the others.</p>')
    title = f"pvamvsnet report: {os.path.basename(os.path.normpath(run.home))}"
    written = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    parts = [
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_e(title)}</title><style>{_CSS.replace('SCENE_BG', SCENE_BG)}</style><script>{_ERROR_HOOK}</script>",
        f"<script>{get_plotlyjs()}</script></head>",
        f'<body><main><h1>{_e(title)}</h1><p class="sub">{"pva-demo" if run.demo else "pva-infer"} output &middot; written {written}</p>',
        f'<div class="card cloud">{cloud_html}</div><p class="caption" id="cloud-caption">{_e(caption)}</p>',
        f'<h2>Summary</h2><div class="card grid"><div>{_kv(left)}</div><div>{_kv(right)}</div></div>',
        eval_html,
        f'<h2>Weak spots</h2><div class="card">{weak_html}'
        + ("".join(f'<div class="caption">{_e(n)}</div>' for n in notes) if notes else "") + "</div>",
        f'<h2>Views</h2><div class="card wide">{_views_html(run, options.thumb_height)}</div>',
        "</main></body></html>\n",
    ]
    return "".join(parts), shown, total


def write_report(folder: str | os.PathLike, out: str | os.PathLike | None = None, options: ReportOptions | None = None) -> ReportResult:
    """Write the page for the run in ``folder`` to ``out`` (default ``report.html`` in the
    folder, or in the demo folder for a pva-demo run), atomically."""
    t0 = time.perf_counter()
    options = options or ReportOptions()
    run = read_run(folder, options.thumb_height)
    page, shown, total = render(run, options)
    path = os.fspath(out) if out is not None else os.path.join(run.home, REPORT_NAME)
    if os.path.isdir(path):
        raise InputError(path, "is a folder; give the report's file name")
    if not os.path.isdir(os.path.dirname(os.path.abspath(path))):
        raise InputError(path, "the report's folder does not exist")
    data = page.encode("utf-8")
    write_bytes_atomic(path, data)
    return ReportResult(path, len(data), total, shown, sum(1 for v in run.views if not v.skipped), time.perf_counter() - t0)


def write_evaluation(folder: str | os.PathLike, record: dict) -> str:
    """``folder/evaluation.json`` (scores against ground truth, with the curve) for the report."""
    path = os.path.join(os.fspath(folder), EVALUATION_NAME)
    write_bytes_atomic(path, (json.dumps(_plain(record), indent=1, allow_nan=False) + "\n").encode())
    return path


def _plain(value: Any) -> Any:
    """JSON-ready: NumPy values as Python ones, NaN and infinities as null."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
