"""What going through Ray costs: ``pva-infer --ray`` with one worker against the plain
``pva-infer`` on the same scenes, in interleaved rounds on this machine.

    python bench/bench_cluster.py                      # 2 generated scenes, 5 views 640x480, bundled model (N=5, D=192), 3 rounds
    python bench/bench_cluster.py --two-workers        # also --ray local --workers 2 (scenes per hour)

Each configuration is the command a user types, timed as a whole (wall clock):

- ``plain``: ``pva-infer SCENE`` once per scene (onnxruntime's default threads: one
  per core, pinned), and ``plain --threads C`` (C threads, not pinned, as a Ray worker
  runs them);
- ``ray-local``: ``pva-infer --ray local --workers 1 --cpus-per-worker C FOLDER``: the
  command starts a local Ray cluster of C = all CPUs, and stops it at the end;
- ``ray-address``: ``pva-infer --ray 127.0.0.1:PORT --workers 1 --cpus-per-worker C
  FOLDER`` on a cluster started once before the rounds (``ray start --head`` on
  loopback, C CPUs, no dashboard) and stopped by this script whatever happens (only
  the processes of that cluster: never ``ray stop``, which stops every cluster of the
  user).

The rounds are interleaved (every configuration once per round, the order rotated
by one each round) so that every configuration meets the same background load; each round
gives its own ratio (ray wall - plain wall) / plain wall, and the median of the rounds
is the result. Also reported, from the runs' ``summary.json``: the median network
time per view (how hard the load hit that configuration), ``outside`` = wall minus
the time spent in views and fusion (start-up, model loads, Python, Ray: what the
configuration adds around the same work, less exposed to the load than the wall
time), and for the Ray runs the start-up until every actor held its model and the
per-view overhead (the driver's round trip of a view task minus the worker's own time
on it). The graph cache (``PVA_CACHE_DIR``) is a folder of this run, filled before the
first round, so every configuration loads the model the same way. Outputs of every
Ray run are compared byte for byte with the plain run's (summary and report left out:
timings, dates).

Measured 2026-12-17 on a 2-core x86_64 CPU (ray 2.61, onnxruntime 1.32) with
``python bench/bench_cluster.py`` while other jobs kept the load average at 8.0-16.6
(median 10.4):

    run                wall s  net s/view  outside s  vs plain, per round (median)   start-up s  overhead/view  bytes equal
    plain               185.7       17.38        8.4  -                              -           -              -
    plain --threads 2   251.9       21.34       11.0  -                              -           -              yes
    ray-local           200.8       16.63       22.0  -13.7% +8.1% -6.6% (-6.6%)     17.5        9.5 ms         yes
    ray-address         134.1       12.64        8.0  -43.7% -15.1% -14.5% (-15.1%)  5.5         7.1 ms         yes

A second run (load 8.8-12.7, without the ``--threads`` row): medians -24.5% and
-21.9%. The 10% target is met by ``--ray ADDRESS`` (no fixed cost beyond the plain
commands', ~7-11 ms per view) and, on these runs, by ``--ray local``, whose cluster
start costs +13.6 s per command (outside 22.0 against 8.4 s): within 10% only while
the plain run takes more than ~140 s at this load. The network time per view differs
between configurations by more than Ray's whole cost (same code, same bytes): the
load, not Ray, sets the wall times. What the numbers mean: docs/cluster.md.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import fmt_table, kill_until_gone  # noqa: E402

ENV = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}


def timed(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
    return time.perf_counter() - t0


def outputs(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name not in ("summary.json", "report.html") and ".pva" not in p.parts
    }


def summaries(folder: Path) -> list[dict]:
    return [json.loads(s.read_text()) for s in sorted(folder.rglob("summary.json"))]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def session_members(sid: int) -> list[int]:
    """Processes of session ``sid``: the head started in its own session and
    everything it spawned (Ray's processes do not leave the session)."""
    pids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if int((p / "stat").read_text().rsplit(")", 1)[1].split()[3]) == sid:
                    pids.append(int(p.name))
            except (OSError, ValueError, IndexError):
                pass
    return pids


class Head:
    """``ray start --head`` on loopback in a session of its own; :meth:`stop` kills that
    session's processes (and nothing else)."""

    def __init__(self, cpus: int, env: dict):
        self.temp = tempfile.mkdtemp(prefix="pvaray", dir="/tmp")  # Ray's socket paths must stay short
        self.address = f"127.0.0.1:{free_port()}"
        self.proc = subprocess.Popen(
            ["ray", "start", "--head", f"--port={self.address.split(':')[1]}", f"--num-cpus={cpus}", "--node-ip-address=127.0.0.1",
             "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={self.temp}"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
        )
        try:
            out, _ = self.proc.communicate(timeout=180)
        except BaseException:
            self.stop()
            raise
        if self.proc.returncode != 0:
            self.stop()
            raise SystemExit(f"ray start --head failed:\n{out[-3000:]}")

    def stop(self) -> None:
        kill_until_gone(lambda: session_members(self.proc.pid), 5)
        shutil.rmtree(self.temp, ignore_errors=True)


def measure(out: Path, cmds: list[list[str]], env: dict) -> dict:
    """One configuration's commands, writing under ``out`` (emptied first)."""
    shutil.rmtree(out, ignore_errors=True)
    wall = sum(timed(cmd, env) for cmd in cmds)
    runs = summaries(out)
    views = [v["seconds"] for s in runs for v in s["views"]]
    busy = sum(views) + sum(s["fusion"]["seconds"] for s in runs if s.get("fusion"))
    row: dict = {"wall": wall, "views": views, "outside": wall - busy, "startup": None, "overhead": None}
    clusters = [s["cluster"] for s in runs if "cluster" in s]
    if clusters:
        row["startup"] = clusters[0]["startup_seconds"]
        row["overhead"] = statistics.median(c["view_overhead_seconds"] for c in clusters)
    return row


def med(values: list[float]) -> float:
    return statistics.median(values)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", type=int, default=2)
    p.add_argument("--views", type=int, default=5)
    p.add_argument("--size", default="640x480")
    p.add_argument("--levels", type=int, default=1, help="pyramid levels (1: the network alone per view, the overhead target)")
    p.add_argument("--cpus", type=int, default=os.cpu_count() or 1)
    p.add_argument("--repeat", type=int, default=3, help="interleaved rounds; per-round ratios and their median are reported")
    p.add_argument("--two-workers", action="store_true", help="also --ray local --workers 2 (1 CPU each)")
    p.add_argument("--keep", help="work folder to keep (default: a temporary one, removed)")
    args = p.parse_args()
    work = Path(args.keep or tempfile.mkdtemp(prefix="bench-cluster-"))
    scenes = work / "scenes"
    for i in range(args.scenes):
        if not (scenes / f"s{i}").is_dir():
            subprocess.run(["pva-synth", "scene", str(scenes / f"s{i}"), "--seed", str(100200 + i), "--views", str(args.views),
                            "--size", args.size, "--depth-num", "192"], check=True, capture_output=True)
    env = {**ENV, "PVA_CACHE_DIR": str(work / "cache")}
    subprocess.run([sys.executable, "-c", "from pvamvs.runtime.onnx_model import DepthModel; from pvamvs.runtime.bundled import bundled_model_path; "
                    "DepthModel(bundled_model_path())"], check=True, env=env)  # the graph cache, filled once for everyone
    flags = ["--levels", str(args.levels), "--no-preview"]
    names = [f"s{i}" for i in range(args.scenes)]
    loads: list[float] = []
    head = None
    # SIGTERM (a killed bench) unwinds through the finally below like Ctrl-C does.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    try:
        head = Head(args.cpus, env)

        def ray_cmd(address: str, workers: int) -> list[list[str]]:
            return [["pva-infer", "--ray", address, "--workers", str(workers), "--cpus-per-worker", str(max(1, args.cpus // workers)),
                     str(scenes), "-o", str(work / "out"), *flags]]

        configs = {
            "plain": [["pva-infer", str(scenes / s), "-o", str(work / "out" / s), *flags] for s in names],
            # onnxruntime pins its threads when their number is left to it (a plain
            # run's default) and not when it is given (a Ray worker's): the plain run
            # with --threads C runs the network exactly as a worker does.
            f"plain --threads {args.cpus}": [["pva-infer", str(scenes / s), "-o", str(work / "out" / s), "--threads", str(args.cpus), *flags] for s in names],
            "ray-local": ray_cmd("local", 1),
            "ray-address": ray_cmd(head.address, 1),
        }
        if args.two_workers:
            configs["ray-local-2"] = ray_cmd("local", 2)
        rows: dict[str, list[dict]] = {k: [] for k in configs}
        order = list(configs)
        for r in range(args.repeat):
            turn = order[r % len(order):] + order[: r % len(order)]
            ref: dict | None = None
            done: dict[str, dict] = {}
            for name in turn:
                row = measure(work / "out", configs[name], env)
                row["files"] = {s: outputs(work / "out" / s) for s in names}
                if name == "plain":
                    ref = row["files"]
                done[name] = row
                loads.append(os.getloadavg()[0])
            for name, row in done.items():
                row["equal"] = row.pop("files") == ref
                rows[name].append(row)
            print(f"round {r + 1}: " + ", ".join(f"{n} {done[n]['wall']:.1f} s" for n in turn) + f"; load {loads[-1]:.1f}", flush=True)
    finally:
        if head is not None:
            head.stop()
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    views = args.scenes * args.views
    table = []
    for name, runs in rows.items():
        ray = name.startswith("ray")
        cells = [name, f"{med([x['wall'] for x in runs]):.1f}", f"{3600 * args.scenes / med([x['wall'] for x in runs]):.1f}",
                 f"{med([v for x in runs for v in x['views']]):.2f}", f"{med([x['outside'] for x in runs]):.1f}"]
        for base in ("plain", f"plain --threads {args.cpus}"):
            ratios = [(x["wall"] - b["wall"]) / b["wall"] for x, b in zip(runs, rows[base])]
            cells.append(" ".join(f"{100 * q:+.1f}%" for q in ratios) + f" (median {100 * med(ratios):+.1f}%)" if ray else "-")
        cells += [f"{med([x['startup'] for x in runs]):.1f}" if ray else "-", f"{1000 * med([x['overhead'] for x in runs]):.1f}" if ray else "-",
                  "yes" if all(x["equal"] for x in runs) else "NO"]
        table.append(cells)
    print(f"{args.scenes} scenes x {args.views} views {args.size}, levels {args.levels}, bundled model (N=5, D=192), {args.cpus} CPUs, "
          f"{args.repeat} interleaved rounds; load average (1 min) during the runs {min(loads):.1f}-{max(loads):.1f}, median {med(loads):.1f}")
    print(fmt_table(["run", "wall s (median)", "scenes/hour", "net s/view", "outside s", "vs plain, per round",
                     f"vs plain --threads {args.cpus}, per round", "start-up s", "overhead ms/view", "bytes equal"], table))
    print(f"outside: wall minus the time in views and fusion; start-up: until every actor held its model; {views} views per run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
