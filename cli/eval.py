"""``pva-eval``: :mod:`pvamvs.evaluation.cli`, plus ``--report``.

``pva-eval OUT/fused.ply --gt GT.ply --report`` also writes the scores with
precision/recall/F-score against the distance threshold to ``OUT/evaluation.json``
and rewrites ``OUT/report.html`` with them (OUT: the pva-infer folder of PRED).
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import Sequence

from pvamvs.core.cli_support import run_cli
from pvamvs.core.errors import InputError
from pvamvs.evaluation import cli as evaluation_cli


def build_parser() -> argparse.ArgumentParser:
    p = evaluation_cli.build_parser()
    p.add_argument("--report", action="store_true",
                   help="PRED is a pva-infer output's fused.ply: write its folder's evaluation.json (with the "
                   "precision/recall/F-score curve) and rewrite its report.html")
    return p


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    if not args.report:
        return evaluation_cli.run(args, parser)
    from pvamvs.pipeline.report import write_evaluation, write_report

    if args.pred is None:
        parser.error("--report needs PRED, the fused.ply of a pva-infer output folder")
    folder = os.path.dirname(os.path.abspath(args.pred))
    if not os.path.isfile(os.path.join(folder, "summary.json")):
        raise InputError(args.pred, "--report needs PRED in a pva-infer output folder (no summary.json beside it)")

    def after(metrics: dict, tau: float, header: str) -> None:
        curve = metrics.pop("curve")
        write_evaluation(folder, {
            "source": "pva-eval", "gt": os.path.abspath(args.gt), "tau": tau, "max_dist": args.max_dist, "note": header,
            "metrics": metrics, "curve": curve,
        })
        r = write_report(folder)
        print(f"{evaluation_cli.PROG}: wrote {os.path.join(folder, 'evaluation.json')} and {r.path}", file=sys.stderr)

    return evaluation_cli.run(args, parser, after)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    return run_cli(evaluation_cli.PROG, parser, lambda args: run(args, parser), argv)


if __name__ == "__main__":
    sys.exit(main())
