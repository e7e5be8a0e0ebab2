"""Interpolate two checkpoints of one model: (1 - alpha) * BASE + alpha * TUNED.

    python training/interpolate_weights.py BASE.ckpt TUNED.ckpt --alpha 0.5 -o OUT.ckpt

A model fine-tuned from BASE stays in BASE's basin, so the straight line between
the two weights is a family of models: alpha = 0 is BASE, 1 is TUNED, and the
points between trade what the fine-tuning gained for what it forgot (as
WiSE-FT does for fine-tuned image classifiers). Both checkpoints must hold the
same architecture (arch, cost sign, gate norm, depth sampling; N and D may
differ, as they shape no weight: the output keeps BASE's config); integer tensors
(counters) are BASE's. The output records both sources and alpha under ``interpolated``.
"""
from __future__ import annotations

import argparse
import os
import sys

import torch

from pvamvs.core.cli_support import run_cli
from pvamvs.core.digest import file_sha256
from pvamvs.core.errors import InputError
from pvamvs.models.checkpoint import load_checkpoint, save_checkpoint

# What the weights mean; N and D shape no weight.
SAME_FIELDS = ("arch", "cost_sign", "squared_difference", "gate_norm", "depth_sampling", "extra")


def interpolate(base: dict, tuned: dict, alpha: float) -> dict:
    """The state dict (1 - alpha) * base + alpha * tuned, tensor by tensor."""
    return {k: torch.lerp(v, tuned[k].to(v.dtype), alpha) if v.is_floating_point() else v.clone() for k, v in base.items()}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="interpolate_weights.py", description=__doc__.split("\n\n")[0])
    p.add_argument("base")
    p.add_argument("tuned")
    p.add_argument("--alpha", type=float, required=True, help="0: BASE, 1: TUNED")
    p.add_argument("-o", "--out", required=True)
    p.add_argument("--overwrite", action="store_true", help="replace an existing OUT")
    return p


def run(args: argparse.Namespace) -> int:
    if not 0.0 <= args.alpha <= 1.0:
        raise InputError("--alpha", f"{args.alpha:g} is outside [0, 1]")
    if os.path.exists(args.out) and not args.overwrite:
        raise InputError(args.out, "exists (give --overwrite to replace it)")
    base_model, base_config, _ = load_checkpoint(args.base)
    tuned_model, tuned_config, _ = load_checkpoint(args.tuned)
    differ = [f for f in SAME_FIELDS if getattr(tuned_config, f) != getattr(base_config, f)]
    if differ:
        raise InputError(args.tuned, f"its {', '.join(differ)} differ from {args.base}'s")
    base_state, tuned_state = base_model.state_dict_for_checkpoint(), tuned_model.state_dict_for_checkpoint()
    base_model.load_checkpoint_state(interpolate(base_state, tuned_state, args.alpha))
    record = {"base": os.path.basename(args.base), "base_sha256": file_sha256(args.base),
              "tuned": os.path.basename(args.tuned), "tuned_sha256": file_sha256(args.tuned), "alpha": args.alpha}
    save_checkpoint(args.out, base_model, epoch=0, interpolated=record)
    print(f"{args.out}: {1 - args.alpha:g} x {args.base} + {args.alpha:g} x {args.tuned}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli("interpolate_weights.py", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
