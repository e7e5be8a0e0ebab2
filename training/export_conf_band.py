"""Export a checkpoint with a wider confidence band (an experiment; the ONNX contract's band is 4).

    python training/export_conf_band.py CKPT --band 8 [pva-export flags]
    python training/export_conf_band.py runs/run18/model_000001.ckpt --band 8 -o M8.onnx --views 5 --depths 192 --fusion-conf 0.5

The confidence output becomes the probability of ``--band`` planes around the estimate
(idx-3..idx+4 at 8) instead of the reference's idx-1..idx+2. The weights, depth and graph
are unchanged, and pva-export verifies the file against torch as usual. The file's
metadata does not say so: keep such files apart from models for users. See
docs/training.md, "A wider confidence band".
"""
from __future__ import annotations

import argparse
import functools
import sys

import pvamvs.models.network as network
from pvamvs.export.cli import main as export_main
from pvamvs.models.heads import check_band, photometric_confidence


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint")
    p.add_argument("--band", type=int, required=True, help="planes in the confidence band (even, >= 2; the reference: 4)")
    args, rest = p.parse_known_args(argv)  # the rest are pva-export's flags
    try:
        check_band(args.band)
    except ValueError as e:
        p.error(f"--band: {e}")
    # The network calls the head by this module-level name in both formulations; it is
    # put back afterwards so that a caller in the same process gets the contract's band.
    network.photometric_confidence = functools.partial(photometric_confidence, band=args.band)
    try:
        return export_main([args.checkpoint, *rest])
    finally:
        network.photometric_confidence = photometric_confidence


if __name__ == "__main__":
    sys.exit(main())
