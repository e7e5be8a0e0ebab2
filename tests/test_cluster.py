"""pva-infer --ray: the same files as a single-process run, on a cluster started here.

Three clusters, each torn down by the test that starts it: ``ray.init`` in this
process (2 CPUs), a ``ray start`` head plus a ``ray start`` worker node on 127.0.0.1
(1 CPU each). The head/worker pair is stopped by killing the processes whose command
line names its own temporary folder: ``ray stop --force`` would stop every Ray
process of this user on the machine, other people's clusters included.
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="needs Ray: pip install -e '.[cluster]'")
from scene_factory import write_scene
from support import run_cmd

from pvamvs.core.progress import Progress
from pvamvs.pipeline.cluster import ClusterOptions, reconstruct_on_ray
from pvamvs.pipeline.infer import InferOptions
from pvamvs.pipeline.reconstruction import ReconstructOptions, reconstruct
from pvamvs.runtime.bundled import bundled_model_path
from pvamvs.runtime.onnx_model import DepthModel
from pvamvs.runtime.scene_loader import load_scene

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench"))
from common import kill_until_gone  # noqa: E402

os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
FLAGS = ["--levels", "2", "--conf", "0.2", "--min-views", "1", "--threads", "1"]
SCENES = 3


def options() -> ReconstructOptions:
    return ReconstructOptions(infer=InferOptions(levels=2), conf=0.2, threads=1, fusion=_fusion())


def _fusion():
    from pvamvs.fusion.filter_fuse import FusionOptions

    return FusionOptions(min_views=1)


def outputs(folder: Path) -> dict[str, bytes]:
    """Every file a run writes but summary.json and report.html (timings, dates) and
    .pva (absolute paths); a report must be there."""
    assert (folder / "report.html").is_file(), folder
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name not in ("summary.json", "report.html") and ".pva" not in p.parts
    }


def partials(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if ".part" in p.name]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """3 generated scenes (5 views, 128x96) and their single-process outputs."""
    d = tmp_path_factory.mktemp("cluster")
    model = DepthModel(bundled_model_path(), threads=1)
    for i in range(SCENES):
        write_scene(d / "scenes" / f"s{i}", n_views=5, size=(128, 96), seed=10 + i)
        reconstruct(model, load_scene(d / "scenes" / f"s{i}"), d / "plain" / f"s{i}", options())
    return d


def jobs(data: Path, out: Path):
    return [(f"s{i}", load_scene(data / "scenes" / f"s{i}"), str(out / f"s{i}")) for i in range(SCENES)]


@pytest.fixture
def local_ray():
    tmp = tempfile.mkdtemp(prefix="pvaray", dir="/tmp")
    ray.init(address="local", num_cpus=2, include_dashboard=False, _temp_dir=tmp, log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()
        shutil.rmtree(tmp, ignore_errors=True)


def test_three_scenes_on_two_workers_equal_single_runs(data, tmp_path, local_ray):
    run = reconstruct_on_ray(bundled_model_path(), jobs(data, tmp_path), options(), ClusterOptions(workers=2))
    for i in range(SCENES):
        assert outputs(tmp_path / f"s{i}") == outputs(data / "plain" / f"s{i}"), f"scene s{i} differs"
    assert len(run.workers) == 2 and sum(w.views for w in run.workers) == 5 * SCENES
    assert sum(w.fusions for w in run.workers) == SCENES
    summary = run.scenes["s0"].summary
    assert summary["cluster"]["workers"] == 2 and sum(summary["cluster"]["views_per_worker"].values()) == 5
    assert 0 <= summary["cluster"]["view_overhead_seconds"] and 0 < summary["cluster"]["startup_seconds"] < run.seconds
    # The same run again: every view is done, so one of the two actors started is
    # killed before it gets work, and the other only fuses.
    again = reconstruct_on_ray(bundled_model_path(), jobs(data, tmp_path), options(), ClusterOptions(workers=2))
    assert [(w.views, w.fusions) for w in again.workers] == [(0, SCENES)]
    assert all(sorted(rec.result.resumed) == list(range(5)) for rec in again.scenes.values())
    for i in range(SCENES):
        assert outputs(tmp_path / f"s{i}") == outputs(data / "plain" / f"s{i}"), f"scene s{i} differs after the re-run"


def actor_pids() -> list[int]:
    """Processes Ray titled ``ray::ViewWorker...`` (the actors of this machine's clusters)."""
    pids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if (p / "cmdline").read_bytes().startswith(b"ray::ViewWorker"):
                    pids.append(int(p.name))
            except OSError:
                pass
    return pids


class KillOnce(Progress):
    """After the first view a worker finished, SIGKILL one busy worker process."""

    def __init__(self, total, mine):
        super().__init__(total, enabled=False)
        self.mine = mine
        self.killed: int | None = None

    def step(self, note=""):
        super().step(note)
        if self.killed is None and "worker" in note:
            pids = [p for p in actor_pids() if p not in self.mine]
            assert pids, "no worker process found"
            self.killed = pids[0]
            os.kill(self.killed, signal.SIGKILL)


def test_a_killed_worker_has_its_views_redone(data, tmp_path, local_ray):
    before = set(actor_pids())  # someone else's actors, never touched
    progress = KillOnce(5 * SCENES, before)
    run = reconstruct_on_ray(bundled_model_path(), jobs(data, tmp_path), options(), ClusterOptions(workers=2), progress=progress)
    assert progress.killed is not None
    assert any(len(w.pids) > 1 for w in run.workers), "no worker was restarted"
    for i in range(SCENES):
        assert outputs(tmp_path / f"s{i}") == outputs(data / "plain" / f"s{i}"), f"scene s{i} differs"
        assert not partials(tmp_path / f"s{i}")
    assert sum(w.views for w in run.workers) == 5 * SCENES  # each view reported once, whoever redid it


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def processes_of(folder: str) -> list[int]:
    """Processes whose command line names ``folder`` or that hold a file open under
    it, and their descendants: one cluster's processes (Ray retitles its agents, so
    the command line alone misses them)."""
    parents: dict[int, int] = {}
    own = set()
    for p in Path("/proc").iterdir():
        if not p.name.isdigit() or int(p.name) == os.getpid():
            continue
        pid = int(p.name)
        try:
            parents[pid] = int((p / "stat").read_text().rsplit(")", 1)[1].split()[1])
            if folder.encode() in (p / "cmdline").read_bytes():
                own.add(pid)
            elif any(os.readlink(fd).startswith(folder) for fd in (p / "fd").iterdir()):
                own.add(pid)
        except OSError:
            pass
    grew = True
    while grew:
        more = {pid for pid, parent in parents.items() if parent in own} - own
        own |= more
        grew = bool(more)
    return sorted(own)


@pytest.fixture(scope="module")
def head_and_worker():
    """``ray start --head`` and a second ``ray start`` node on 127.0.0.1, 1 CPU each.

    The nodes get a graph-cache folder of their own that stays empty as long as the
    actors follow the driver's ``PVA_CACHE_DIR`` (the tests' cache, filled by ``data``)."""
    tmp = tempfile.mkdtemp(prefix="pvaray", dir="/tmp")
    port = free_port()
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "PVA_CACHE_DIR": os.path.join(tmp, "nodes-cache")}
    common = ["--num-cpus=1", "--node-ip-address=127.0.0.1", "--disable-usage-stats"]
    try:
        run_cmd("ray", "start", "--head", f"--port={port}", f"--temp-dir={tmp}", "--include-dashboard=false", *common, env=env, timeout=120)
        run_cmd("ray", "start", f"--address=127.0.0.1:{port}", *common, env=env, timeout=120)
        yield f"127.0.0.1:{port}", os.path.join(tmp, "nodes-cache")
    finally:
        kill_until_gone(lambda: processes_of(tmp), 3)
        shutil.rmtree(tmp, ignore_errors=True)


def test_pva_infer_on_a_head_and_worker_pair(data, tmp_path, head_and_worker):
    address, nodes_cache = head_and_worker
    out = tmp_path / "out"
    proc = run_cmd("pva-infer", "--ray", address, "--workers", "2", str(data / "scenes"), "-o", str(out), *FLAGS, timeout=600)
    for i in range(SCENES):
        assert outputs(out / f"s{i}") == outputs(data / "plain" / f"s{i}"), f"scene s{i} differs"
    assert "2 workers ran" in proc.stderr and "'CPU': 2.0" in proc.stderr
    # Both actors used the driver's graph cache (loading from it, or filling it when
    # they started before anything was in it), never the nodes' own.
    assert proc.stderr.count("graph: cache)") + proc.stderr.count("graph: optimised, cached)") == 2, proc.stderr
    assert not os.path.exists(nodes_cache)


def _default_sigint():
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _view_workers(cluster: str) -> list[int]:
    """The cluster's actor processes (Ray titles them ``ray::ViewWorker``)."""
    alive = []
    for pid in processes_of(cluster):
        try:
            if Path(f"/proc/{pid}/cmdline").read_bytes().startswith(b"ray::ViewWorker"):
                alive.append(pid)
        except OSError:
            pass
    return alive


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_driver_leaves_complete_files_and_resumes(data, tmp_path, head_and_worker, sig):
    out = tmp_path / "out"
    cmd = ["pva-infer", "--ray", head_and_worker[0], "--workers", "2", str(data / "scenes"), "-o", str(out), *FLAGS]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint)
    deadline = time.time() + 300
    records = lambda: sum(len(os.listdir(d)) for d in out.glob("s*/.pva/views"))  # noqa: E731
    while time.time() < deadline and records() < 2 and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    done_before = records()
    assert 2 <= done_before < 5 * SCENES, "the run was not interrupted mid-way"
    if sig == signal.SIGINT:
        assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
        assert not partials(out)  # running views finished or were removed
    else:
        assert proc.returncode == -signal.SIGKILL
        # the cluster kills the dead driver's workers: count the views once they are gone
        cluster = os.path.dirname(head_and_worker[1])
        deadline = time.time() + 120
        while time.time() < deadline and _view_workers(cluster):
            time.sleep(0.2)
        assert not _view_workers(cluster), "the dead driver's workers are still running"
    complete = records()
    again = run_cmd(*cmd, timeout=600)
    resumed = sum(int(line.split(" resumed")[0].split(", ")[-1]) for line in again.stderr.splitlines() if " resumed from" in line)
    assert resumed == complete >= done_before
    for i in range(SCENES):
        assert outputs(out / f"s{i}") == outputs(data / "plain" / f"s{i}"), f"scene s{i} differs"
        assert not partials(out / f"s{i}")
