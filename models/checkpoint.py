"""Load public and project checkpoints into :class:`DepthNet`, unchanged.

Accepted forms: ``{'epoch', 'model', 'optimizer'}`` (PVA-MVSNet, MVSNet_pytorch)
with ``module.``-prefixed keys from ``nn.DataParallel``; a bare state_dict; and
the project's own ``{'epoch', 'model', 'optimizer', 'config'}``. Only tensors
and plain containers are unpickled (``weights_only=True``): a checkpoint that
would run code is refused without running it.
"""
from __future__ import annotations

import os
import pickle
from dataclasses import replace

import torch

from pvamvs.core.errors import InputError
from pvamvs.models.config import DEFAULT_COST_SIGN, ModelConfig
from pvamvs.models.network import DepthNet


def _strip_module(state: dict) -> dict:
    return {(k[len("module."):] if k.startswith("module.") else k): v for k, v in state.items()}


def detect_arch(state: dict) -> tuple[str, dict]:
    """Architecture (and config overrides) from the state_dict's keys alone."""
    keys = set(state)
    if "feature.conv0.conv.weight" in keys and "feature.feature.weight" in keys:
        return "mvsnet", {}
    if "feature.conv1_0.conv.weight" in keys:
        if "volumegate.0.1.running_mean" in keys:
            return "vamvsnet", {"gate_norm": "bn"}
        if "volumegate.0.1.weight" in keys:
            return "vamvsnet", {"gate_norm": "gn"}
        if "volumegate.net.0.weight" in keys and "volumegate.net.3.weight" in keys:
            w = state["volumegate.net.0.weight"]
            return ("vamvsnet-pixel" if w.dim() == 4 else "vamvsnet-voxel"), {}
    raise ValueError("the keys match no known architecture (give --arch)")


def read_checkpoint(path: str | os.PathLike) -> dict:
    """The raw checkpoint dict, loaded without executing code."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(path, "no such checkpoint file")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else "unsafe pickle"
        raise InputError(path, f"refused: not a plain-weights checkpoint ({first[:160]})") from None
    except Exception as e:  # corrupt zip, truncated file, not a torch file at all
        raise InputError(path, f"not a readable PyTorch checkpoint ({type(e).__name__}: {str(e)[:120]})") from None
    if not isinstance(ckpt, dict):
        raise InputError(path, f"checkpoint is a {type(ckpt).__name__}, expected a dict")
    return ckpt


def load_checkpoint(
    path: str | os.PathLike, arch: str | None = None, cost_sign: int | None = None, **overrides
) -> tuple[DepthNet, ModelConfig, dict]:
    """Build the model a checkpoint describes and load its weights.

    Returns (model in eval mode, its config, the raw checkpoint dict).
    ``arch`` and ``cost_sign`` override what the keys imply.
    """
    path = os.fspath(path)
    ckpt = read_checkpoint(path)
    state = ckpt.get("model", ckpt) if isinstance(ckpt.get("model"), dict) else ckpt
    if not all(isinstance(v, torch.Tensor) for v in state.values()) or not state:
        raise InputError(path, "no state_dict found (expected a 'model' entry or a dict of tensors)")
    state = _strip_module(state)

    if isinstance(ckpt.get("config"), dict):
        try:
            config = ModelConfig.from_dict(ckpt["config"])
        except (TypeError, ValueError) as e:
            raise InputError(path, f"bad 'config' entry: {e}") from None
    else:
        config = None
    if arch is not None or config is None:
        try:
            detected, extra = detect_arch(state) if arch is None else (arch, {})
        except ValueError as e:
            raise InputError(path, str(e)) from None
        base = config or ModelConfig(arch=detected, cost_sign=DEFAULT_COST_SIGN[detected])
        config = replace(base, arch=detected, cost_sign=DEFAULT_COST_SIGN[detected], **extra)
    if cost_sign is not None:
        config = replace(config, cost_sign=cost_sign)
    if overrides:
        config = replace(config, **overrides)

    model = DepthNet(config)
    expected = model.state_dict_for_checkpoint()
    missing = sorted(set(expected) - set(state))
    unknown = sorted(set(state) - set(expected))
    if missing or unknown:
        parts = []
        if missing:
            parts.append(f"missing keys {_short(missing)}")
        if unknown:
            parts.append(f"unknown keys {_short(unknown)}")
        raise InputError(path, f"does not fit arch {config.arch}: " + "; ".join(parts))
    wrong = [f"{k} {tuple(state[k].shape)} != {tuple(v.shape)}" for k, v in expected.items() if state[k].shape != v.shape]
    if wrong:
        raise InputError(path, f"wrong shapes for arch {config.arch}: {_short(wrong)}")
    model.load_checkpoint_state(state)
    model.eval()
    return model, config, ckpt


def _short(items: list[str], limit: int = 6) -> str:
    head = ", ".join(items[:limit])
    return head + (f" (+{len(items) - limit} more)" if len(items) > limit else "")


def save_checkpoint(path: str | os.PathLike, model: DepthNet, epoch: int, optimizer=None, **extra) -> None:
    """Write the released form plus the config, atomically (temp name + rename)."""
    path = os.fspath(path)
    payload = {
        "epoch": int(epoch),
        "model": model.state_dict_for_checkpoint(),
        "optimizer": optimizer.state_dict() if optimizer is not None else {},
        "config": model.config.to_dict(),
        **extra,
    }
    tmp = f"{path}.tmp-{os.getpid()}"
    torch.save(payload, tmp)
    os.replace(tmp, path)
