"""Kill pva-infer mid-run (SIGINT, SIGKILL), run it again: it resumes and ends
with the same outputs as an uninterrupted run."""
import json
import os
import signal
import subprocess
import time

import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")
from scene_factory import write_scene
from support import run_cmd

from pvamvs.models import ModelConfig, build_model
from pvamvs.models.checkpoint import save_checkpoint


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("resume")
    torch.manual_seed(0)
    net = build_model(ModelConfig(arch="vamvsnet", views=3, depths=(32,), cost_sign=-1))
    save_checkpoint(d / "m.ckpt", net, epoch=0)
    run_cmd("pva-export", str(d / "m.ckpt"))
    scene = write_scene(d / "scene", n_views=8, size=(256, 192), depth=(1.0, 0.025, 32))
    ref = d / "ref"
    run_cmd(*cmd(d / "m.onnx", scene, ref))
    return d / "m.onnx", scene, ref


def cmd(model, scene, out):
    return ["pva-infer", "--onnx", str(model), str(scene), "-o", str(out), "--threads", "1", "--conf", "0.2", "--min-views", "1"]


def outputs(folder):
    files = {}
    for sub in ("depth_est", "confidence", "cams", "preview"):
        for p in sorted((folder / sub).iterdir()):
            files[f"{sub}/{p.name}"] = p.read_bytes()
    return files


def _default_sigint():
    # A background job of a non-interactive shell starts with SIGINT ignored, and
    # children inherit that: pva-infer would then never see the SIGINT below.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_run_resumes_to_the_same_result(setup, tmp_path, sig):
    model, scene, ref = setup
    out = tmp_path / "out"
    proc = subprocess.Popen(
        cmd(model, scene, out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint
    )
    records = out / ".pva" / "views"
    deadline = time.time() + 120
    while time.time() < deadline and not (records.is_dir() and len(os.listdir(records)) >= 2):
        time.sleep(0.02)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    done_before = len(os.listdir(records))
    assert 2 <= done_before < 8, "the run was not interrupted mid-way; make the scene slower"
    if sig == signal.SIGINT:
        assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
    else:
        assert proc.returncode == -signal.SIGKILL
    again = run_cmd(*cmd(model, scene, out))
    assert f"{done_before} resumed" in again.stderr or f"{done_before - 1} resumed" in again.stderr
    assert outputs(out) == outputs(ref)
    assert (out / "fused.ply").read_bytes() == (ref / "fused.ply").read_bytes()
    leftovers = [p for p in out.rglob(".*.part*")]
    assert not leftovers


def _half_done(ref, out, view, started):
    """``out``: ``ref``'s outputs as a run killed while writing ``view`` leaves
    them (some of its files, no completion record), with or without the marker
    that run wrote before the view's first file."""
    import shutil

    shutil.copytree(ref, out)
    record = out / ".pva" / "views" / f"{view:08d}.json"
    key = json.loads(record.read_text())["key"]
    record.unlink()
    (out / "confidence" / f"{view:08d}.pfm").unlink()
    if started:
        (out / ".pva" / "started").mkdir(exist_ok=True)
        (out / ".pva" / "started" / f"{view:08d}.json").write_text(json.dumps({"key": key}))


def test_temporary_files_a_killed_run_left_are_removed_hidden_folders_too(setup, tmp_path):
    model, scene, ref = setup
    out = tmp_path / "out"
    import shutil

    shutil.copytree(ref, out)
    (out / ".pva" / "started").mkdir(exist_ok=True)
    left = [out / ".pva" / "started" / ".00000002.json.1eu9_2uo.part.json", out / "depth_est" / ".00000001.pfm.x1y2.part.pfm"]
    for p in left:
        p.write_bytes(b"half")
    run_cmd(*cmd(model, scene, out))
    assert [p for p in left if p.exists()] == []
    assert outputs(out) == outputs(ref)


def test_a_view_a_killed_run_left_half_written_is_redone(setup, tmp_path):
    model, scene, ref = setup
    out = tmp_path / "out"
    _half_done(ref, out, 3, started=True)
    again = run_cmd(*cmd(model, scene, out))
    assert "7 resumed" in again.stderr
    assert outputs(out) == outputs(ref)
    assert not (out / ".pva" / "started" / "00000003.json").exists()


def test_files_no_run_of_these_settings_started_are_refused(setup, tmp_path):
    model, scene, ref = setup
    out = tmp_path / "out"
    _half_done(ref, out, 3, started=False)
    proc = run_cmd(*cmd(model, scene, out), check=False)
    assert proc.returncode == 2 and "depth_est/00000003.pfm: output exists" in proc.stderr
    assert "Traceback" not in proc.stderr
