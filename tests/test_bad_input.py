"""Bad input fails cleanly: one line '<cmd>: error: <path>: <problem>', exit 2,
no traceback, no partial output. Also the inputs that must be accepted."""

import cv2
import numpy as np
import onnx
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")
from onnx import TensorProto, helper
from scene_factory import write_scene
from support import run_cmd

from pvamvs.core.pfm import read_pfm, write_pfm
from pvamvs.models import ModelConfig, build_model
from pvamvs.models.checkpoint import save_checkpoint


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad_model")
    torch.manual_seed(0)
    save_checkpoint(d / "m.ckpt", build_model(ModelConfig(arch="mvsnet", views=3, depths=(16,), cost_sign=1)), epoch=0)
    run_cmd("pva-export", str(d / "m.ckpt"))
    return d / "m.onnx"


def assert_clean_error(proc, cmd, path, needle):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) >= 1 and "Traceback" not in proc.stderr
    err = lines[-1]
    assert err.startswith(f"{cmd}: error: {path}"), err
    assert needle in err, err


def infer(model, scene, out, *extra):
    return run_cmd("pva-infer", "--onnx", str(model), str(scene), "-o", str(out), "--no-fusion", *extra, check=False)


def mutate_cam(line_from, line_to):
    def f(scene):
        p = scene / "cams" / "00000001_cam.txt"
        p.write_text(p.read_text().replace(line_from, line_to, 1))
        return p
    return f


def truncate_cam(scene):
    p = scene / "cams" / "00000001_cam.txt"
    p.write_text("\n".join(p.read_text().splitlines()[:6]) + "\n")
    return p


def depth_line(text):
    def f(scene):
        p = scene / "cams" / "00000002_cam.txt"
        lines = p.read_text().rstrip("\n").splitlines()
        lines[-1] = text
        p.write_text("\n".join(lines) + "\n")
        return p
    return f


def remove(rel, named=None):
    def f(scene):
        (scene / rel).unlink()
        return scene / (named or rel)
    return f


def pair_text(text):
    def f(scene):
        (scene / "pair.txt").write_text(text)
        return scene / "pair.txt"
    return f


def corrupt_image(scene):
    p = scene / "images" / "00000002.png"
    p.write_bytes(p.read_bytes()[:40])
    return p


CASES = {
    "missing image": (remove("images/00000003.png", "images/00000003.*"), "missing image for view 3"),
    "missing cam": (remove("cams/00000002_cam.txt"), "missing cam file for view 2"),
    "cam too few lines": (truncate_cam, "too few lines"),
    "cam non-numeric": (mutate_cam("extrinsic\n1.0", "extrinsic\nabc"), "non-numeric value 'abc'"),
    "singular extrinsic": (mutate_cam("extrinsic\n1.0 0.0 0.0", "extrinsic\n0.0 0.0 0.0"), "not a rotation"),
    "depth_min <= 0": (depth_line("0 0.05 16"), "depth_min must be > 0"),
    "negative interval": (depth_line("1.0 -0.05 16"), "interval must be > 0"),
    "pair wrong count": (pair_text("3\n0\n2 1 1.0 2 1.0\n1\n2 0 1.0 2 1.0\n"), "ends early"),
    "pair unknown id": (pair_text("1\n0\n2 1 1.0 9 1.0\n"), "unknown view id 9"),
    "corrupt image": (corrupt_image, "cannot decode image"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_scene(model, tmp_path, case):
    mutate, needle = CASES[case]
    scene = write_scene(tmp_path / "scene")
    bad_path = mutate(scene)
    out = tmp_path / "out"
    proc = infer(model, scene, out)
    assert_clean_error(proc, "pva-infer", bad_path, needle)
    # nothing half-written: any map present belongs to a view that was recorded complete
    maps = sorted(p.name for p in (out / "depth_est").glob("*.pfm")) if out.exists() else []
    records = sorted(p.stem + ".pfm" for p in (out / ".pva" / "views").glob("*.json")) if out.exists() else []
    assert maps == records
    assert not list(tmp_path.rglob(".*.part*"))


def test_missing_and_empty_scene_folders(model, tmp_path):
    assert_clean_error(infer(model, tmp_path / "nope", tmp_path / "o"), "pva-infer", tmp_path / "nope", "no such scene folder")
    (tmp_path / "empty").mkdir()
    assert_clean_error(infer(model, tmp_path / "empty", tmp_path / "o"), "pva-infer", tmp_path / "empty", "empty")


def test_output_that_cannot_be_written(model, tmp_path):
    scene = write_scene(tmp_path / "scene")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    proc = infer(model, scene, blocker / "out")
    assert_clean_error(proc, "pva-infer", blocker / "out", "cannot create output folder")


def test_onnx_without_metadata_and_too_many_views(model, tmp_path):
    scene = write_scene(tmp_path / "scene")
    g = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g",
                          [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
                          [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])])
    plain = tmp_path / "plain.onnx"
    # opset and IR version fixed: onnx's defaults run ahead of what onnxruntime loads
    onnx.save(helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)], ir_version=8), str(plain))
    assert_clean_error(infer(plain, scene, tmp_path / "o"), "pva-infer", plain, "metadata lacks pva.arch")
    small = write_scene(tmp_path / "two", n_views=2)
    # Too few sources for N: run with sources repeated, and say so in one line.
    small_run = infer(model, small, tmp_path / "o2")
    assert small_run.returncode == 0 and "warning: the model takes N=3 views but no view has more than 1 sources" in small_run.stderr


def test_grey_rgba_16bit_and_mixed_sizes_are_accepted(model, tmp_path):
    scene = write_scene(tmp_path / "scene")
    img = cv2.imread(str(scene / "images" / "00000001.png"))
    cv2.imwrite(str(scene / "images" / "00000001.png"), cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    img2 = cv2.imread(str(scene / "images" / "00000002.png")).astype(np.uint16) * 257
    cv2.imwrite(str(scene / "images" / "00000002.png"), np.dstack([img2, np.full(img2.shape[:2], 65535, np.uint16)]))
    # view 3 at twice the size: its K must scale with it
    img3 = cv2.imread(str(scene / "images" / "00000003.png"))
    cv2.imwrite(str(scene / "images" / "00000003.png"), cv2.resize(img3, None, fx=2, fy=2))
    cam = scene / "cams" / "00000003_cam.txt"
    lines = cam.read_text().splitlines()
    i = lines.index("intrinsic")
    for r in (1, 2):
        vals = [float(v) for v in lines[i + r].split()]
        lines[i + r] = " ".join(str(v * 2 if c < 3 else v) for c, v in enumerate(vals))
    cam.write_text("\n".join(lines) + "\n")
    proc = infer(model, scene, tmp_path / "out")
    assert proc.returncode == 0, proc.stderr
    assert read_pfm(tmp_path / "out" / "depth_est" / "00000003.pfm").shape == (32, 48)
    assert read_pfm(tmp_path / "out" / "depth_est" / "00000000.pfm").shape == (16, 24)


def test_bad_checkpoints_for_export(tmp_path):
    p = tmp_path / "list.ckpt"
    torch.save([1, 2], p)
    assert_clean_error(run_cmd("pva-export", str(p), check=False), "pva-export", p, "expected a dict")
    q = tmp_path / "keys.ckpt"
    torch.save({"model": {"module.foo.weight": torch.zeros(1)}}, q)
    assert_clean_error(run_cmd("pva-export", str(q), check=False), "pva-export", q, "match no known architecture")
    assert not (tmp_path / "keys.onnx").exists() and not (tmp_path / "list.onnx").exists()


def test_fusion_reports_nonfinite_depths_and_bad_pfm(model, tmp_path):
    scene = write_scene(tmp_path / "scene")
    out = tmp_path / "out"
    assert infer(model, scene, out).returncode == 0
    d = read_pfm(out / "depth_est" / "00000000.pfm")
    d[:4] = np.nan
    d[4:6] = np.inf
    write_pfm(out / "depth_est" / "00000000.pfm", d)
    proc = run_cmd("pva-fuse", str(scene), str(out), "-o", str(tmp_path / "c.ply"), "--conf", "0", "--min-views", "0")
    assert f"dropped {6 * d.shape[1]} non-finite depth values" in proc.stderr
    bad = out / "confidence" / "00000001.pfm"
    bad.write_bytes(bad.read_bytes()[:30])
    proc = run_cmd("pva-fuse", str(scene), str(out), "-o", str(tmp_path / "d.ply"), check=False)
    assert_clean_error(proc, "pva-fuse", bad, "truncated PFM")
    assert not (tmp_path / "d.ply").exists()
