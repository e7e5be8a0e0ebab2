"""Is a candidate model better than the bundled one, and worse on no case? The re-bundling rule.

    python training/against_bundled.py MODEL.onnx [--temple SCENE --bbox X0 Y0 Z0 X1 Y1 Z1] [--tolerance F] [--cases N]

Runs ``pva-demo --onnx MODEL.onnx`` on each scene that ``runtime/data/default.json``
records the bundled model's score for (the demo arcs, and the holdout scenes with both
rigs) at the candidate's own calibrated threshold, and prints its F beside the recorded
one. With ``--temple``, both models also reconstruct that real scene with the defaults
(``pva-infer --bbox ...``) and the fused points within 5 mm of the box are counted.

The rule: no scene's F more than ``--tolerance`` (0.01) below the recorded F, the mean
change not negative, and on the temple at least as many points with at least as large a
share near the box; better means a higher mean F or, with ``--temple``, more points or a
larger share there. The tolerance is the noise of the measure: one epoch of a run to the
next moves single scenes' F by up to 0.01 while the mean holds (``docs/training.md``,
"Sparse rings and the source rule"), so demanding no scene lower at all refuses a model
that is better on real photos and equal on the renders. ``--tolerance 0`` is that strict rule.
Exit status 0 when the candidate passes, 1 when it does not, 2 for bad input.
``training/bundle.py`` applies the same rule before it replaces the bundled model.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass

import numpy as np

from pvamvs.core.cli_support import nonneg_float, positive, run_cli
from pvamvs.core.errors import InputError
from pvamvs.core.ply import read_ply
from pvamvs.evaluation.box import distance_to_box

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RECORD = os.path.join(REPO, "runtime", "data", "default.json")
NOT_BETTER = 1
# One epoch to the next of the same run moves single scenes' F by up to this much.
TOLERANCE = 0.01


@dataclass(frozen=True)
class Case:
    """A pva-demo scene: its seed, object mix and rig (the key default.json records it under)."""

    seed: int
    mix: str
    rig: str

    @property
    def key(self) -> str:
        return str(self.seed) if self.mix == "demo" else f"{self.seed} {self.rig}"

    def demo_args(self) -> list[str]:
        return ["--seed", str(self.seed)] + ([] if self.mix == "demo" else ["--mix", self.mix, "--rig", self.rig])


def recorded_cases(record: dict) -> list[tuple[Case, float]]:
    """(case, recorded F) for every scene of the bundled model's record."""
    cases = [(Case(int(k), "demo", "arc"), v["fscore"]) for k, v in record.get("demo_seeds", {}).items()]
    for k, v in record.get("holdout", {}).items():
        seed, rig = k.split()
        cases.append((Case(int(seed), "holdout", rig), v["fscore"]))
    return cases


def demo_scores(onnx: str, case: Case) -> dict:
    """pva-demo's scores of ``onnx`` on one case (the fields default.json records)."""
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(["pva-demo", "--onnx", onnx, "-o", tmp, "--overwrite", "--no-report", *case.demo_args()],
                       check=True, stdout=subprocess.DEVNULL)
        with open(os.path.join(tmp, "summary.json")) as f:
            s = json.load(f)
    c = s["cloud"] or {}
    return {"fscore": c.get("fscore", 0.0), "precision": c.get("precision"), "recall": c.get("recall"),
            "accuracy": c.get("accuracy"), "completeness": c.get("completeness"), "points": s["points"],
            "depth_median_relative_error": s["depth_median_relative_error"], "tau": s["tau"]}


def temple_count(onnx: str | None, scene: str, bbox: list[float], within: float = 0.005) -> tuple[int, float]:
    """(fused points, share within ``within`` of the box) of ``pva-infer`` with the defaults
    (the bundled model where ``onnx`` is None)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "out")
        model = ["--onnx", onnx] if onnx else []
        subprocess.run(["pva-infer", *model, scene, "-o", out, "--bbox", *map(str, bbox), "--no-report", "--no-preview"],
                       check=True, stdout=subprocess.DEVNULL)
        xyz = np.asarray(read_ply(os.path.join(out, "fused.ply"))[0], np.float64)
    if not len(xyz):
        return 0, 0.0
    return len(xyz), float(np.mean(distance_to_box(xyz[:, :3], bbox) <= within))


def passes(pairs: list[tuple[float, float]], temple: tuple[tuple[int, float], tuple[int, float]] | None,
           tolerance: float = TOLERANCE) -> bool:
    """The rule on (candidate F, recorded F) per scene and, on the temple, ((candidate
    points, share), (bundled points, share)): no scene lower by more than ``tolerance``,
    the mean not lower, the temple's count and share not lower; and better somewhere:
    the temple's count or share higher, or (without it) the mean F higher."""
    if not pairs:
        return False
    changes = [new - old for new, old in pairs]
    if min(changes) < -tolerance or sum(changes) < 0:
        return False
    if temple is not None:
        (n_new, s_new), (n_old, s_old) = temple
        if n_new < n_old or s_new < s_old:
            return False
        if n_new > n_old or s_new > s_old:
            return True
    return sum(changes) > 0


def compare(args) -> int:
    if not os.path.isfile(args.onnx):
        raise InputError(args.onnx, "no such model file")
    with open(args.record) as f:
        record = json.load(f)
    cases = recorded_cases(record)[: args.cases]
    if not cases:
        raise InputError(args.record, "records no pva-demo scores (demo_seeds, holdout)")
    if args.temple and not os.path.isdir(args.temple):
        raise InputError(args.temple, "no such scene folder")
    if args.temple and not args.bbox:
        raise InputError(args.temple, "--temple needs --bbox, the object's box")
    pairs = []
    print(f"{'scene':<22} {'bundled F':>9} {'candidate F':>11} {'change':>7}", flush=True)
    for case, old in cases:
        new = demo_scores(args.onnx, case)["fscore"]
        pairs.append((new, old))
        print(f"{case.mix + ' ' + case.key:<22} {old:9.4f} {new:11.4f} {new - old:+7.4f}", flush=True)
    temple = None
    if args.temple:
        temple = (temple_count(args.onnx, args.temple, args.bbox), temple_count(None, args.temple, args.bbox))
        for name, (n, share) in zip(("candidate", "bundled"), temple):
            print(f"{os.path.basename(os.path.normpath(args.temple))}, {name}: {n} points, {share:.2%} within 5 mm of the box")
    changes = np.array([new - old for new, old in pairs])
    ok = passes(pairs, temple, args.tolerance)
    print(f"{len(pairs)} scenes: {int(np.sum(changes >= 0))} not lower, mean change {changes.mean():+.4f}, "
          f"lowest {changes.min():+.4f} (tolerance {args.tolerance}); passes the rule: {'yes' if ok else 'no'}")
    return 0 if ok else NOT_BETTER


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("onnx", help="the candidate model (pva-export's file)")
    p.add_argument("--record", default=RECORD, help="the bundled model's record (default runtime/data/default.json)")
    p.add_argument("--tolerance", type=nonneg_float, default=TOLERANCE,
                   help=f"how far below its recorded F a scene may fall (default {TOLERANCE}; 0: none lower)")
    p.add_argument("--cases", type=positive(int), help="only the first N recorded scenes (a quick look; the rule needs all)")
    p.add_argument("--temple", help="a real scene folder to count both models' fused points on (e.g. Middlebury's templeSparseRing)")
    p.add_argument("--bbox", type=float, nargs=6, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"), help="that scene's object box")
    return p


def main(argv=None) -> int:
    return run_cli("against_bundled.py", parser(), compare, argv)


if __name__ == "__main__":
    sys.exit(main())
