"""``pva-train``: train a depth network on synthetic, DTU-layout or BlendedMVS data.

    pva-train --train-data DIR [--val-data DIR] -o RUN_DIR [--arch vamvsnet] [--views 3]
              [--depths 48] [--depth-sampling inverse] [--size 160x128] [--epochs 16] ...

Defaults follow the paper: Adam, lr 1e-3 decayed by 0.9 every epoch, L1 on
the valid pixels of the level-0 depth. After every epoch the model is scored
on the validation set (depth MAE, median relative error, share of pixels
within 1% / 0.5%) and written atomically to ``RUN_DIR/model_%06d.ckpt`` and
``RUN_DIR/latest.ckpt`` in the released form ``{'epoch', 'model',
'optimizer'}`` plus ``config`` and the training state; ``--save-every N``
also writes ``latest.ckpt`` every N steps. ``--resume`` (a checkpoint, or
``auto`` for ``RUN_DIR/latest.ckpt``) continues exactly where that checkpoint
stopped: the data order and augmentations are functions of (seed, epoch,
index), so a resumed run follows the same loss curve.

Progress goes to stdout and ``RUN_DIR/train.log``; every step's loss and
every validation go to ``RUN_DIR/metrics.jsonl``. Launched with ``torchrun
--nproc_per_node K`` it trains with DistributedDataParallel (rank 0 logs,
validates and saves). Bad input: ``pva-train: error: <path>: <problem>``, exit 2.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import MISSING, asdict, dataclass, field

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Dataset, Subset

from pvamvs.core.cli_support import add_debug_flag, run_cli
from pvamvs.core.errors import InputError
from pvamvs.core.hypotheses import SAMPLINGS
from pvamvs.core.options import NONNEG, NONNEG_INT, POSITIVE, POSITIVE_INT, CountsRule, Rule, SizeRule, add_option_flags, check_options, option
from pvamvs.core.options import options_from_args as options_of
from pvamvs.models.checkpoint import read_checkpoint, save_checkpoint
from pvamvs.models.config import ARCHS, DEFAULT_COST_SIGN, PLANE_MULTIPLE, ModelConfig
from pvamvs.models.datasets import FORMATS, Augment
from pvamvs.models.losses import confidence_off_surface, confidence_on_surface, masked_l1, plane_cross_entropy
from pvamvs.models.network import DepthNet
from pvamvs.models.warping import relative_projection

PROG = "pva-train"


@dataclass
class TrainOptions:
    """Everything a training run takes, declared once: ``pva-train`` builds its flags
    from these fields (:mod:`pvamvs.core.options`), the library validates them."""

    train_data: str = option(MISSING, "training root (a synthetic scenes folder, DTU or BlendedMVS root)")
    out_dir: str = option(MISSING, "run folder: checkpoints, train.log, metrics.jsonl", flag=("-o", "--out"))
    data_format: str = option("synthetic", "layout of the data folders", flag="--format", choices=sorted(FORMATS))
    train_list: str | None = option(None, "list file (default: synthetic <root>/train.txt, DTU <root>/lists/train.txt, BlendedMVS <root>/training_list.txt)")
    val_data: str | None = option(None, "validation root (same format)")
    val_list: str | None = option(None, "validation list file (synthetic default <root>/val.txt)")
    arch: str = option("vamvsnet", "network", choices=ARCHS)
    views: int = option(3, "N, reference included", Rule(int, 2))
    # 0 by default so that the recorded runs (docs/training.md) train on the samples they did
    min_source_score: float = option(0.0, "use only sources scoring at least this fraction of the view's best, repeated to fill N-1, "
                                     "as pva-infer does by default with 0.05 (0: the first N-1)", NONNEG)
    depths: int = option(48, "D, depth planes of validation and of the checkpoint", POSITIVE_INT)
    # Over one cam file's range, fewer planes lie further apart in pixels: at D=192 a
    # source pixel moves about 0.05 px per plane at 1/4 scale in the 192x160 training
    # renders and 0.26 px in a real 640x480 ring (training/plane_spacing.py), and a
    # model trained only at the former is unsure at the latter.
    train_depths: tuple[int, ...] = option((), "comma list of plane counts, one drawn per training batch (validation and the checkpoint keep --depths): "
                                           "fewer planes over the same range lie further apart in pixels, as a real capture's do at D=192 (default: --depths; "
                                           "a synthetic list line's own count, 'scene 32', wins)",
                                           CountsRule(PLANE_MULTIPLE))
    depth_sampling: str = option("inverse", "depth hypotheses evenly spaced in depth or in inverse depth", choices=SAMPLINGS)
    gate_norm: str = option("bn", "released gate's norm (vamvsnet)", choices=("bn", "gn"))
    size: tuple[int, int] | None = option((160, 128), "training crop WxH, multiples of 32", SizeRule(32, 32))
    val_size: tuple[int, int] | None = option(None, "validation crop (default: the whole image, cut to multiples of 32)", SizeRule(32, 32))
    epochs: int = option(16, "epochs", POSITIVE_INT)
    lr: float = option(1e-3, "learning rate of the first epoch", POSITIVE)
    lr_decay: float = option(0.9, "lr factor per epoch", POSITIVE)
    weight_decay: float = option(0.0, "Adam's weight decay", NONNEG)
    batch_size: int = option(1, "samples per step", POSITIVE_INT)
    steps_per_epoch: int | None = option(None, "cap the steps of an epoch", POSITIVE_INT)
    val_samples: int | None = option(None, "score this many evenly spread validation samples", POSITIVE_INT)
    seed: int = option(0, "seed of the data order, the crops and the augmentation", Rule(int))
    workers: int = option(0, "DataLoader worker processes", NONNEG_INT)
    device: str = option("auto", "auto, cpu, cuda")
    threads: int | None = option(None, "torch CPU threads", POSITIVE_INT)
    interval_scale: float = option(1.0, "scale of the cam files' depth interval (MVSNet uses 1.06 on DTU)", POSITIVE)
    augment: bool = option(True, "no colour jitter or random crops")
    save_every: int | None = option(None, "also write latest.ckpt every N steps", POSITIVE_INT)
    max_steps: int | None = option(None, "stop after N steps in total (resumable; a time budget)", POSITIVE_INT)
    log_every: int = option(20, "log a line every N steps", POSITIVE_INT)
    resume: str | None = option(None, "checkpoint to continue from, or 'auto' for RUN_DIR/latest.ckpt if present")
    init: str | None = option(None, "start from this checkpoint's weights (any N and D; new optimizer and schedule)", metavar="CKPT")
    ce_weight: float = option(0.0, "add this times the cross-entropy of the probability volume at the ground-truth plane to the L1 loss (0: the paper's loss)", NONNEG)
    off_surface_weight: float = option(0.0, "add this times the mean confidence on pixels without ground truth (a void behind the objects) to the loss "
                                       "(0: the paper's loss)", NONNEG)
    on_surface_weight: float = option(0.0, "add this times the mean of 1 - confidence on pixels whose depth is within 1%% of the ground truth to the loss, "
                                      "so that the off-surface term does not lower the confidence on the objects too (0: the paper's loss)", NONNEG)
    on_surface_scope: str = option("all", "where --on-surface-weight acts: all: every sample; void: only the samples that have pixels without ground truth, "
                                   "the objects in front of a void", choices=("all", "void"))
    bn_eval: bool = option(False, "keep BatchNorm layers in eval mode (running statistics, not updated): for --init weights recovered from an ONNX file")
    keep_epochs: bool = option(True, "keep every epoch's model_%06d.ckpt besides latest.ckpt", cli=False)
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_options(self)


FLAG_GROUPS = {
    "data": ["train_data", "train_list", "val_data", "val_list", "data_format", "size", "val_size", "interval_scale", "min_source_score", "augment", "val_samples"],
    "model": ["arch", "views", "depths", "train_depths", "depth_sampling", "gate_norm"],
    "schedule": ["epochs", "lr", "lr_decay", "weight_decay", "batch_size", "steps_per_epoch", "seed"],
    "run": ["out_dir", "resume", "ce_weight", "off_surface_weight", "on_surface_weight", "on_surface_scope", "bn_eval", "init",
            "save_every", "max_steps", "log_every", "workers", "device", "threads"],
}


# ---------------------------------------------------------------- distributed


@dataclass
class Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def init_distributed(device: str) -> Dist:
    """torchrun sets WORLD_SIZE/RANK/LOCAL_RANK; without them this is a 1-process run."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Dist()
    backend = "nccl" if device.startswith("cuda") else "gloo"
    dist.init_process_group(backend)
    return Dist(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))


def pick_device(name: str, d: Dist) -> torch.device:
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise InputError(None, "--device cuda: no CUDA device is available")
        if d.world > 1:
            name = f"cuda:{d.local_rank}"
        torch.cuda.set_device(torch.device(name))
    return torch.device(name)


# ---------------------------------------------------------------- data


def build_dataset(opts: TrainOptions, data: str, list_file: str | None, train: bool):
    cls = FORMATS[opts.data_format]
    if not os.path.isdir(data):
        raise InputError(data, "no such data folder")
    kwargs = dict(
        n_views=opts.views,
        depth_num=opts.depths,
        depth_sampling=opts.depth_sampling,
        size=opts.size if train else opts.val_size,
        augment=Augment() if (train and opts.augment) else None,
        seed=opts.seed,
        interval_scale=opts.interval_scale,
        min_source_score=opts.min_source_score,
    )
    if list_file is not None and not os.path.isfile(list_file):
        raise InputError(list_file, "no such list file")
    if opts.data_format == "synthetic" and list_file is None and not train:
        list_file = _first_file(data, ("val.txt", "train.txt"))
    return cls(data, list_file, **kwargs)


def _first_file(folder: str, names: tuple[str, ...]) -> str:
    for n in names:
        p = os.path.join(folder, n)
        if os.path.isfile(p):
            return p
    raise InputError(os.path.join(folder, names[0]), "no list file (give --val-list)")


def epoch_order(n: int, seed: int, epoch: int, d: Dist) -> list[int]:
    """This rank's share of a permutation that depends only on (seed, epoch)."""
    perm = np.random.default_rng([seed, 7919, epoch]).permutation(n)
    per_rank = n // d.world  # equal shares so every rank runs the same number of steps
    return perm[d.rank * per_rank : (d.rank + 1) * per_rank].tolist()


def batch_plane_counts(opts: TrainOptions, epoch: int, steps: int) -> list[int]:
    """D of each batch of an epoch: drawn from ``train_depths``, a function of (seed, epoch)."""
    if not opts.train_depths:
        return [opts.depths] * steps
    rng = np.random.default_rng([opts.seed, 104729, epoch])
    return [int(v) for v in rng.choice(np.asarray(opts.train_depths), size=steps)]


class EpochSamples(Dataset):
    """The epoch's samples in order, each with the plane count of its batch."""

    def __init__(self, data, order: list[int], counts: list[int], batch_size: int, first_step: int):
        self.data, self.order, self.counts = data, order, counts
        self.batch_size, self.first_step = batch_size, first_step

    def __len__(self) -> int:
        return len(self.order) - self.first_step * self.batch_size

    def __getitem__(self, k: int) -> dict:
        k += self.first_step * self.batch_size
        index = self.order[k]
        return self.data.sample(index, self.data.plane_count(index, self.counts[k // self.batch_size]))


def to_device(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def network_inputs(batch: dict) -> tuple[torch.Tensor, ...]:
    proj = batch["proj"]
    ref = proj[:, :1].expand_as(proj[:, 1:])
    rot, trans = relative_projection(ref, proj[:, 1:])
    return batch["imgs"], rot, trans, batch["depth_values"]


# ---------------------------------------------------------------- metrics


def depth_errors(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> dict:
    """Per-pixel errors over valid pixels, as sums/counts so batches and ranks combine."""
    valid = mask > 0.5
    if not bool(valid.any()):
        return {"pixels": 0, "abs_sum": 0.0, "rel": np.zeros(0, np.float32)}
    p, g = pred[valid].double(), gt[valid].double()
    rel = ((p - g).abs() / g).float().cpu().numpy()
    return {"pixels": int(valid.sum()), "abs_sum": float((p - g).abs().sum()), "rel": rel}


def summarise(parts: list[dict]) -> dict:
    pixels = sum(p["pixels"] for p in parts)
    if pixels == 0:
        return {"pixels": 0}
    rel = np.concatenate([p["rel"] for p in parts])
    return {
        "pixels": pixels,
        "mae": sum(p["abs_sum"] for p in parts) / pixels,
        "median_rel": float(np.median(rel)),
        "mean_rel": float(rel.mean()),
        "within_1pct": float((rel < 0.01).mean()),
        "within_0.5pct": float((rel < 0.005).mean()),
    }


def set_training(model: torch.nn.Module, bn_eval: bool = False) -> None:
    """``model.train()``; with ``bn_eval`` every BatchNorm stays in eval mode:
    it normalises with its running statistics and does not update them (its
    affine still learns). Needed for weights recovered from an exported
    model, whose gate BatchNorm is an identity holding no real statistics."""
    model.train()
    if bn_eval:
        for m in model.modules():
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                m.eval()


@torch.no_grad()
def validate(model: DepthNet, loader: DataLoader, device: torch.device, bn_eval: bool = False) -> dict:
    model.eval()
    parts = []
    for batch in loader:
        batch = to_device(batch, device)
        out = model(*network_inputs(batch))
        parts.append(depth_errors(out["depth"], batch["depth"], batch["mask"]))
    set_training(model, bn_eval)
    return summarise(parts)


# ---------------------------------------------------------------- logging


class RunLog:
    """Human-readable lines to stdout and train.log; machine-readable ones to metrics.jsonl."""

    def __init__(self, out_dir: str, enabled: bool):
        self.enabled = enabled
        self.text = open(os.path.join(out_dir, "train.log"), "a", encoding="utf-8") if enabled else None
        self.jsonl = open(os.path.join(out_dir, "metrics.jsonl"), "a", encoding="utf-8") if enabled else None

    def line(self, msg: str) -> None:
        if not self.enabled:
            return
        stamped = f"{time.strftime('%Y-%m-%d %H:%M:%S')} {msg}"
        print(stamped, flush=True)
        self.text.write(stamped + "\n")
        self.text.flush()

    def record(self, **kv) -> None:
        if self.enabled:
            self.jsonl.write(json.dumps(kv) + "\n")
            self.jsonl.flush()

    def close(self) -> None:
        for f in (self.text, self.jsonl):
            if f is not None:
                f.close()


# ---------------------------------------------------------------- training


def lr_at(opts: TrainOptions, epoch: int) -> float:
    """The paper's schedule, stateless so that resuming needs no scheduler state."""
    return opts.lr * (opts.lr_decay**epoch)


def model_config(opts: TrainOptions) -> ModelConfig:
    return ModelConfig(
        arch=opts.arch,
        views=opts.views,
        depths=(opts.depths,),
        cost_sign=DEFAULT_COST_SIGN[opts.arch],
        depth_sampling=opts.depth_sampling,
        gate_norm=opts.gate_norm,
    )


def _options_dict(opts: TrainOptions) -> dict:
    d = asdict(opts)
    d["size"] = list(opts.size) if opts.size else None
    d["val_size"] = list(opts.val_size) if opts.val_size else None
    return d


def _load_resume(path: str, opts: TrainOptions) -> dict:
    ckpt = read_checkpoint(path)
    for key in ("model", "optimizer", "config"):
        if key not in ckpt:
            raise InputError(path, f"cannot resume: checkpoint has no {key!r} entry")
    config = ModelConfig.from_dict(ckpt["config"])
    mine = model_config(opts)
    if (config.arch, config.views, config.depths) != (mine.arch, mine.views, mine.depths):
        raise InputError(path, f"cannot resume: checkpoint is {config.arch} N={config.views} D={config.depths}, options ask for {mine.arch} N={mine.views} D={mine.depths}")
    return ckpt


def train(opts: TrainOptions) -> list[dict]:
    """Run (or resume) training; returns the per-step records of this process."""
    d = init_distributed(opts.device)
    device = pick_device(opts.device, d)
    if opts.threads:
        torch.set_num_threads(opts.threads)
    try:
        os.makedirs(opts.out_dir, exist_ok=True)
    except OSError as e:
        raise InputError(opts.out_dir, f"cannot create run folder ({e.strerror})") from None
    log = RunLog(opts.out_dir, d.main)
    try:
        return _train(opts, d, device, log)
    finally:
        log.close()
        if d.world > 1:
            dist.destroy_process_group()


def _train(opts: TrainOptions, d: Dist, device: torch.device, log: RunLog) -> list[dict]:
    train_set = build_dataset(opts, opts.train_data, opts.train_list, train=True)
    if opts.batch_size > 1 and train_set.has_listed_counts():
        # A batch stacks its samples' hypotheses, so they must share one plane count.
        raise InputError(opts.train_list or opts.train_data, "per-scene plane counts need --batch-size 1")
    val_set = build_dataset(opts, opts.val_data, opts.val_list, train=False) if opts.val_data else None
    if val_set is not None and opts.val_samples is not None and opts.val_samples < len(val_set):
        # A fixed, evenly spread subset: the same pixels are scored every epoch.
        idx = np.linspace(0, len(val_set) - 1, opts.val_samples).round().astype(int).tolist()
        val_set = Subset(val_set, idx)

    resume_path = opts.resume
    if resume_path == "auto":
        resume_path = os.path.join(opts.out_dir, "latest.ckpt")
        if not os.path.isfile(resume_path):
            resume_path = None
    ckpt = _load_resume(resume_path, opts) if resume_path else None

    torch.manual_seed(opts.seed)  # identical initial weights on every rank
    config = model_config(opts)
    model = DepthNet(config).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=opts.lr, betas=(0.9, 0.999), weight_decay=opts.weight_decay)
    start_epoch, start_step, global_step = 0, 0, 0
    if ckpt is None and opts.init:
        # Weights only: N and D are not part of them, so a model trained at one
        # N/D can be fine-tuned at another.
        init = read_checkpoint(opts.init)
        init_cfg = ModelConfig.from_dict(init["config"]) if "config" in init else None
        if init_cfg is not None and init_cfg.arch != config.arch:
            raise InputError(opts.init, f"cannot start from a {init_cfg.arch} checkpoint: training {config.arch}")
        model.load_checkpoint_state(dict(init.get("model", init)))
        log.line(f"weights from {opts.init} (epoch {init.get('epoch')}); fresh optimizer, lr {opts.lr:g}")
    if ckpt is not None:
        model.load_checkpoint_state({k: v for k, v in ckpt["model"].items()})
        optimizer.load_state_dict(ckpt["optimizer"])
        state = ckpt.get("train_state", {})
        start_epoch = int(state.get("epoch", ckpt["epoch"] + 1))
        start_step = int(state.get("step_in_epoch", 0))
        global_step = int(state.get("global_step", 0))
        log.line(f"resumed from {resume_path}: epoch {start_epoch}, step {start_step}")
    net = model
    if d.world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)

    n_train = len(epoch_order(len(train_set), opts.seed, 0, d))
    steps = n_train // opts.batch_size
    if opts.steps_per_epoch:
        steps = min(steps, opts.steps_per_epoch)
    if steps == 0:
        raise InputError(opts.train_data, f"too few samples ({len(train_set)}) for batch size {opts.batch_size} on {d.world} process(es)")
    if d.main and ckpt is None:
        planes = f"D={config.depths[0]}" + (f" (training D from {','.join(map(str, opts.train_depths))})" if opts.train_depths else "")
        log.line(f"{PROG}: {config.arch} N={config.views} {planes} {config.depth_sampling}, crop {opts.size}, "
                 f"{len(train_set)} training samples ({steps} steps/epoch x {d.world} process(es)), "
                 f"{len(val_set) if val_set is not None else 0} validation samples, device {device}")
        log.record(kind="options", **_options_dict(opts))

    val_loader = DataLoader(val_set, batch_size=1, shuffle=False, num_workers=opts.workers) if (val_set is not None and d.main) else None
    history: list[dict] = []
    set_training(net, opts.bn_eval)
    for epoch in range(start_epoch, opts.epochs):
        train_set.set_epoch(epoch)
        order = epoch_order(len(train_set), opts.seed, epoch, d)[: steps * opts.batch_size]
        first = start_step if epoch == start_epoch else 0
        samples = EpochSamples(train_set, order, batch_plane_counts(opts, epoch, steps), opts.batch_size, first)
        loader = DataLoader(samples, batch_size=opts.batch_size, shuffle=False, num_workers=opts.workers, drop_last=True)
        lr = lr_at(opts, epoch)
        for g in optimizer.param_groups:
            g["lr"] = lr
        t_epoch = time.perf_counter()
        running, run_n, t_log = 0.0, 0, time.perf_counter()
        for i, batch in enumerate(loader, start=first):
            batch = to_device(batch, device)
            out = net(*network_inputs(batch))
            loss = masked_l1(out["depth"], batch["depth"], batch["mask"])
            if opts.ce_weight:
                loss = loss + opts.ce_weight * plane_cross_entropy(out["prob"], batch["depth_values"], batch["depth"], batch["mask"])
            if opts.off_surface_weight:
                loss = loss + opts.off_surface_weight * confidence_off_surface(out["confidence"], batch["mask"])
            if opts.on_surface_weight:
                loss = loss + opts.on_surface_weight * confidence_on_surface(
                    out["confidence"], out["depth"], batch["depth"], batch["mask"], void_only=opts.on_surface_scope == "void")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            global_step += 1
            value = float(loss.detach())
            rec = {"kind": "step", "epoch": epoch, "step": i, "global_step": global_step, "loss": value, "lr": lr, "planes": int(batch["depth_values"].shape[1])}
            history.append(rec)
            log.record(**rec)
            running += value
            run_n += 1
            if d.main and (run_n == opts.log_every or i + 1 == steps):
                dt = (time.perf_counter() - t_log) / run_n
                eta = dt * (steps - i - 1)
                log.line(f"epoch {epoch + 1}/{opts.epochs} step {i + 1}/{steps} loss {running / run_n:.5f} lr {lr:.2e} "
                         f"{dt:.2f} s/step, epoch ETA {eta / 60:.1f} min")
                running, run_n, t_log = 0.0, 0, time.perf_counter()
            stop = opts.max_steps is not None and global_step >= opts.max_steps and i + 1 < steps
            if d.main and i + 1 < steps and (stop or (opts.save_every and (i + 1) % opts.save_every == 0)):
                _save(opts, model, optimizer, epoch, {"epoch": epoch, "step_in_epoch": i + 1, "global_step": global_step}, epoch_file=False)
            if stop:
                log.line(f"stopped after {global_step} steps (--max-steps); resume with --resume auto")
                return history
        metrics = validate(model, val_loader, device, opts.bn_eval) if val_loader is not None else {}
        if d.main:
            minutes = (time.perf_counter() - t_epoch) / 60
            if metrics:
                log.line(f"epoch {epoch + 1} validation: median rel {metrics.get('median_rel', float('nan')):.4%}, "
                         f"MAE {metrics.get('mae', float('nan')):.5g}, within 1% {metrics.get('within_1pct', 0):.1%}, "
                         f"within 0.5% {metrics.get('within_0.5pct', 0):.1%} ({minutes:.1f} min)")
            log.record(kind="val", epoch=epoch, global_step=global_step, **metrics)
            _save(opts, model, optimizer, epoch, {"epoch": epoch + 1, "step_in_epoch": 0, "global_step": global_step}, epoch_file=True, val=metrics)
        if d.world > 1:
            dist.barrier()
        if opts.max_steps is not None and global_step >= opts.max_steps:
            break
    return history


def _save(opts, model, optimizer, epoch, state, epoch_file: bool, val: dict | None = None) -> None:
    extra = {"train_state": state, "train_options": _options_dict(opts)}
    if val:
        extra["val"] = val
    if epoch_file and opts.keep_epochs:
        save_checkpoint(os.path.join(opts.out_dir, f"model_{epoch:06d}.ckpt"), model, epoch, optimizer, **extra)
    save_checkpoint(os.path.join(opts.out_dir, "latest.ckpt"), model, epoch, optimizer, **extra)


# ---------------------------------------------------------------- command line


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[1].strip(), formatter_class=argparse.RawDescriptionHelpFormatter)
    for title, names in FLAG_GROUPS.items():
        add_option_flags(p.add_argument_group(title), TrainOptions, names)
    add_debug_flag(p)
    return p


def options_from_args(args: argparse.Namespace) -> TrainOptions:
    return options_of(TrainOptions, args)


def run(args: argparse.Namespace) -> int:
    opts = options_from_args(args)
    try:
        model_config(opts)
    except ValueError as e:
        raise InputError(None, str(e)) from None
    train(opts)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(PROG, build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
