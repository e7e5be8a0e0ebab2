"""``pva-eval`` end to end: modes, output formats, one-line errors, progress, no torch."""
from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import scipy.io
import trimesh

from pvamvs.core.errors import InputError
from pvamvs.core.pfm import write_pfm
from pvamvs.evaluation import METRIC_KEYS, dtu_metrics, tanks_metrics
from pvamvs.evaluation.cli import main
from pvamvs.evaluation.dtu import load_obs_mask, load_plane
from pvamvs.evaluation.progress import terminal_progress
from pvamvs.evaluation.tanks import load_crop


def grid(n=5, spacing=1.0):
    axis = np.arange(n, dtype=np.float64) * spacing
    return np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)


def write_cloud(path, pts):
    trimesh.PointCloud(pts).export(path)
    return str(path)


def run_json(capsys, argv):
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1  # one JSON object on one line
    return json.loads(out)


def test_generic_json_identical_and_shifted(tmp_path, capsys):
    gt = write_cloud(tmp_path / "gt.ply", grid())
    same = run_json(capsys, [gt, "--gt", gt, "--json"])
    assert list(same) == list(METRIC_KEYS)
    assert same["points"] == {"pred": 125, "gt": 125}
    assert same["accuracy"] == same["completeness"] == 0.0 and same["fscore"] == 1.0
    pred = write_cloud(tmp_path / "pred.ply", grid() + [0.25, 0.0, 0.0])
    shifted = run_json(capsys, [pred, "--gt", gt, "--json", "--tau", "0.2"])
    assert shifted["accuracy"] == shifted["overall"] == 0.25
    assert shifted["precision"] == 0.0  # the whole cloud is 0.25 off, tau 0.2


def test_text_output(tmp_path, capsys):
    gt = write_cloud(tmp_path / "gt.ply", grid())
    pred = write_cloud(tmp_path / "pred.ply", grid() + [0.25, 0.0, 0.0])
    assert main([pred, "--gt", gt, "--tau", "0.5", "--max-dist", "3"]) == 0
    out = capsys.readouterr().out
    assert "capped at 3" in out
    assert "accuracy      0.25\n" in out
    assert "fscore        1.0000  (tau 0.5)" in out


def test_mesh_ground_truth_is_sampled(tmp_path, capsys):
    # GT: the unit square as two triangles; prediction: points on it at height 0.1.
    verts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    trimesh.Trimesh(verts, [[0, 1, 2], [0, 2, 3]], process=False).export(tmp_path / "gt.ply")
    xy = np.random.default_rng(0).random((300, 2))
    pred = write_cloud(tmp_path / "pred.ply", np.column_stack([xy, np.full(300, 0.1)]))
    m = run_json(capsys, [pred, "--gt", str(tmp_path / "gt.ply"), "--json", "--mesh-samples", "4000"])
    assert m["points"]["gt"] == 4000
    assert m["accuracy"] == pytest.approx(0.1, abs=0.01)  # height above the plane, dense samples
    again = run_json(capsys, [pred, "--gt", str(tmp_path / "gt.ply"), "--json", "--mesh-samples", "4000"])
    assert again == m  # seeded sampling


def test_dtu_mode_reports_dtu_metrics(tmp_path, capsys):
    mask = np.zeros((31, 31, 31), np.uint8)
    mask[:15] = 1
    scipy.io.savemat(tmp_path / "ObsMask1_10.mat", {"ObsMask": mask, "BB": np.array([[-5.0] * 3, [25.0] * 3]),
                                                    "Res": np.array([[1.0]])})
    scipy.io.savemat(tmp_path / "Plane1.mat", {"P": np.array([[0.0], [0.0], [1.0], [0.5]])})
    rng = np.random.default_rng(1)
    stl = rng.uniform(0, 20, (400, 3))
    pred = stl + rng.normal(scale=0.5, size=stl.shape)
    argv = [write_cloud(tmp_path / "pred.ply", pred), "--gt", write_cloud(tmp_path / "stl001_total.ply", stl),
            "--dtu-obsmask", str(tmp_path / "ObsMask1_10.mat"), "--dtu-plane", str(tmp_path / "Plane1.mat"),
            "--json", "--tau", "1"]
    got = run_json(capsys, argv)
    # trimesh writes float32 PLY, so the oracle gets the same rounded coordinates.
    want = dtu_metrics(pred.astype(np.float32), stl.astype(np.float32), load_obs_mask(tmp_path / "ObsMask1_10.mat"), load_plane(tmp_path / "Plane1.mat"),
                       tau=1.0)
    for key in METRIC_KEYS:
        assert got[key] == want[key], key
    assert got["points"]["pred"] < 400  # the mask removed the unobserved half


def test_tanks_mode_takes_tau_from_the_scene_file(tmp_path, capsys):
    rng = np.random.default_rng(2)
    gt = rng.uniform(0, 1, (2000, 3))
    pred = gt + rng.normal(scale=0.004, size=gt.shape) - [0.0, 0.0, 0.5]  # off by 0.5 in z
    crop = {"class_name": "SelectionPolygonVolume", "orthogonal_axis": "Z", "axis_min": 0.0, "axis_max": 1.0,
            "bounding_polygon": [[0.1, 0.1, 0], [0.9, 0.1, 0], [0.9, 0.9, 0], [0.1, 0.9, 0]],
            "version_major": 1, "version_minor": 0}
    (tmp_path / "Barn.json").write_text(json.dumps(crop))
    align = np.eye(4)
    align[2, 3] = 0.5
    np.savetxt(tmp_path / "Barn_trans.txt", align)
    argv = [write_cloud(tmp_path / "pred.ply", pred), "--gt", write_cloud(tmp_path / "Barn.ply", gt),
            "--tt-crop", str(tmp_path / "Barn.json"), "--tt-align", str(tmp_path / "Barn_trans.txt"), "--json"]
    got = run_json(capsys, argv)
    want = tanks_metrics(pred.astype(np.float32), gt.astype(np.float32), 0.01, crop=load_crop(tmp_path / "Barn.json"),
                         transform=align, max_dist=20.0)
    for key in METRIC_KEYS:
        assert got[key] == want[key], key
    assert got["fscore"] > 0.5  # the alignment was applied (unaligned, nothing is within 1 cm)
    # An explicit --tau wins over the scene's.
    loose = run_json(capsys, argv + ["--tau", "0.05"])
    assert loose["fscore"] > got["fscore"]


def test_depth_mode(tmp_path, capsys):
    (tmp_path / "p").mkdir()
    (tmp_path / "g").mkdir()
    gt = np.full((6, 8), 600.0, np.float32)
    write_pfm(tmp_path / "g" / "00000000.pfm", gt)
    write_pfm(tmp_path / "p" / "00000000.pfm", gt + 3.0)
    write_pfm(tmp_path / "p" / "00000005.pfm", gt)  # no ground truth
    got = run_json(capsys, ["--depths", str(tmp_path / "p"), "--gt-depths", str(tmp_path / "g"), "--json",
                            "--tau", "4"])
    assert list(got) == ["tau", "views", "overall"]
    assert got["views"]["00000000"]["mae"] == pytest.approx(3.0)
    assert got["overall"]["within_1pct"] == 1.0 and got["overall"]["within_tau"] == 1.0
    assert main(["--depths", str(tmp_path / "p"), "--gt-depths", str(tmp_path / "g")]) == 0
    captured = capsys.readouterr()
    assert "00000000" in captured.out and "overall" in captured.out
    assert "1 depth maps in" in captured.err and "00000005" in captured.err


def test_json_nan_becomes_null(tmp_path, capsys):
    # DTU with every masked distance an outlier: the mean over nothing is NaN -> null.
    mask = np.ones((11, 11, 11), np.uint8)
    scipy.io.savemat(tmp_path / "m.mat", {"ObsMask": mask, "BB": np.array([[0.0] * 3, [10.0] * 3]), "Res": 1.0})
    scipy.io.savemat(tmp_path / "p.mat", {"P": np.array([0.0, 0.0, 1.0, 100.0])})
    pred = write_cloud(tmp_path / "pred.ply", grid(3) * 2)
    gt = write_cloud(tmp_path / "gt.ply", grid(3) * 2 + [0.0, 0.0, 50.0])
    got = run_json(capsys, [pred, "--gt", gt, "--dtu-obsmask", str(tmp_path / "m.mat"),
                            "--dtu-plane", str(tmp_path / "p.mat"), "--json"])
    assert got["accuracy"] is None and got["precision"] == 0.0


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda d: [str(d / "missing.ply"), "--gt", str(d / "gt.ply")], "missing.ply: no such file"),
        (lambda d: [str(d / "garbage.ply"), "--gt", str(d / "gt.ply")], "garbage.ply: cannot read point cloud"),
        (lambda d: [str(d / "empty.ply"), "--gt", str(d / "gt.ply")], "empty.ply: the point cloud is empty"),
        (lambda d: [str(d / "gt.ply"), "--gt", str(d / "gt.ply"), "--tt-crop", str(d / "Far.json")],
         "Far.json: cannot tell the scene"),
        (lambda d: [str(d / "gt.ply"), "--gt", str(d / "gt.ply"), "--tt-crop", str(d / "Far.json"), "--tau", "1"],
         "gt.ply: no predicted point lies inside the crop volume"),
        (lambda d: [str(d / "gt.ply"), "--gt", str(d / "gt.ply"), "--dtu-obsmask", str(d / "gt.ply"),
                    "--dtu-plane", str(d / "gt.ply")], "gt.ply: cannot read MATLAB file"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, make, match):
    write_cloud(tmp_path / "gt.ply", grid(3))
    (tmp_path / "garbage.ply").write_bytes(b"\x00\x01 not a ply")
    (tmp_path / "empty.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n"
                                         b"property float y\nproperty float z\nend_header\n")
    far = {"class_name": "SelectionPolygonVolume", "orthogonal_axis": "Z", "axis_min": 0, "axis_max": 1,
           "bounding_polygon": [[100, 100, 0], [101, 100, 0], [101, 101, 0]]}
    (tmp_path / "Far.json").write_text(json.dumps(far))
    assert main(make(tmp_path)) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("pva-eval: error: ")
    assert match in lines[0]


def test_debug_shows_the_exception(tmp_path):
    with pytest.raises(InputError):
        main([str(tmp_path / "missing.ply"), "--gt", str(tmp_path / "missing.ply"), "--debug"])


@pytest.mark.parametrize(
    "argv",
    [
        [],  # nothing to evaluate
        ["a.ply"],  # no --gt
        ["--depths", "d"],  # no --gt-depths
        ["a.ply", "--gt", "b.ply", "--depths", "d", "--gt-depths", "g"],
        ["a.ply", "--gt", "b.ply", "--dtu-obsmask", "m.mat"],  # no --dtu-plane
        ["a.ply", "--gt", "b.ply", "--dtu-obsmask", "m", "--dtu-plane", "p", "--tt-crop", "c"],
        ["a.ply", "--gt", "b.ply", "--tau", "0"],
        ["a.ply", "--gt", "b.ply", "--max-dist", "-1"],
    ],
)
def test_bad_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "pva-eval: error:" in capsys.readouterr().err


class FakeTerminal(io.StringIO):
    """A real text stream that says it is a terminal, as stderr does in an interactive shell."""

    def isatty(self):
        return True


def test_progress_only_on_a_terminal_and_only_for_big_work():
    assert terminal_progress(io.StringIO()) is None  # a file or pipe gets no \r lines
    term = FakeTerminal()
    show = terminal_progress(term, min_items=1000)
    show("small", 5, 10)  # below min_items: silent
    for done in (250, 500, 500, 1000):
        show("accuracy", done, 1000)
    assert term.getvalue() == "\raccuracy:  25%\raccuracy:  50%\raccuracy: 100%\n"


def test_console_script_and_no_torch(tmp_path):
    # The installed entry point, in a fresh interpreter: the one-line error, and the
    # evaluation stack never imports torch.
    exe = shutil.which("pva-eval")
    assert exe is not None, "pva-eval is not installed (pip install -e .)"
    proc = subprocess.run([exe, str(tmp_path / "nope.ply"), "--gt", str(tmp_path / "nope.ply")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr == f"pva-eval: error: {tmp_path / 'nope.ply'}: no such file\n"
    code = ("import sys, pvamvs.evaluation, pvamvs.evaluation.cli, pvamvs.evaluation.io, trimesh; "
            "sys.exit('torch' in sys.modules)")
    env = dict(os.environ)
    assert subprocess.run([sys.executable, "-c", code], env=env, timeout=60).returncode == 0


def test_degenerate_alignment_names_the_alignment_file(tmp_path, capsys):
    cloud = write_cloud(tmp_path / "c.ply", grid(3))
    bad = np.eye(4)
    bad[3, 3] = 0.0
    np.savetxt(tmp_path / "t.txt", bad)
    assert main([cloud, "--gt", cloud, "--tt-align", str(tmp_path / "t.txt"), "--tau", "0.1"]) == 2
    err = capsys.readouterr().err
    assert err == f"pva-eval: error: {tmp_path / 't.txt'}: transform sends points to infinity (homogeneous w = 0)\n"
