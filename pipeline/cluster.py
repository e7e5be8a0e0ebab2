"""Many scenes over a Ray cluster (``pva-infer --ray``), with the files a single run writes.

Ray is an optional extra (``pip install 'pvamvsnet[cluster]'``) and is imported only
inside :func:`reconstruct_on_ray`; importing this module imports no Ray.

How the work is split and moved:

- The driver plans every scene exactly as :func:`~pvamvs.pipeline.infer.infer_scene`
  does (:func:`plan_scene`: sources, completion keys, views a previous run finished,
  ``pair.txt``), then hands one task per *reference view* to a pool of
  :class:`ViewWorker` actors. A task runs all pyramid levels of its view: the
  completion record (``OUT/.pva/views/%08d.json``) covers all levels of a view, a
  level-k pass costs about 4^-k of level 0 (splitting them would add at most a third
  more parallelism while each level task would re-read and re-decode the view's
  images), and the levels of one view share the worker's image cache.
- Each actor loads the model once and keeps it, with its feature cache and the
  current scene's image cache, for its life. It asks for ``num_gpus=1`` when the run
  uses a GPU provider, else for ``--cpus-per-worker`` CPUs (which are also its
  onnxruntime threads).
- The scene (cameras, paths: kilobytes) goes to the actors once per scene through the
  object store; the images are read by the actor from the scene folder. Depth maps
  go through the *output folder*, not the object store: each actor writes its view's
  files atomically and then its completion record (the same ``run_view`` the local
  loop calls), and returns only a small :class:`ViewRecord`. The folder already is
  the durable record resume relies on, so a view is done exactly when its record is
  written, whichever process dies afterwards; the object store would hold a second
  copy that dies with the driver. On a multi-node cluster, OUT (and the scene and
  model files) must be on a filesystem every node sees.
- Once a scene's views are done, its fusion runs as one more task on the pool: it
  reads the maps back from OUT (what a resumed single run does) and calls the same
  :func:`fuse_result`. A fusion task is an actor task so that it uses the CPUs the
  actors already hold (a separate Ray task would wait for CPUs the actors never free).

Start-up: a command pays for the cluster (``--ray local`` starts one: several
seconds of Ray's own processes), the driver's model (it plans: file hash, N,
sampling) and each actor's model. The three overlap: the driver plans its scenes in
a thread while ``ray.init`` runs, and the actors are created as soon as the cluster
answers (as many as the scenes could use; ones the plan leaves idle are killed), so
they load their model while the driver finishes planning. Actors load the model
through the optimised-graph cache (:mod:`pvamvs.runtime.session_cache`, ~10x faster
than optimising): with the driver's ``PVA_CACHE_DIR`` when it sets one (workers
started by ``ray start`` do not inherit the driver's environment), else the
worker's own default cache folder.

Fault tolerance: actors are created with ``max_restarts`` and ``max_task_retries``, so
a worker process that dies mid-view is restarted (by Ray, on any node with room) and
the view task is run again from scratch; files are only ever renamed into place, so
the half-done view leaves nothing but a temporary ``.*.part*`` file that the next
run's :func:`prepare_output` removes. On Ctrl-C the driver lets running views finish
(up to ``DRAIN_SECONDS``), removes temporary files and exits 130; a re-run skips
every view with a completion record.
"""
from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import os
import statistics
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from pvamvs.core.errors import InputError
from pvamvs.core.progress import Progress
from pvamvs.fusion.filter_fuse import FusionOptions
from pvamvs.fusion.mmp import MMPOptions
from pvamvs.pipeline.fuse import FuseReport, fuse_result
from pvamvs.pipeline.infer import (
    ImageCache,
    InferOptions,
    ScenePlan,
    SceneResult,
    ViewRecord,
    load_done_view,
    plan_scene,
    run_view,
    write_summary,
)
from pvamvs.pipeline.options import ClusterOptions
from pvamvs.pipeline.reconstruction import Reconstruction, ReconstructOptions, fusion_summary
from pvamvs.pipeline.report import write_report
from pvamvs.pipeline.resume import locked_output, remove_partials
from pvamvs.runtime.onnx_model import DepthModel
from pvamvs.runtime.scene import Scene
from pvamvs.runtime.session_cache import CACHE_ENV, default_cache_dir

RETRIES = 4  # restarts of a dead worker, and re-runs of the view it was running
DRAIN_SECONDS = 120.0


@dataclass
class WorkerShare:
    index: int
    node: str
    pids: list[int]
    views: int = 0
    fusions: int = 0
    seconds: float = 0.0
    load_seconds: float = 0.0  # the actor's model load, and where its graph came from
    graph: str = ""


@dataclass
class ClusterRun:
    """One :class:`Reconstruction` per scene (``points``/``colors`` when fused) and
    who did what."""

    scenes: dict[str, Reconstruction] = field(default_factory=dict)
    workers: list[WorkerShare] = field(default_factory=list)
    resources: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0
    startup_seconds: float = 0.0  # until every actor held its model: the fixed cost of a command


class ViewWorker:
    """The body of a Ray actor: one model for its life, views and fusions on request.

    ``cache`` is ``(True, folder or None)`` to use the driver's graph-cache setting,
    ``(False, None)`` for this process's own default."""

    def __init__(self, model_path: str, provider: str, threads: int, index: int, cache: tuple[bool, str | None] = (False, None)):
        chosen, folder = cache
        kw = {"cache_dir": folder} if chosen else {}
        self.model = DepthModel(model_path, provider=provider, threads=threads, **kw)
        self.index = index
        self.scene_id: str | None = None
        self.cache: ImageCache | None = None

    def describe(self) -> dict:
        import ray

        return {"index": self.index, "pid": os.getpid(), "node": ray.util.get_node_ip_address(), "provider": self.model.provider,
                "load_seconds": self.model.load_seconds, "graph": self.model.graph_source}

    def pid(self) -> int:
        return os.getpid()

    def _cache(self, scene_id: str, scene: Scene, max_size: int | None) -> ImageCache:
        if self.scene_id != scene_id or self.cache is None:
            self.scene_id, self.cache = scene_id, ImageCache(scene, max_size)
        return self.cache

    def view(self, scene_id: str, scene: Scene, plan: ScenePlan, ref: int, options: InferOptions) -> dict:
        t0 = time.perf_counter()
        record, _ = run_view(self.model, self._cache(scene_id, scene, options.max_size), plan, ref, options, scene.view_name(ref))
        return {"scene": scene_id, "record": record, "worker": self.index, "pid": os.getpid(), "seconds": time.perf_counter() - t0}

    def fuse(self, scene_id: str, scene: Scene, plan: ScenePlan, levels: int, fusion: FusionOptions, mmp: MMPOptions, max_size: int | None) -> dict:
        t0 = time.perf_counter()
        if self.scene_id == scene_id:
            self.scene_id = self.cache = None
        result = SceneResult(plan.out_dir)
        for ref in plan.refs:
            if plan.sources[ref][0]:
                for k, maps in load_done_view(plan.out_dir, ref, levels).items():
                    result.maps.setdefault(k, {})[ref] = maps
        report = fuse_result(result, scene, os.path.join(plan.out_dir, "fused.ply"), fusion, mmp, max_size)
        return {"scene": scene_id, "report": report, "worker": self.index, "pid": os.getpid(), "seconds": time.perf_counter() - t0}


@dataclass
class _Scene:
    name: str
    scene: Scene
    plan: ScenePlan
    result: SceneResult
    scene_ref: Any = None  # ObjectRefs of scene and plan
    plan_ref: Any = None
    by_worker: dict[int, int] = field(default_factory=dict)
    left: int = 0  # views in flight or queued
    fused: FuseReport | None = None
    fusion_seconds: float = 0.0
    overheads: list[float] = field(default_factory=list)  # per view: round trip minus the worker's own time


def _connect(ray, address: str | None, local_cpus: int) -> bool:
    """ray.init as asked; True when this call started Ray (and must shut it down)."""
    if ray.is_initialized():
        return False
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    if address == "local":
        ray.init(address="local", num_cpus=local_cpus, **kw)
    elif address:
        ray.init(address=address, **kw)
    else:
        ray.init(**kw)
    return True


def _uses_gpu(provider: str, resources: dict) -> bool:
    return provider == "cuda" or (provider == "auto" and resources.get("GPU", 0) >= 1)


def reconstruct_on_ray(
    model_path: str,
    scenes: list[tuple[str, Scene, str]],
    options: ReconstructOptions | None = None,
    cluster: ClusterOptions | None = None,
    provider: str = "auto",
    progress: Progress | None = None,
    say=None,
) -> ClusterRun:
    """Every ``(name, scene, out_dir)`` as :func:`reconstruct` would write it, the
    views spread over Ray actors. Raises InputError for bad input, like ``reconstruct``.

    The driver holds every output folder's lock for the run, as a plain run does, so
    a second command on the same folders stops with one line. (The memory check of a
    plain run is left out: the workers' memory is on other nodes.)"""
    overwrite = (options or ReconstructOptions()).infer.overwrite
    with contextlib.ExitStack() as held:
        for _, _, out_dir in scenes:
            held.enter_context(locked_output(os.path.abspath(out_dir), overwrite))
        return _reconstruct_on_ray(model_path, scenes, options, cluster, provider, progress, say)


def _worker_cache() -> tuple[bool, str | None]:
    """The graph-cache setting the actors use: the driver's ``PVA_CACHE_DIR`` when it
    sets one (a process started by ``ray start`` has the environment of that
    command, not the driver's), else each worker's own default."""
    return (True, default_cache_dir()) if CACHE_ENV in os.environ else (False, None)


def _plan(model_path: str, scenes: list[tuple[str, Scene, str]], options: InferOptions) -> tuple[DepthModel, dict[str, _Scene]]:
    """The driver's model and every scene's plan (what ``infer_scene`` does before its first view)."""
    # The driver's copy of the model only plans (file hash, N, sampling): one thread, CPU.
    planner = DepthModel(model_path, provider="cpu", threads=1)
    jobs: dict[str, _Scene] = {}
    for name, scene, out_dir in scenes:
        plan = plan_scene(planner, scene, os.path.abspath(out_dir), options)
        result = SceneResult(plan.out_dir, warnings=plan.warnings)
        result.resumed = sorted(plan.done)
        result.skipped = {r: plan.sources[r][1] for r in plan.refs if not plan.sources[r][0]}
        jobs[name] = _Scene(name, scene, plan, result)
    return planner, jobs


def _reconstruct_on_ray(model_path, scenes, options, cluster, provider, progress, say) -> ClusterRun:
    if importlib.util.find_spec("ray") is None:
        raise InputError(None, "--ray needs Ray: pip install 'pvamvsnet[cluster]'")
    t0 = time.perf_counter()
    options = options or ReconstructOptions()
    cluster = cluster or ClusterOptions()
    say = say or (lambda text: None)
    model_path = os.path.abspath(model_path)
    # Planning (the driver's model load, above all) runs while Ray imports and the
    # cluster starts or answers; it touches no Ray state.
    with ThreadPoolExecutor(1, thread_name_prefix="pva-plan") as pool:
        planning = pool.submit(_plan, model_path, scenes, options.infer)
        import ray

        want = cluster.workers or 0
        started = _connect(ray, cluster.address, max(1, want) * cluster.cpus_per_worker if want else os.cpu_count() or 1)
        run = ClusterRun()
        actors: list = []
        jobs: dict[str, _Scene] = {}
        try:
            resources = ray.cluster_resources()
            run.resources = {k: v for k, v in resources.items() if k in ("CPU", "GPU")}
            gpu = _uses_gpu(provider, resources)
            if gpu:
                fit = int(resources.get("GPU", 0))
                ask: dict[str, Any] = {"num_gpus": 1, "num_cpus": cluster.cpus_per_worker}
            else:
                fit = int(resources.get("CPU", 1) // cluster.cpus_per_worker)
                ask = {"num_cpus": cluster.cpus_per_worker}
            # Views the scenes could have (the plan may find some done): actors start
            # loading their model now, while the driver may still be planning.
            most = sum(1 for _, scene, _ in scenes for r in scene.reference_ids() if scene.pairs[r])
            n = max(1, min(want or max(1, fit), most or 1))
            remote = ray.remote(ViewWorker).options(max_restarts=RETRIES, max_task_retries=RETRIES, **ask)
            worker_provider = provider if provider != "auto" or not gpu else "cuda"
            cache = _worker_cache()
            actors = [remote.remote(model_path, worker_provider, cluster.cpus_per_worker, i, cache) for i in range(n)]
            planner, jobs = planning.result()
            todo = [(name, ref) for name, job in jobs.items() for ref in job.plan.todo()]
            n = max(1, min(n, len(todo) or 1))
            for a in actors[n:]:  # views a previous run finished need no worker
                ray.kill(a)
            actors = actors[:n]
            if n > max(fit, 1):
                say(f"warning: {n} workers asked for, the cluster has room for {fit}; the rest wait for resources")
            progress = progress or Progress(sum(len(job.plan.refs) for job in jobs.values()), enabled=False)
            for job in jobs.values():
                for ref in job.plan.refs:
                    if ref not in job.plan.todo():
                        progress.step(f"{job.name} view {ref} {'skipped' if ref in job.result.skipped else 'done before'}")
                job.left = len(job.plan.todo())
            fusion, mmp = options.resolved(planner)
            fusion = dataclasses.replace(fusion, workers=options.threads or cluster.cpus_per_worker)
            for job in jobs.values():
                job.scene_ref, job.plan_ref = ray.put(job.scene), ray.put(job.plan)
            infos = ray.get([a.describe.remote() for a in actors])
            run.startup_seconds = time.perf_counter() - t0
            run.workers = [WorkerShare(i, d["node"], [d["pid"]], load_seconds=d["load_seconds"], graph=d["graph"]) for i, d in enumerate(infos)]
            worker_provider_name = infos[0]["provider"]
            _dispatch(ray, actors, jobs, todo, options, fusion, mmp, planner, worker_provider_name, run, progress, say)
        finally:
            for a in actors:
                try:
                    ray.kill(a)
                except Exception:
                    pass
            if started:
                ray.shutdown()
            for job in jobs.values():
                remove_partials(job.plan.out_dir)
    run.seconds = time.perf_counter() - t0
    return run


def _dispatch(ray, actors, jobs, todo, options, fusion, mmp, planner, worker_provider_name, run, progress, say) -> None:
    """Every view, then each scene's fusion, on the actors; a scene's summary as soon as it is done."""
    queue: list[tuple[str, str, int]] = [("view", name, ref) for name, ref in todo]
    queue = [("fuse", name, -1) for name, job in jobs.items() if job.left == 0 and options.fuse] + queue
    idle = list(range(len(actors)))
    inflight: dict[Any, tuple[int, str, str, int, float]] = {}

    def submit(i: int, kind: str, name: str, ref: int) -> None:
        job = jobs[name]
        # ObjectRefs as top-level arguments: each node fetches the scene and plan once.
        if kind == "view":
            fut = actors[i].view.remote(name, job.scene_ref, job.plan_ref, ref, options.infer)
        else:
            fut = actors[i].fuse.remote(name, job.scene_ref, job.plan_ref, options.infer.levels, fusion, mmp, options.infer.max_size)
        inflight[fut] = (i, kind, name, ref, time.perf_counter())

    try:
        while queue or inflight:
            while queue and idle:
                kind, name, ref = queue.pop(0)
                submit(idle.pop(0), kind, name, ref)
            ready, _ = ray.wait(list(inflight), num_returns=1)
            fut = ready[0]
            i, kind, name, ref, sent = inflight.pop(fut)
            idle.append(i)
            try:
                out = ray.get(fut)
            except ray.exceptions.RayTaskError as e:
                cause = getattr(e, "cause", None)
                if isinstance(cause, InputError):
                    raise cause from None
                raise
            share = run.workers[i]
            if out["pid"] not in share.pids:
                share.pids.append(out["pid"])  # the actor was restarted
            share.seconds += out["seconds"]
            job = jobs[name]
            if kind == "view":
                share.views += 1
                record: ViewRecord = out["record"]
                job.result.views.append(record)
                job.overheads.append(time.perf_counter() - sent - out["seconds"])
                job.by_worker[i] = job.by_worker.get(i, 0) + 1
                job.left -= 1
                progress.step(f"{name} view {ref} (worker {i})")
                if job.left == 0 and options.fuse:
                    queue.insert(0, ("fuse", name, -1))
            else:
                share.fusions += 1
                job.fused, job.fusion_seconds = out["report"], out["seconds"]
            if job.left == 0 and (job.fused is not None or not options.fuse):
                _finish(job, planner, fusion, worker_provider_name, run, options)
    except KeyboardInterrupt:
        say(f"interrupted: letting {len(inflight)} running task(s) finish (at most {DRAIN_SECONDS:.0f} s)")
        if inflight:
            ray.wait(list(inflight), num_returns=len(inflight), timeout=DRAIN_SECONDS)
        raise


def _finish(job: _Scene, planner: DepthModel, fusion: FusionOptions, provider: str, run: ClusterRun, options: ReconstructOptions) -> None:
    """summary.json of a finished scene, written by the driver."""
    order = {r: k for k, r in enumerate(job.plan.refs)}
    job.result.views.sort(key=lambda v: order[v.ref])
    rec = Reconstruction(job.result)
    extra: dict[str, Any] = {"provider": provider}
    if job.fused is not None:
        rec.fused, rec.fusion_options = job.fused, fusion
        extra["fusion"] = fusion_summary(job.fused, fusion, job.fusion_seconds)
    extra["cluster"] = {
        "workers": len(run.workers), "resources": run.resources,
        "views_per_worker": {str(i): job.by_worker.get(i, 0) for i in range(len(run.workers))},
        # Ray's cost per view (scheduling, arguments, the small result; a restarted
        # view counts its lost attempt), and the command's start-up until every actor held its model.
        "view_overhead_seconds": statistics.median(job.overheads) if job.overheads else None,
        "startup_seconds": run.startup_seconds,
    }
    rec.summary = write_summary(os.path.join(job.plan.out_dir, "summary.json"), planner, job.scene, job.result, extra)
    if options.report:
        rec.report = write_report(job.plan.out_dir)
    run.scenes[job.name] = rec
