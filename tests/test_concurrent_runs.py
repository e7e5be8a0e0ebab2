"""Two runs on one output folder: the second stops at once with a one-line error
naming the folder and the first's pid (pipeline.resume.locked_output); the folder
is never corrupted and never holds duplicated work."""
from __future__ import annotations

import json
import os
import subprocess
import threading

import pytest
from scene_factory import write_scene
from support import run_cmd

from pvamvs.core.errors import InputError
from pvamvs.pipeline.infer import InferOptions, infer_scene
from pvamvs.pipeline.resume import locked_output
from pvamvs.runtime.bundled import bundled_model_path
from pvamvs.runtime.onnx_model import DepthModel
from pvamvs.runtime.scene_loader import load_scene

LOCKED = "output folder is in use by another run (pid {pid}); wait for it to finish or choose another output folder"


@pytest.fixture(scope="module")
def model():
    return DepthModel(bundled_model_path(), threads=1)  # also puts the graph in this run's cache


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return write_scene(tmp_path_factory.mktemp("concurrent") / "scene", n_views=6, size=(64, 64))


def cmd(scene, out):
    return ["pva-infer", str(scene), "-o", str(out), "--threads", "1", "--min-views", "1", "--conf", "0.3"]


def maps(out):
    return {f"{sub}/{p.name}": p.read_bytes() for sub in ("depth_est", "confidence", "cams") for p in sorted((out / sub).iterdir())}


def test_a_held_folder_is_refused_with_the_holders_pid(scene, tmp_path, model):
    out = tmp_path / "out"
    with locked_output(out):
        proc = run_cmd(*cmd(scene, out), check=False)
        assert (out / ".pva" / "lock").read_text().strip() == str(os.getpid())
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
    assert errors == [f"pva-infer: error: {out}: " + LOCKED.format(pid=os.getpid())]
    assert sorted(os.listdir(out)) == [".pva"] and os.listdir(out / ".pva") == ["lock"], "the refused run wrote something"
    # released: the same command now runs
    run_cmd(*cmd(scene, out))
    assert (out / "fused.ply").is_file()


def test_another_thread_of_the_same_process_is_refused(scene, tmp_path, model):
    out = tmp_path / "out"
    caught: list[BaseException] = []

    def second():
        try:
            infer_scene(model, load_scene(scene), out, InferOptions(levels=1))
        except BaseException as e:  # noqa: BLE001
            caught.append(e)

    with locked_output(out):
        with locked_output(out):  # the holding thread may nest
            pass
        t = threading.Thread(target=second)
        t.start()
        t.join()
    assert len(caught) == 1 and isinstance(caught[0], InputError)
    assert str(caught[0]) == f"{out}: " + LOCKED.format(pid=os.getpid())
    infer_scene(model, load_scene(scene), out, InferOptions(levels=1))  # released


fcntl = pytest.importorskip("fcntl")


def _hold_without_pid(out):
    """The moment between a run's flock and its pid write, held open."""
    (out / ".pva").mkdir(parents=True)
    fd = os.open(out / ".pva" / "lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    return fd


def test_a_run_that_loses_the_race_by_a_moment_names_the_holders_pid(tmp_path):
    out = tmp_path / "out"
    fd = _hold_without_pid(out)
    writer = threading.Timer(0.2, lambda: os.pwrite(fd, b"4242\n", 0))
    writer.start()
    try:
        with pytest.raises(InputError) as caught:
            with locked_output(out):
                pass
    finally:
        writer.join()
        os.close(fd)
    assert str(caught.value) == f"{out}: " + LOCKED.format(pid=4242)


def test_a_holder_that_lets_go_while_waited_on_hands_the_lock_over(tmp_path):
    out = tmp_path / "out"
    fd = _hold_without_pid(out)
    releaser = threading.Timer(0.2, os.close, (fd,))
    releaser.start()
    with locked_output(out):
        assert (out / ".pva" / "lock").read_text().strip() == str(os.getpid())
    releaser.join()
    assert (out / ".pva" / "lock").read_text() == "", "a finished run left its pid behind"


def test_a_foreign_folder_is_still_refused_before_any_lock(scene, tmp_path, model):
    out = tmp_path / "theirs"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    proc = run_cmd(*cmd(scene, out), check=False)
    assert proc.returncode == 2 and "was not made by pva-infer" in proc.stderr
    assert sorted(os.listdir(out)) == ["notes.txt"]


def test_two_runs_started_at_once(scene, tmp_path, model):
    """Exactly one does the work; the other exits 2 with the lock message (or, if
    it came after the first had finished, resumes every view and recomputes none).
    The folder ends as a solo run leaves it."""
    solo = tmp_path / "solo"
    run_cmd(*cmd(scene, solo))
    for attempt in range(2):
        out = tmp_path / f"out{attempt}"
        procs = [subprocess.Popen(cmd(scene, out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
        results = [(p.wait(timeout=300), p.stderr.read(), p.pid) for p in procs]
        codes = sorted(rc for rc, _, _ in results)
        assert codes in ([0, 2], [0, 0]), results
        if codes == [0, 2]:
            (rc0, err0, pid0), (rc2, err2, _) = sorted(results)
            assert "Traceback" not in err2
            assert [ln for ln in err2.splitlines() if "error:" in ln] == [f"pva-infer: error: {out}: " + LOCKED.format(pid=pid0)]
        else:
            summaries = [err for _, err, _ in results]
            assert any("0 views in" in e and "6 resumed" in e for e in summaries), summaries
        assert maps(out) == maps(solo)
        assert not list(out.rglob("*.part*"))
        summary = json.loads((out / "summary.json").read_text())
        assert len(summary["views"]) + len(summary["resumed"]) == 6
        again = run_cmd(*cmd(scene, out))
        assert "6 resumed from an earlier run" in again.stderr  # nothing half-done, nothing to redo
