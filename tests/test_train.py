"""pva-train: resumed runs continue the same loss curve; checkpoints, metrics and errors."""
from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")

from pvamvs.core.errors import InputError
from pvamvs.models.checkpoint import load_checkpoint, read_checkpoint
from pvamvs.models.losses import confidence_off_surface, confidence_on_surface, plane_cross_entropy
from pvamvs.models.train import (
    TrainOptions,
    build_dataset,
    build_parser,
    depth_errors,
    lr_at,
    main,
    network_inputs,
    options_from_args,
    summarise,
    train,
)
from pvamvs.synthetic import generate_scenes

# Tiny but real: 64x64 crops, D=8, N=3, two 3-view scenes (6 samples).
TINY = dict(views=3, depths=8, size=(64, 64), threads=1, log_every=100, depth_sampling="inverse")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    generate_scenes(root, [1, 2], n_views=3, size=(72, 72), depth_num=8, ss=1)
    return str(root)


def _losses(run_dir) -> list[float]:
    with open(run_dir / "metrics.jsonl") as f:
        return [r["loss"] for r in map(json.loads, f) if r["kind"] == "step"]


def test_resumed_run_continues_the_same_loss_curve(data, tmp_path):
    straight = tmp_path / "straight"
    train(TrainOptions(train_data=data, out_dir=str(straight), epochs=2, steps_per_epoch=3, **TINY))
    reference = _losses(straight)
    assert len(reference) == 6

    # Stopped mid-epoch 2 (after 4 steps), then resumed from latest.ckpt.
    split = tmp_path / "split"
    train(TrainOptions(train_data=data, out_dir=str(split), epochs=2, steps_per_epoch=3, max_steps=4, **TINY))
    state = read_checkpoint(split / "latest.ckpt")["train_state"]
    assert state == {"epoch": 1, "step_in_epoch": 1, "global_step": 4}
    train(TrainOptions(train_data=data, out_dir=str(split), epochs=2, steps_per_epoch=3, resume="auto", **TINY))
    assert _losses(split) == reference  # bit for bit, not just close

    # And resumed at an epoch boundary from a per-epoch checkpoint.
    again = tmp_path / "again"
    train(TrainOptions(train_data=data, out_dir=str(again), epochs=2, steps_per_epoch=3, resume=str(straight / "model_000000.ckpt"), **TINY))
    assert _losses(again) == reference[3:]


def test_checkpoints_are_in_the_released_form_and_load(data, tmp_path):
    run = tmp_path / "run"
    train(TrainOptions(train_data=data, val_data=data, val_list=data + "/train.txt", out_dir=str(run), epochs=1, steps_per_epoch=2, **TINY))
    ckpt = read_checkpoint(run / "model_000000.ckpt")
    assert {"epoch", "model", "optimizer", "config"} <= set(ckpt) and ckpt["epoch"] == 0
    assert ckpt["config"]["arch"] == "vamvsnet" and ckpt["config"]["depth_sampling"] == "inverse"
    model, config, _ = load_checkpoint(run / "latest.ckpt")
    assert config.views == 3 and config.depths == (8,)
    assert set(ckpt["val"]) >= {"median_rel", "mae", "within_1pct"}
    log = (run / "train.log").read_text()
    assert "epoch 1/1 step 2/2 loss" in log and "validation: median rel" in log


def test_init_starts_from_weights_at_another_n_and_d(data, tmp_path):
    first = tmp_path / "first"
    train(TrainOptions(train_data=data, out_dir=str(first), epochs=1, steps_per_epoch=2, **TINY))
    trained = read_checkpoint(first / "model_000000.ckpt")["model"]
    tuned = tmp_path / "tuned"
    opts = {**TINY, "views": 2, "depths": 16}
    # lr ~ 0: the weights stay those of `first` (Adam's first step moves each by ~lr).
    train(TrainOptions(train_data=data, out_dir=str(tuned), epochs=1, steps_per_epoch=1, lr=1e-12, init=str(first / "model_000000.ckpt"), **opts))
    ckpt = read_checkpoint(tuned / "model_000000.ckpt")
    assert ckpt["config"]["views"] == 2 and ckpt["config"]["depths"] == [16]
    for k, v in trained.items():
        if v.is_floating_point() and "running" not in k:
            assert torch.allclose(ckpt["model"][k], v, atol=1e-9), k
    assert "weights from" in (tuned / "train.log").read_text()
    fresh = tmp_path / "fresh"
    train(TrainOptions(train_data=data, out_dir=str(fresh), epochs=1, steps_per_epoch=1, lr=1e-12, seed=5, **opts))
    other = read_checkpoint(fresh / "model_000000.ckpt")["model"]
    assert any(not torch.allclose(other[k], v) for k, v in trained.items() if v.is_floating_point())


def test_training_plane_counts_are_drawn_per_batch_and_resume_the_same(data, tmp_path):
    opts = {**TINY, "train_depths": (8, 16), "epochs": 2, "steps_per_epoch": 6, "batch_size": 1}
    run = tmp_path / "mixed"
    train(TrainOptions(train_data=data, out_dir=str(run), **opts))
    steps = [r for r in map(json.loads, (run / "metrics.jsonl").read_text().splitlines()) if r["kind"] == "step"]
    planes = [r["planes"] for r in steps]
    assert len(planes) == 12 and set(planes) == {8, 16}  # both drawn over 12 batches (p = 2 * 0.5**12 otherwise)
    assert read_checkpoint(run / "latest.ckpt")["config"]["depths"] == [8]  # the model's D stays --depths
    assert "training D from 8,16" in (run / "train.log").read_text()
    # Stopped mid-epoch and resumed: the same counts and the same losses.
    split = tmp_path / "split"
    train(TrainOptions(train_data=data, out_dir=str(split), max_steps=8, **opts))
    train(TrainOptions(train_data=data, out_dir=str(split), resume="auto", **opts))
    again = [r for r in map(json.loads, (split / "metrics.jsonl").read_text().splitlines()) if r["kind"] == "step"]
    assert [r["planes"] for r in again] == planes and [r["loss"] for r in again] == [r["loss"] for r in steps]


def test_a_list_lines_plane_count_wins_over_the_drawn_one(data, tmp_path):
    listed = tmp_path / "listed.txt"
    listed.write_text("scene_000001 16\nscene_000002\n")
    opts = {**TINY, "train_depths": (8,), "epochs": 1, "steps_per_epoch": 6, "train_list": str(listed)}
    run = tmp_path / "listed"
    train(TrainOptions(train_data=data, out_dir=str(run), **opts))
    steps = [r for r in map(json.loads, (run / "metrics.jsonl").read_text().splitlines()) if r["kind"] == "step"]
    # 3 samples per scene, all 6 drawn: scene 1's at its listed 16 planes, scene 2's at the drawn 8.
    assert sorted(r["planes"] for r in steps) == [8, 8, 8, 16, 16, 16]
    assert read_checkpoint(run / "latest.ckpt")["config"]["depths"] == [8]
    with pytest.raises(InputError, match="batch-size 1"):
        train(TrainOptions(train_data=data, out_dir=str(tmp_path / "b2"), **{**opts, "batch_size": 2}))
    for bad in ("scene_000001 4", "scene_000001 20", "scene_000001 0", "scene_000001 x", "scene_000001 16 2"):
        listed.write_text(bad + "\n")
        with pytest.raises(InputError, match="a positive multiple of 8"):
            train(TrainOptions(train_data=data, out_dir=str(tmp_path / "bad"), **opts))


def test_pva_train_flags_are_the_train_options_fields(data, tmp_path):
    args = build_parser().parse_args(["--train-data", data, "-o", str(tmp_path)])
    assert options_from_args(args) == TrainOptions(train_data=data, out_dir=str(tmp_path))
    args = build_parser().parse_args(["--train-data", data, "--out", str(tmp_path), "--train-depths", "32,64", "--size", "128x96", "--no-augment", "--init", "w.ckpt"])
    assert options_from_args(args) == TrainOptions(train_data=data, out_dir=str(tmp_path), train_depths=(32, 64), size=(128, 96), augment=False, init="w.ckpt")
    with pytest.raises(ValueError, match="lr"):
        TrainOptions(train_data=data, out_dir=str(tmp_path), lr=0)


def test_training_plane_counts_must_be_multiples_of_8(data, tmp_path):
    for bad in ("8,12", "8,x", "0"):
        with pytest.raises(SystemExit):
            main(["--train-data", data, "-o", str(tmp_path / "o"), "--train-depths", bad])


def test_loss_goes_down_when_overfitting_one_sample(data, tmp_path):
    run = tmp_path / "fit"
    # One scene's 3 samples, 10 epochs: 30 steps. Over seeds 0-7 the ratio below
    # is 0.41 +- 0.034 (mean +- std) with OpenCV 5.1 and with 4.14, at most 0.48:
    # 0.7 is 8 spreads away, so one seed (train() seeds the weights) suffices.
    opts = TrainOptions(train_data=data, out_dir=str(run), epochs=10, augment=False, lr=2e-3, **TINY)
    opts.train_list = str(run.parent / "one.txt")
    (run.parent / "one.txt").write_text("scene_000001\n")
    train(opts)
    losses = _losses(run)
    assert len(losses) == 30
    assert np.mean(losses[-6:]) < 0.7 * np.mean(losses[:6])


def test_schedule_and_metrics():
    assert lr_at(TrainOptions(train_data="", out_dir=""), 3) == pytest.approx(1e-3 * 0.9**3)
    gt = torch.full((1, 2, 2), 2.0)
    pred = torch.tensor([[[2.0, 2.03], [2.2, 0.0]]])
    mask = torch.tensor([[[1.0, 1.0], [1.0, 0.0]]])
    m = summarise([depth_errors(pred, gt, mask)])
    assert m["pixels"] == 3
    assert m["mae"] == pytest.approx(0.23 / 3, rel=1e-5)
    assert m["median_rel"] == pytest.approx(0.015, rel=1e-4)
    assert m["within_1pct"] == pytest.approx(1 / 3)


def test_bad_input_is_one_line_naming_the_file(data, tmp_path, capsys):
    assert main(["--train-data", str(tmp_path / "missing"), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"pva-train: error: {tmp_path / 'missing'}: no such data folder"
    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(b"not a checkpoint")
    assert main(["--train-data", data, "-o", str(tmp_path / "o"), "--resume", str(junk), "--size", "64x64"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"pva-train: error: {junk}: ") and "\n" not in err
    with pytest.raises(SystemExit):
        main(["--train-data", data, "-o", str(tmp_path / "o"), "--size", "100x64"])  # not a multiple of 32


def test_plane_cross_entropy_targets_the_two_planes_around_the_depth():
    hyp = torch.tensor([[1.0, 2.0, 3.0, 4.0]])
    gt = torch.tensor([[[2.25, 3.9], [0.5, 4.5]]])  # the second row is outside the planes
    p = torch.full((1, 4, 2, 2), 0.25)
    p[0, :, 0, 0] = torch.tensor([0.0, 0.75, 0.25, 0.0])
    p[0, :, 0, 1] = torch.tensor([0.0, 0.0, 0.1, 0.9])
    want = -(0.75 * np.log(0.75) + 0.25 * np.log(0.25) + 0.1 * np.log(0.1) + 0.9 * np.log(0.9)) / 2
    mask = torch.ones_like(gt)
    assert float(plane_cross_entropy(p, hyp, gt, mask)) == pytest.approx(want, rel=1e-6)
    # the same with planes in decreasing order, and masked pixels left out
    assert float(plane_cross_entropy(p.flip(1), hyp.flip(1), gt, mask)) == pytest.approx(want, rel=1e-6)
    mask[0, 0, 1] = 0
    assert float(plane_cross_entropy(p, hyp, gt, mask)) == pytest.approx(-(0.75 * np.log(0.75) + 0.25 * np.log(0.25)), rel=1e-6)


def test_confidence_off_surface_is_the_mean_confidence_where_ground_truth_is_missing():
    conf = torch.tensor([[[0.9, 0.2], [0.6, 0.1]]], requires_grad=True)
    mask = torch.tensor([[[1.0, 0.0], [0.0, 1.0]]])
    loss = confidence_off_surface(conf, mask)
    assert float(loss.detach()) == pytest.approx(0.4)
    loss.backward()
    # only the two pixels without ground truth are pushed (down, by gradient descent)
    np.testing.assert_allclose(conf.grad.numpy(), [[[0.0, 0.5], [0.5, 0.0]]])
    full = confidence_off_surface(conf, torch.ones_like(mask))
    assert float(full.detach()) == 0.0 and full.requires_grad


def test_confidence_on_surface_holds_up_the_confidence_where_the_depth_is_right():
    conf = torch.tensor([[[0.9, 0.2], [0.6, 0.1]]], requires_grad=True)
    est = torch.tensor([[[1.0, 2.0], [3.0, 4.0]]])
    gt = torch.tensor([[[1.005, 2.0], [3.5, 4.0]]])  # right, right, 14% off, right
    mask = torch.tensor([[[1.0, 1.0], [1.0, 0.0]]])  # the last pixel has no ground truth
    loss = confidence_on_surface(conf, est, gt, mask)
    assert float(loss.detach()) == pytest.approx(((1 - 0.9) + (1 - 0.2)) / 2)
    loss.backward()
    # only the right estimates are pushed (up); the wrong one and the void are left free
    np.testing.assert_allclose(conf.grad.numpy(), [[[-0.5, -0.5], [0.0, 0.0]]])
    none = confidence_on_surface(conf, est + 1.0, gt, mask)
    assert float(none.detach()) == 0.0 and none.requires_grad


def test_confidence_on_surface_void_only_skips_the_samples_without_a_void():
    conf = torch.tensor([[[0.9, 0.2]], [[0.6, 0.1]]])
    depth = torch.ones(2, 1, 2)
    mask = torch.tensor([[[1.0, 0.0]], [[1.0, 1.0]]])  # a void in the first sample only
    assert float(confidence_on_surface(conf, depth, depth, mask)) == pytest.approx(((1 - 0.9) + (1 - 0.6) + (1 - 0.1)) / 3)
    assert float(confidence_on_surface(conf, depth, depth, mask, void_only=True)) == pytest.approx(1 - 0.9)
    assert float(confidence_on_surface(conf, depth, depth, torch.ones_like(mask), void_only=True)) == 0.0


def test_off_surface_term_lowers_the_confidence_on_a_void(tmp_path):
    """Studio scenes (a void behind the objects): training with the term makes the
    model less sure on the void than the same run without it."""
    root = tmp_path / "studio"
    generate_scenes(root, [2, 5], n_views=3, size=(72, 72), depth_num=8, ss=1, mix="studio", rigs=("ring",))
    opts = dict(train_data=str(root), epochs=8, lr=1e-3, augment=False, seed=0, keep_epochs=False, **TINY)
    samples = build_dataset(TrainOptions(out_dir=str(tmp_path), **opts), str(root), None, train=True)
    samples = [samples[i] for i in range(len(samples))]
    assert np.mean([(s["mask"] == 0).mean() for s in samples]) > 0.2  # the void has no ground truth
    void_conf = {}
    for w in (0.0, 1.0):
        run = tmp_path / f"w{w}"
        train(TrainOptions(out_dir=str(run), off_surface_weight=w, **opts))
        confs = _confidence_maps(run, samples)
        void_conf[w] = float(np.concatenate([c[s["mask"] == 0] for c, s in zip(confs, samples)]).mean())
    assert void_conf[1.0] < void_conf[0.0] - 0.1, void_conf  # measured 0.41 against 0.68


def _confidence_maps(run_dir, samples) -> list[np.ndarray]:
    """The trained model's 4-plane confidence map [H, W] of each sample."""
    model, _, _ = load_checkpoint(run_dir / "latest.ckpt")
    model.eval()
    with torch.no_grad():
        return [model(*network_inputs({k: torch.from_numpy(v)[None] for k, v in s.items()}))["confidence"][0].numpy() for s in samples]


def _mean_confidence(run_dir, samples) -> float:
    """The trained model's mean 4-plane confidence over the given samples."""
    return float(np.mean([float(c.mean()) for c in _confidence_maps(run_dir, samples)]))


# Measured on 2 cores, 4 seeds, 48 steps (the numbers in docs/opencv.md): the
# with-CE minus without-CE confidence is 0.137 +- 0.015 (OpenCV 5.1) and
# 0.127 +- 0.029 (OpenCV 4.14) (mean +- seed-to-seed std), every seed above 0.08;
# after 6 steps it is only 0.04 +- 0.02, which a 0.05 margin cannot separate.
CE_SEEDS = (0, 1, 2, 3)
CE_EPOCHS = 8  # x 6 samples = 48 steps per run
CE_MIN_EFFECT = 0.05


def test_cross_entropy_term_sharpens_the_distribution(data, tmp_path):
    # Per seed, the same initial weights and data order with and without the
    # term; the claim is the paired difference of the mean 4-plane confidence on
    # the training samples, which is large next to its seed-to-seed spread (the
    # confidence level itself varies by seed about as much as the effect).
    samples = build_dataset(TrainOptions(train_data=data, out_dir=str(tmp_path), augment=False, **TINY), data, None, train=True)
    samples = [samples[i] for i in range(len(samples))]
    confs = {}
    for seed in CE_SEEDS:
        for w in (0.0, 1.0):
            run = tmp_path / f"ce{w}_s{seed}"
            train(TrainOptions(train_data=data, out_dir=str(run), epochs=CE_EPOCHS, lr=1e-3, ce_weight=w, augment=False, seed=seed, keep_epochs=False, **TINY))
            confs[seed, w] = _mean_confidence(run, samples)
    diffs = np.array([confs[s, 1.0] - confs[s, 0.0] for s in CE_SEEDS])
    report = {"diffs": diffs.round(4).tolist(), "mean": round(float(diffs.mean()), 4), "std": round(float(diffs.std(ddof=1)), 4), "confs": confs}
    assert diffs.min() > 0, report  # sharper for every seed
    assert diffs.mean() > 2 * diffs.std(ddof=1), report  # the effect stands out of the seed-to-seed spread
    assert diffs.mean() > CE_MIN_EFFECT, report  # and is large, not just consistent
