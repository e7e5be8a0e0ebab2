"""pva-infer end to end on a small generated scene, against the torch model."""
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")
from scene_factory import write_scene
from support import run_cmd

from pvamvs.core.images import load_image
from pvamvs.core.pfm import read_pfm
from pvamvs.models import ModelConfig, build_model
from pvamvs.models.checkpoint import save_checkpoint
from pvamvs.models.warping import relative_projection
from pvamvs.runtime.mvsnet_format import read_mvsnet_scene


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    d = tmp_path_factory.mktemp("model")
    torch.manual_seed(0)
    net = build_model(ModelConfig(arch="vamvsnet", views=3, depths=(16,), cost_sign=-1)).eval()
    ck = d / "m.ckpt"
    save_checkpoint(ck, net, epoch=0)
    run_cmd("pva-export", str(ck))
    return net, d / "m.onnx"


def test_pva_infer_writes_maps_equal_to_torch(exported, tmp_path):
    net, onnx_path = exported
    scene_dir = write_scene(tmp_path / "scene")
    out = tmp_path / "out"
    proc = run_cmd("pva-infer", "--onnx", str(onnx_path), str(scene_dir), "-o", str(out), "--no-fusion")
    assert "4 views" in proc.stderr and "CPUExecutionProvider" in proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert [v["sources"] for v in summary["views"]][0] == [1, 2]

    scene = read_mvsnet_scene(scene_dir)
    ids = [0, 1, 2]
    imgs = torch.from_numpy(np.stack([load_image(scene.views[i].image_path).transpose(2, 0, 1) for i in ids]))[None]
    P = []
    for i in ids:
        c = scene.views[i].camera.scaled(0.25)
        P.append(torch.from_numpy(c.projection()))
    P = torch.stack(P)[None].float()
    rot, trans = relative_projection(P[:, :1], P[:, 1:])
    hyp = torch.tensor([1.0 + 0.05 * i for i in range(16)])[None]
    with torch.no_grad():
        ref = net(imgs, rot, trans, hyp)
    depth = read_pfm(out / "depth_est" / "00000000.pfm")
    conf = read_pfm(out / "confidence" / "00000000.pfm")
    assert depth.shape == (16, 24)
    rel = np.abs(depth - ref["depth"][0].numpy()) / ref["depth"][0].numpy()
    assert np.median(rel) < 1e-5 and rel.max() < 1e-3
    assert np.mean((conf > 0.5) == (ref["confidence"][0].numpy() > 0.5)) > 0.99
    assert (out / "cams" / "00000000_cam.txt").exists()


def test_pyramid_levels_are_written(exported, tmp_path):
    _, onnx_path = exported
    scene_dir = write_scene(tmp_path / "scene", size=(128, 128))
    out = tmp_path / "out"
    run_cmd("pva-infer", "--onnx", str(onnx_path), str(scene_dir), "-o", str(out), "--no-fusion", "--levels", "2")
    assert read_pfm(out / "levels" / "0" / "depth_est" / "00000003.pfm").shape == (32, 32)
    assert read_pfm(out / "levels" / "1" / "depth_est" / "00000003.pfm").shape == (16, 16)
    assert np.array_equal(read_pfm(out / "levels" / "0" / "depth_est" / "00000003.pfm"), read_pfm(out / "depth_est" / "00000003.pfm"))


def test_rerun_resumes_and_other_outputs_are_not_overwritten(exported, tmp_path):
    _, onnx_path = exported
    scene_dir = write_scene(tmp_path / "scene")
    out = tmp_path / "out"
    base = ["pva-infer", "--onnx", str(onnx_path), str(scene_dir), "-o", str(out), "--no-fusion"]
    run_cmd(*base)
    target = out / "depth_est" / "00000000.pfm"
    before, mtime = target.read_bytes(), target.stat().st_mtime_ns
    again = run_cmd(*base)
    assert "4 resumed" in again.stderr
    assert json.loads((out / "summary.json").read_text())["resumed"] == [0, 1, 2, 3]
    assert target.stat().st_mtime_ns == mtime and target.read_bytes() == before
    # other parameters: the outputs are someone else's now
    other = run_cmd(*base, "--interval-scale", "2", check=False)
    assert other.returncode == 2 and "another model or other parameters" in other.stderr and "--overwrite" in other.stderr
    assert "Traceback" not in other.stderr and target.read_bytes() == before
    run_cmd(*base, "--interval-scale", "2", "--overwrite")
    assert target.read_bytes() != before
    # a folder the user made is not written into
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("my work")
    proc = run_cmd("pva-infer", "--onnx", str(onnx_path), str(scene_dir), "-o", str(mine), check=False)
    assert proc.returncode == 2 and "not made by pva-infer" in proc.stderr
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


def test_not_an_onnx_model_is_one_line(tmp_path):
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not onnx at all")
    scene_dir = write_scene(tmp_path / "scene")
    proc = run_cmd("pva-infer", "--onnx", str(bad), str(scene_dir), "-o", str(tmp_path / "o"), check=False)
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"pva-infer: error: {bad}: not an ONNX model (malformed protobuf")
    assert proc.stderr.strip().count("\n") == 0


def test_default_run_fuses_a_cloud_trimesh_opens(exported, tmp_path):
    import trimesh

    _, onnx_path = exported
    scene_dir = write_scene(tmp_path / "scene")
    out = tmp_path / "out"
    proc = run_cmd("pva-infer", "--onnx", str(onnx_path), str(scene_dir), "-o", str(out), "--conf", "0", "--min-views", "0")
    summary = json.loads((out / "summary.json").read_text())
    n = summary["fusion"]["points"]
    assert f"fused {n} points" in proc.stderr
    cloud = trimesh.load(out / "fused.ply")
    assert len(cloud.vertices) == n and n > 0
    assert (out / "preview" / "00000000.png").exists()


def test_python_api_matches_the_cli(exported, tmp_path):
    from pvamvs.fusion.filter_fuse import FusionOptions
    from pvamvs.pipeline import ReconstructOptions, reconstruct
    from pvamvs.runtime import DepthModel, load_scene

    _, onnx_path = exported
    scene_dir = write_scene(tmp_path / "scene")
    run_cmd("pva-infer", "--onnx", str(onnx_path), str(scene_dir), "-o", str(tmp_path / "cli"), "--conf", "0.3", "--min-views", "1")
    model = DepthModel(onnx_path, provider="cpu")
    rec = reconstruct(model, load_scene(scene_dir), tmp_path / "api", ReconstructOptions(fusion=FusionOptions(min_views=1), conf=0.3))
    depth, conf, cam = rec.maps[0][2]
    assert np.array_equal(depth, read_pfm(tmp_path / "cli" / "depth_est" / "00000002.pfm"))
    assert cam.K[0, 2] == pytest.approx(scene_cx(scene_dir) / 4)
    assert (tmp_path / "api" / "fused.ply").read_bytes() == (tmp_path / "cli" / "fused.ply").read_bytes()
    assert rec.points.shape[1] == 3 and len(rec.points) == len(rec.colors)


def scene_cx(scene_dir):
    from pvamvs.core.mvsnet_files import read_cam_file

    return read_cam_file(scene_dir / "cams" / "00000002_cam.txt").K[0, 2]


def test_model_recorded_threshold_is_the_fusion_default(exported, tmp_path):
    """pva-export --fusion-conf records the model's threshold; pva-infer and then
    pva-fuse on pva-infer's folder use it unless --conf is given."""
    import onnx

    net, _ = exported
    ck = tmp_path / "t.ckpt"
    save_checkpoint(ck, net, epoch=0)
    bad = run_cmd("pva-export", str(ck), "--fusion-conf", "1.5", check=False)
    assert bad.returncode == 2 and "--fusion-conf must be in [0, 1)" in bad.stderr and bad.stderr.count("\n") == 1
    run_cmd("pva-export", str(ck), "--fusion-conf", "0.25")
    meta = {p.key: p.value for p in onnx.load(str(tmp_path / "t.onnx")).metadata_props}
    assert float(meta["pva.fusion_conf"]) == 0.25
    scene_dir = write_scene(tmp_path / "scene")
    out = tmp_path / "out"
    proc = run_cmd("pva-infer", "--onnx", str(tmp_path / "t.onnx"), str(scene_dir), "-o", str(out), "--min-views", "1")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fusion"]["options"]["conf"] == 0.25 and summary["model"]["fusion_conf"] == 0.25
    assert "(confidence > 0.25)" in proc.stderr
    fused = run_cmd("pva-fuse", str(scene_dir), str(out), "-o", str(tmp_path / "f.ply"), "--min-views", "1", "--mmp")
    assert "(confidence > 0.25)" in fused.stdout
    # the same rule on the same maps: pva-infer's own cloud
    assert (tmp_path / "f.ply").read_bytes() == (out / "fused.ply").read_bytes()
    explicit = run_cmd("pva-fuse", str(scene_dir), str(out), "-o", str(tmp_path / "g.ply"), "--conf", "0.9")
    assert "(confidence > 0.9)" in explicit.stdout
    (out / "summary.json").write_text("{not json")
    broken = run_cmd("pva-fuse", str(scene_dir), str(out), "-o", str(tmp_path / "h.ply"), check=False)
    assert broken.returncode == 2 and f"{out / 'summary.json'}: unreadable summary.json" in broken.stderr
    assert broken.stderr.count("\n") == 1 and not (tmp_path / "h.ply").exists()
