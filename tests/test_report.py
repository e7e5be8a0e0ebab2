"""OUT/report.html without a browser: what the page holds, its subsample, its errors."""
from __future__ import annotations

import html
import json
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from scene_factory import write_scene
from support import run_cmd

from pvamvs.core.mvsnet_files import read_cam_file, write_cam
from pvamvs.core.pfm import write_pfm
from pvamvs.core.ply import write_ply
from pvamvs.pipeline.report import ReportOptions, frustum_lines, read_run, subsample, write_evaluation, write_report


def fake_run(root: Path, n_views: int = 4, points: int = 5000, weak_view: int | None = None) -> Path:
    """A pva-infer output folder, made without a model: maps, cams, summary, fused.ply."""
    scene = write_scene(root / "scene", n_views=n_views, size=(128, 96))
    out = root / "out"
    for sub in ("depth_est", "confidence", "cams"):
        (out / sub).mkdir(parents=True)
    rng = np.random.default_rng(1)
    views, fused = [], []
    for v in range(n_views):
        depth = np.full((24, 32), 1.5, np.float32)
        conf = rng.uniform(0.6, 1.0, (24, 32)).astype(np.float32)
        if v == weak_view:
            conf[:] = 0.1
        write_pfm(out / "depth_est" / f"{v:08d}.pfm", depth)
        write_pfm(out / "confidence" / f"{v:08d}.pfm", conf)
        cam = read_cam_file(scene / "cams" / f"{v:08d}_cam.txt").scaled(0.25)
        write_cam(out / "cams" / f"{v:08d}_cam.txt", cam)
        views.append({"ref": v, "name": f"{v:08d}", "sources": [s for s in range(n_views) if s != v], "seconds": 0.5 + v,
                      "depth_range": [1.0, 1.75], "note": ""})
        fused.append({"view": v, "points": 10 if v == weak_view else points // n_views, "photo": 0.8, "final": 0.5})
    xyz = rng.normal(0, 0.1, (points, 3)).astype(np.float32) + [0, 0, 1.5]
    rgb = rng.integers(0, 256, (points, 3)).astype(np.uint8)
    write_ply(out / "fused.ply", xyz, rgb)
    summary = {
        "model": {"path": "/models/bundled-test.onnx", "arch": "vamvsnet", "views": 5, "depths": [192, 96], "fusion_conf": 0.5},
        "provider": "CPUExecutionProvider",
        "scene": {"root": str(scene), "format": "mvsnet", "views": n_views, "notes": ["depth ranges from cam file"]},
        "views": views, "skipped": {}, "resumed": [], "warnings": ["a warning the run gave"],
        "seconds_per_view_median": 1.25, "seconds_network_total": 12.5,
        "fusion": {"points": points, "seconds": 0.75, "mmp_replaced_pixels": 7, "views": fused,
                   "options": {"conf": 0.5, "min_views": 3, "reproj": 1.0, "rel_depth": 0.01, "max_sources": None, "upsample": 1, "voxel": None}},
    }
    (out / "summary.json").write_text(json.dumps(summary))
    return out


class Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.urls: list[str] = []
        self.images: list[str] = []

    def handle_starttag(self, tag, attrs):
        for name, value in attrs:
            if name in ("src", "href") and value is not None:
                self.urls.append(value)
                if tag == "img":
                    self.images.append(value)


def parse(page: str) -> Links:
    links = Links()
    links.feed(page)
    return links


def test_the_page_is_self_contained_and_holds_the_run(tmp_path):
    out = fake_run(tmp_path, n_views=4, points=5000)
    r = write_report(out, options=ReportOptions(max_points=1000))
    page = Path(r.path).read_text(encoding="utf-8")
    assert r.path == str(out / "report.html") and r.bytes == len(page.encode())
    links = parse(page)
    assert [u for u in links.urls if u.startswith(("http:", "https:", "//"))] == []
    assert "<script src" not in page
    assert len(links.images) == 12 and all(u.startswith("data:image/jpeg;base64,") for u in links.images)
    # the subsample is stated, and the numbers of the summary are there
    assert (r.points, r.shown, r.views) == (5000, 1000, 4)
    assert "Showing 1,000 of 5,000 points" in page
    for text in ("bundled-test.onnx", "CPUExecutionProvider", "vamvsnet, N=5, D=192,96", "12.50 s in all", "1.25 s per view",
                 "confidence &gt; 0.5", "reprojection &lt; 1.0 px", "0.75 s", "7 pixels replaced", "a warning the run gave"):
        assert text in page, text
    assert "Plotly.newPlot" in page and '"type":"scatter3d"' in page
    assert "Against ground truth" not in page  # no evaluation.json


def test_the_subsample_is_seeded_and_a_small_cloud_is_drawn_whole(tmp_path):
    a, b = subsample(10_000, 100, seed=0), subsample(10_000, 100, seed=0)
    assert a is not None and b is not None and np.array_equal(a, b)
    assert len(np.unique(a)) == 100 and np.all(np.diff(a) > 0)
    assert subsample(100, 100) is None
    out = fake_run(tmp_path, points=300)
    r = write_report(out)
    assert (r.points, r.shown) == (300, 300)
    assert "Showing all 300 points" in Path(r.path).read_text()


def test_weak_and_skipped_views_are_named_and_drawn_apart(tmp_path):
    out = fake_run(tmp_path, n_views=5, weak_view=2)
    summary = json.loads((out / "summary.json").read_text())
    summary["skipped"] = {"5": "no source views"}
    # a note on the sources is shown with its view, which stays a camera like the others
    note = "source 4 scored under 5% of the best one's; 3 used, repeated to fill 4"
    summary["views"][3]["note"] = note
    (out / "summary.json").write_text(json.dumps(summary))
    run = read_run(out)
    weak = {v.ref: v.weak for v in run.views if v.weak}
    assert list(weak) == [2, 5] and weak[5] == ["skipped: no source views"]
    assert any(w.startswith("confident 0%") for w in weak[2]) and any(w.startswith("fused points 10") for w in weak[2])
    page = Path(write_report(out).path).read_text()
    assert f'<div class="note">{html.escape(note)}</div>' in page
    assert 'href="#view-2"' in page and 'href="#view-5"' in page and "weak views (1)" in page and "cameras (4)" in page
    assert len(parse(page).images) == 15  # the skipped view has no maps


def test_the_frustum_reaches_the_image_corners_at_its_depth(tmp_path):
    out = fake_run(tmp_path)
    cam = read_cam_file(out / "cams" / "00000000_cam.txt")
    lines = frustum_lines(cam, (32, 24), 2.0)
    corners = lines[12:16]
    uv, z = cam.project(corners)
    assert np.allclose(z, 2.0) and np.allclose(uv, [[-0.5, -0.5], [31.5, -0.5], [31.5, 23.5], [-0.5, 23.5]])
    assert np.allclose(lines[0], cam.center)


def test_ground_truth_scores_add_the_curve(tmp_path):
    out = fake_run(tmp_path)
    t = np.linspace(0.01, 0.04, 4)
    write_evaluation(out, {"source": "pva-eval", "gt": "gt.ply", "tau": 0.01, "metrics": {"precision": 0.8125, "recall": 0.5, "fscore": float("nan")},
                           "curve": {"threshold": t, "precision": [0.8125, 0.9, 0.95, 1.0], "recall": [0.5, 0.6, 0.7, 0.8], "fscore": [0.6, 0.7, 0.8, 0.9]}})
    assert json.loads((out / "evaluation.json").read_text())["metrics"]["fscore"] is None  # strict JSON
    page = Path(write_report(out).path).read_text()
    assert "Against ground truth" in page and "0.812" in page and 'id="curve"' in page and "distance threshold" in page


def test_the_photo_comes_from_the_preview_when_the_scene_has_moved(tmp_path):
    import cv2

    from pvamvs.pipeline.preview import preview_panel, write_preview

    out = fake_run(tmp_path, n_views=3)
    (out / "preview").mkdir()
    for v in range(3):
        panel = preview_panel(np.full((96, 128, 3), 0.5, np.float32), np.ones((24, 32), np.float32), np.ones((24, 32), np.float32), (0.5, 2.0))
        write_preview(out / "preview" / f"{v:08d}.png", panel)
    for p in (tmp_path / "scene" / "images").iterdir():
        p.unlink()
    run = read_run(out)
    assert all(v.photo is not None for v in run.views)
    (out / "preview" / "00000001.png").unlink()
    run = read_run(out)
    assert [v.photo is None for v in run.views] == [False, True, False]
    assert cv2.imread(str(out / "preview" / "00000000.png")) is not None
    assert "no photo" in Path(write_report(out).path).read_text()


def _with_exif_orientation(jpeg: bytes, orientation: int) -> bytes:
    """``jpeg`` with an EXIF segment holding only the orientation tag (6: shown turned 90 degrees clockwise)."""
    import struct

    tiff = b"MM\x00*" + struct.pack(">IH", 8, 1) + struct.pack(">HHIHH", 0x0112, 3, 1, orientation, 0) + struct.pack(">I", 0)
    payload = b"Exif\x00\x00" + tiff
    return jpeg[:2] + b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload + jpeg[2:]


def test_the_photo_is_shown_as_stored_like_its_maps_whatever_its_exif_orientation(tmp_path):
    import cv2

    out = fake_run(tmp_path, n_views=3)
    png = tmp_path / "scene" / "images" / "00000000.png"
    ok, jpeg = cv2.imencode(".jpg", cv2.imread(str(png)))
    png.unlink()
    (png.parent / "00000000.jpg").write_bytes(_with_exif_orientation(jpeg.tobytes(), 6))
    assert cv2.imread(str(png.parent / "00000000.jpg")).shape[:2] == (128, 96)  # a viewer would turn it
    import base64

    uri = read_run(out).views[0].photo
    assert uri is not None and uri.startswith("data:image/jpeg;base64,")
    thumb = cv2.imdecode(np.frombuffer(base64.b64decode(uri.split(",", 1)[1]), np.uint8), cv2.IMREAD_COLOR)
    assert thumb.shape[1] > thumb.shape[0]  # 128x96 as stored, as its 32x24 maps


def test_pva_report_writes_where_asked_and_says_what(tmp_path):
    out = fake_run(tmp_path)
    proc = run_cmd("pva-report", str(out), "-o", str(tmp_path / "page.html"), "--max-points", "2000")
    assert (tmp_path / "page.html").is_file() and not (out / "report.html").exists()
    assert "showing 2,000 of 5,000 points" in proc.stderr and "4 views" in proc.stderr


@pytest.mark.parametrize("case", ["missing", "empty", "bad-json", "bad-ply", "no-folder-for-output"])
def test_pva_report_on_bad_input_is_one_line_and_exit_2(tmp_path, case):
    out = tmp_path / "out"
    args = [str(out)]
    if case == "empty":
        out.mkdir()
    elif case != "missing":
        out = fake_run(tmp_path)
        args = [str(out)]
        if case == "bad-json":
            (out / "summary.json").write_text("{not json")
        elif case == "bad-ply":
            (out / "fused.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\nend_header\n")
        else:
            args += ["-o", str(tmp_path / "nowhere" / "r.html")]
    proc = run_cmd("pva-report", *args, check=False)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("pva-report: error: "), proc.stderr


def test_pva_eval_report_adds_the_scores_to_the_runs_page(tmp_path):
    out = fake_run(tmp_path)
    from pvamvs.core.ply import read_ply

    xyz, _ = read_ply(out / "fused.ply")
    write_ply(tmp_path / "gt.ply", xyz[::2] + 0.001)
    proc = run_cmd("pva-eval", str(out / "fused.ply"), "--gt", str(tmp_path / "gt.ply"), "--tau", "0.01", "--report")
    assert "fscore" in proc.stdout and "report.html" in proc.stderr
    record = json.loads((out / "evaluation.json").read_text())
    assert record["tau"] == 0.01 and len(record["curve"]["threshold"]) == 40
    assert record["curve"]["threshold"][9] == pytest.approx(0.01)
    assert record["curve"]["precision"][9] == pytest.approx(record["metrics"]["precision"])
    assert "Against ground truth" in (out / "report.html").read_text()
    # PRED outside a run: one line, exit 2, before any evaluation
    bad = run_cmd("pva-eval", str(tmp_path / "gt.ply"), "--gt", str(tmp_path / "gt.ply"), "--report", check=False)
    assert bad.returncode == 2 and bad.stderr.strip().startswith("pva-eval: error: ") and len(bad.stderr.strip().splitlines()) == 1


def test_pva_infer_writes_the_report_unless_told_not_to(tmp_path):
    scene = write_scene(tmp_path / "scene", n_views=4, size=(96, 64))
    proc = run_cmd("pva-infer", str(scene), "-o", str(tmp_path / "a"), "--levels", "1", "--min-views", "1")
    assert (tmp_path / "a" / "report.html").is_file() and "report " in proc.stderr
    run_cmd("pva-infer", str(scene), "-o", str(tmp_path / "b"), "--levels", "1", "--no-report")
    assert not (tmp_path / "b" / "report.html").exists()
