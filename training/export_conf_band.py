"""Export a checkpoint with a wider confidence band (an experiment; the ONNX contract's band is 4).

    python training/export_conf_band.py CKPT --band 8 [pva-export flags]
    python training/export_conf_band.py runs/run18/model_000001.ckpt --band 8 -o M8.onnx --views 5 --depths 192 --fusion-conf 0.5

The confidence output becomes the probability of ``--band`` planes around the estimate
(idx-3..idx+4 at 8) instead of the reference's idx-1..idx+2. The weights, depth and graph
are unchanged, and pva-export verifies the file against torch as usual. The file
records the band as ``pva.conf_band`` (the runtime does not read it): keep such files
apart from models for users. See docs/training.md, "A wider confidence band".
"""
from __future__ import annotations

import argparse
import functools
import sys

import pvamvs.models.network as network
from pvamvs.export.cli import default_output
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
        status = export_main([args.checkpoint, *rest])
    finally:
        network.photometric_confidence = photometric_confidence
    if status == 0:
        record_band(output_of(args.checkpoint, rest), args.band)
    return status


def output_of(checkpoint: str, export_args: list[str]) -> str:
    """The file pva-export wrote: its ``-o``, else the checkpoint's name with .onnx."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("-o", "--output")
    out = p.parse_known_args(export_args)[0].output
    return out or default_output(checkpoint)


def record_band(path: str, band: int) -> None:
    import onnx

    from pvamvs.core.atomic import write_bytes_atomic

    model = onnx.load(path)
    entry = model.metadata_props.add()
    entry.key, entry.value = "pva.conf_band", str(band)
    write_bytes_atomic(path, model.SerializeToString())


if __name__ == "__main__":
    sys.exit(main())
