"""pva-fuse as a user runs it, on a small analytic scene written to disk."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from fusion_scenes import SyntheticScene, make_scene, perturb
from support import run_cmd

from pvamvs.cli.fuse import main
from pvamvs.core.mvsnet_files import format_cam
from pvamvs.core.pfm import write_pfm
from pvamvs.core.ply import read_ply
from pvamvs.fusion.depth_io import read_depth_folder
from pvamvs.fusion.filter_fuse import FusionOptions, fuse_depth_maps

MAP = (40, 30)  # depth maps; images are 4x larger


def write_case(root: Path, levels: bool = False, coarse: tuple[int, int] | None = None) -> tuple[Path, Path, SyntheticScene]:
    """``coarse``: (h, w) of the level-1 maps (default: half of level 0's)."""
    scene = make_scene(6, MAP[0], MAP[1], 4, spread_deg=8)
    rng = np.random.default_rng(0)
    sc, dp = root / "scene", root / "depths"
    for sub in ("images", "cams"):
        (sc / sub).mkdir(parents=True)
    for sub in ("depth_est", "confidence"):
        (dp / sub).mkdir(parents=True)
    lines = [str(len(scene.pairs))]
    for v, cam in scene.cameras.items():
        img = np.full((4 * MAP[1], 4 * MAP[0], 3), 40 * v, np.uint8)
        cv2.imwrite(str(sc / "images" / f"{v:08d}.png"), img)
        (sc / "cams" / f"{v:08d}_cam.txt").write_text(format_cam(cam.scaled(4)) + "400 2 192\n")
        lines += [str(v), f"{len(scene.pairs[v])} " + " ".join(f"{s} 1.0" for s in scene.pairs[v])]
        write_pfm(dp / "depth_est" / f"{v:08d}.pfm", perturb(scene.depths[v], 0.001, 0.02, rng))
        write_pfm(dp / "confidence" / f"{v:08d}.pfm", np.full(scene.depths[v].shape, 0.95, np.float32))
        if levels:
            for k in (0, 1):
                for sub in ("depth_est", "confidence"):
                    (dp / "levels" / str(k) / sub).mkdir(parents=True, exist_ok=True)
                shape = (MAP[1] >> k, MAP[0] >> k) if not (k and coarse) else coarse
                d = SyntheticScene.render(cam.scaled(shape[1] / MAP[0], shape[0] / MAP[1]), shape)
                c = np.full(shape, 0.95 if k else 0.3, np.float32)
                write_pfm(dp / "levels" / str(k) / "depth_est" / f"{v:08d}.pfm", d)
                write_pfm(dp / "levels" / str(k) / "confidence" / f"{v:08d}.pfm", c)
    (sc / "pair.txt").write_text("\n".join(lines) + "\n")
    return sc, dp, scene


class Result:
    def __init__(self, rc: int, out: str, err: str):
        self.returncode, self.stdout, self.stderr = rc, out, err


@pytest.fixture
def fuse(capsys):
    """pva-fuse's main() in this process (a fresh process costs ~2 s of imports);
    test_cli_as_a_command runs the installed command itself."""

    def run(*args: str, check: bool = True) -> Result:
        capsys.readouterr()
        rc = main(list(args))
        captured = capsys.readouterr()
        if check and rc != 0:
            raise AssertionError(f"pva-fuse {' '.join(args)} failed ({rc}):\n{captured.err}")
        return Result(rc, captured.out, captured.err)

    return run


def test_cli_matches_the_api_and_writes_a_ply(tmp_path, fuse):
    sc, dp, scene = write_case(tmp_path)
    out = tmp_path / "cloud.ply"
    proc = fuse(str(sc), str(dp), "-o", str(out), "--stats", str(tmp_path / "s.json"))
    pts, rgb = read_ply(out)
    depths, confs = read_depth_folder(dp, scene.cameras)
    api, _, _ = fuse_depth_maps(scene.cameras, depths, confs, None, scene.pairs, FusionOptions())
    assert len(pts) > 1000 and np.array_equal(pts, api)
    assert f"{len(pts)} points from 6 views (confidence > " in proc.stdout
    stats = json.loads((tmp_path / "s.json").read_text())
    assert stats["points"] == len(pts) and [v["view"] for v in stats["views"]] == list(range(6))
    # each view's points carry that view's (uniform) image colour
    start = 0
    for v in stats["views"]:
        assert np.all(rgb[start : start + v["points"]] == 40 * v["view"])
        start += v["points"]


def test_cli_thresholds_and_masks(tmp_path, fuse):
    sc, dp, _ = write_case(tmp_path)
    a = fuse(str(sc), str(dp), "-o", str(tmp_path / "a.ply"), "--save-masks", str(tmp_path / "m"))
    b = fuse(str(sc), str(dp), "-o", str(tmp_path / "b.ply"), "--conf", "0.99", "-q", "--threads", "2")
    assert len(read_ply(tmp_path / "b.ply")[0]) == 0 and "photo" not in b.stdout
    names = sorted(p.name for p in (tmp_path / "m").iterdir())
    assert names[:3] == ["00000000_final.png", "00000000_geo.png", "00000000_photo.png"] and len(names) == 18
    final = cv2.imread(str(tmp_path / "m" / "00000000_final.png"), cv2.IMREAD_GRAYSCALE) > 0
    assert final.shape == (MAP[1], MAP[0]) and final.any() and "geo 0." in a.stdout


def test_cli_mmp(tmp_path, fuse):
    sc, dp, _ = write_case(tmp_path, levels=True)
    fuse(str(sc), str(dp), "-o", str(tmp_path / "plain.ply"))
    # level 0 of levels/ is right but unconfident (0.3): only MMP makes it usable
    proc = fuse(str(sc), str(dp), "-o", str(tmp_path / "mmp.ply"), "--mmp")
    assert "MMP level 1 -> 0: replaced" in proc.stdout
    assert len(read_ply(tmp_path / "mmp.ply")[0]) > 1000


def test_cli_mmp_levels_not_exactly_half(tmp_path, fuse):
    # pva-infer's pyramids round each level's image to multiples of 32, so a level
    # can be e.g. 16x12 under a 40x30 one; the map cameras follow the sizes.
    sc, dp, _ = write_case(tmp_path, levels=True, coarse=(12, 16))
    proc = fuse(str(sc), str(dp), "-o", str(tmp_path / "mmp.ply"), "--mmp")
    assert "MMP level 1 -> 0: replaced" in proc.stdout
    assert len(read_ply(tmp_path / "mmp.ply")[0]) > 1000
    big = dp / "levels" / "1" / "depth_est" / "00000002.pfm"
    write_pfm(big, np.ones((31, 40), np.float32))
    write_pfm(dp / "levels" / "1" / "confidence" / "00000002.pfm", np.ones((31, 40), np.float32))
    err = error_of(fuse, str(sc), str(dp), "-o", str(tmp_path / "x.ply"), "--mmp")
    assert f"{big}: level 1 map is 40x31, larger than level 0's 40x30" in err


def test_cli_reports_non_finite_depths(tmp_path, fuse):
    sc, dp, _ = write_case(tmp_path)
    d = np.full((MAP[1], MAP[0]), np.nan, np.float32)
    write_pfm(dp / "depth_est" / "00000002.pfm", d)
    proc = fuse(str(sc), str(dp), "-o", str(tmp_path / "c.ply"))
    assert f"dropped {MAP[0] * MAP[1]} non-finite depth values in views [2]" in proc.stderr
    assert "view   2: photo 0.9500" not in proc.stdout and np.isfinite(read_ply(tmp_path / "c.ply")[0]).all()


def error_of(fuse, *args: str) -> str:
    proc = fuse(*args, check=False)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pva-fuse: error: "), proc.stderr
    return lines[0]


def test_cli_bad_input_is_one_line_naming_the_file(tmp_path, fuse):
    sc, dp, _ = write_case(tmp_path)
    out = str(tmp_path / "c.ply")
    conf = dp / "confidence" / "00000003.pfm"
    conf.unlink()
    assert f"{conf}: missing confidence map for view 3" in error_of(fuse, str(sc), str(dp), "-o", out)
    write_pfm(conf, np.ones((5, 5), np.float32))
    assert f"{conf}: confidence is 5x5 but the depth map is 40x30" in error_of(fuse, str(sc), str(dp), "-o", out)
    conf.write_bytes(b"Pf\n40 30\n-1\n" + b"\0" * 100)
    assert f"{conf}: truncated PFM" in error_of(fuse, str(sc), str(dp), "-o", out)
    assert f"{tmp_path / 'nope'}: no such depth folder" in error_of(fuse, str(sc), str(tmp_path / "nope"), "-o", out)
    assert f"{dp / 'levels'}: missing folder" in error_of(fuse, str(sc), str(dp), "-o", out, "--mmp")
    bad_out = tmp_path / "no" / "c.ply"
    assert f"{bad_out}: output folder does not exist" in error_of(fuse, str(sc), str(dp), "-o", str(bad_out))
    empty = tmp_path / "empty"
    (empty / "depth_est").mkdir(parents=True)
    (empty / "confidence").mkdir()
    assert "no depth maps for the views of pair.txt" in error_of(fuse, str(sc), str(empty), "-o", out)
    assert not (tmp_path / "c.ply").exists()


def test_cli_as_a_command(tmp_path):
    sc, dp, _ = write_case(tmp_path)
    proc = run_cmd("pva-fuse", str(sc), str(dp), "-o", str(tmp_path / "c.ply"), "--min-views", "2", "-q")
    assert proc.stdout.startswith("pva-fuse: ") and len(read_ply(tmp_path / "c.ply")[0]) > 1000
    bad = run_cmd("pva-fuse", str(sc), str(tmp_path / "nope"), "-o", str(tmp_path / "d.ply"), check=False)
    assert bad.returncode == 2 and bad.stderr == f"pva-fuse: error: {tmp_path / 'nope'}: no such depth folder\n"


def test_fusion_never_imports_torch():
    code = (
        "import sys; import pvamvs.cli.fuse, pvamvs.fusion.mmp, pvamvs.fusion.filter_fuse, "
        "naive_fusion, fusion_scenes; print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=os.path.dirname(__file__)).stdout
    assert out.strip() == "False"


def test_cams_without_a_depth_line_fuse(fuse, tmp_path):
    # Fusion needs no depth range: cam files without their last line are fine here
    # (pva-infer, which does need one, refuses them).
    sc, dp, _ = write_case(tmp_path)
    with_range = fuse(str(sc), str(dp), "-o", str(tmp_path / "a.ply"), "-q")
    for cam in (sc / "cams").iterdir():
        cam.write_text(cam.read_text().replace("400 2 192\n", ""))
    without = fuse(str(sc), str(dp), "-o", str(tmp_path / "b.ply"), "-q")
    assert with_range.returncode == without.returncode == 0
    assert (tmp_path / "a.ply").read_bytes() == (tmp_path / "b.ply").read_bytes()


def test_an_infer_output_folder_alone_is_refused_without_a_recorded_scene(fuse, tmp_path):
    sc, dp, _ = write_case(tmp_path)
    proc = fuse(str(dp), "-o", str(tmp_path / "c.ply"), check=False)
    assert proc.returncode == 2 and "no scene recorded" in proc.stderr and proc.stderr.count("\n") == 1
