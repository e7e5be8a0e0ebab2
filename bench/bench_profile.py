"""Where a pva-infer run spends its network time: onnxruntime's profiler, per op type.

    python bench/bench_profile.py SCENE [pva-infer options]
    python bench/bench_profile.py ../shared/data/mvsnet_format/temple --onnx M.onnx --levels 1 --no-fusion

Runs ``pva-infer`` in this process with onnxruntime's profiling switched on for the
model's session (an empty graph cache, so the profile covers a first run), then prints
per reference view: the time of each loop (``Scan``/``Loop``, with its own overhead
apart from its body's kernels), of the outer graph, and the op types that take the
most time inside them. Profiling adds a small per-node cost; compare shares, not
seconds, with unprofiled runs.

Loops are named in graph order: in a VA-MVSNet or MVSNet export ``loop0`` is the
feature net over the views to compute, ``scan1`` the cost volume's chunk stream
(warping, aggregation and the first convolutions' taps), the other ``scan*`` the
regulariser's convolutions over whole finer volumes.
"""
from __future__ import annotations

import collections
import glob
import json
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import fmt_table  # noqa: E402


def profiled_run(argv: list[str], folder: str) -> str:
    """The profile file of ``pva-infer argv`` (the largest one written: the model's session)."""
    import onnxruntime as ort

    plain = ort.SessionOptions

    def profiling_options():
        opts = plain()
        opts.enable_profiling = True
        opts.profile_file_prefix = os.path.join(folder, "ort")
        return opts

    from pvamvs.cli.infer import main

    ort.SessionOptions = profiling_options
    try:
        rc = main(argv)
    finally:
        ort.SessionOptions = plain
    if rc:
        raise SystemExit(rc)
    return max(glob.glob(os.path.join(folder, "ort*.json")), key=os.path.getsize)


def summarize(path: str, top: int = 12) -> tuple[list[list], list[list], int]:
    events = json.load(open(path))
    runs = [e for e in events if e.get("cat") == "Session" and e["name"] == "model_run"]
    n = max(1, len(runs))
    part = collections.Counter()   # loop or "outer graph": kernels including their bodies'
    inner = collections.Counter()  # a loop's body kernels
    ops = collections.Counter()    # (part, op type)
    for e in events:
        if e.get("cat") != "Node" or not e["name"].endswith("_kernel_time"):
            continue
        name = e["name"][: -len("_kernel_time")]
        head, _, rest = name.partition("/")
        looped = head.startswith(("scan", "loop"))
        if looped and rest:
            inner[head] += e["dur"]
            ops[(head, e["args"]["op_name"])] += e["dur"]
        else:
            key = head if looped else "outer graph"
            part[key] += e["dur"]
            if not looped:
                ops[(key, e["args"]["op_name"])] += e["dur"]
    total = sum(e["dur"] for e in runs) or 1
    parts = [[k, f"{part[k] / n / 1e3:.0f}", f"{100 * part[k] / total:.1f}%", f"{(part[k] - inner[k]) / n / 1e3:.0f}"]
             for k in sorted(part, key=lambda k: -part[k])]
    rows = [[k, op, f"{d / n / 1e3:.0f}", f"{100 * d / total:.1f}%"] for (k, op), d in ops.most_common(top)]
    return parts, rows, len(runs)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    with tempfile.TemporaryDirectory(prefix="pva-profile-") as tmp:
        os.environ["PVA_CACHE_DIR"] = os.path.join(tmp, "cache")
        if "-o" not in argv and "--out" not in argv:
            argv += ["-o", os.path.join(tmp, "out")]
        parts, rows, runs = summarize(profiled_run(argv, tmp))
    print(f"\n{runs} network calls; ms per call, share of the calls' time")
    print(fmt_table(["part", "ms", "share", "own ms (loop overhead)"], parts))
    print()
    print(fmt_table(["part", "op type", "ms", "share"], rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
