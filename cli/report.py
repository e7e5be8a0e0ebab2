"""``pva-report OUT [-o FILE] [--max-points N]``: the page of an existing output folder.

OUT is a ``pva-infer`` output folder (the page goes to ``OUT/report.html``) or a
``pva-demo`` folder (its ``reconstruction/`` run, with the scores; ``OUT/report.html``).
"""
from __future__ import annotations

import argparse
import sys

from pvamvs.core.cli_support import add_debug_flag, run_cli
from pvamvs.core.errors import InputError
from pvamvs.core.options import add_option_flags, options_from_args
from pvamvs.pipeline.report import ReportOptions


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pva-report",
        description="Write one offline HTML page for a pva-infer or pva-demo output folder: the fused cloud in 3D "
        "with the cameras, each view's photo, depth and confidence, the run's summary and, with ground truth, "
        "precision/recall/F-score against the distance threshold.",
    )
    p.add_argument("folder", metavar="OUT", help="pva-infer or pva-demo output folder")
    p.add_argument("-o", "--output", metavar="FILE", help="page to write (default OUT/report.html)")
    add_option_flags(p, ReportOptions, ["max_points"])
    add_debug_flag(p)
    return p


def run(args: argparse.Namespace) -> int:
    from pvamvs.pipeline.report import write_report

    try:
        options = options_from_args(ReportOptions, args)
    except ValueError as e:
        raise InputError(None, str(e)) from None
    r = write_report(args.folder, args.output, options)
    shown = f"showing {r.shown:,} of {r.points:,} points" if r.shown < r.points else f"{r.points:,} points"
    print(f"pva-report: wrote {r.path} ({r.bytes / 1e6:.1f} MB; {r.views} views, {shown}) in {r.seconds:.1f} s", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    return run_cli("pva-report", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
