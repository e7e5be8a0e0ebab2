"""The Python API and the commands are one path: same inputs and defaults, same files."""
from __future__ import annotations

import json

from scene_factory import write_scene
from support import run_cmd

from pvamvs.pipeline import reconstruct
from pvamvs.runtime import DepthModel, bundled_model_path, load_scene
from pvamvs.synthetic import generate_scene


def test_api_defaults_give_the_cli_cloud_byte_for_byte(tmp_path):
    # The bundled model records its own threshold (0.5), which differs from
    # FusionOptions' 0.9: an API that fused with the dataclass default would differ.
    # a rendered scene (real geometry), so that the bundled model fuses points to compare
    scene_dir = tmp_path / "scene"
    generate_scene(scene_dir, 100140, n_views=5, size=(128, 96), mix="demo")
    run_cmd("pva-infer", str(scene_dir), "-o", str(tmp_path / "cli"), "--levels", "2")
    from pvamvs.pipeline import InferOptions, ReconstructOptions

    model = DepthModel(bundled_model_path())
    rec = reconstruct(model, load_scene(scene_dir), tmp_path / "api", ReconstructOptions(infer=InferOptions(levels=2)))
    cli_ply = (tmp_path / "cli" / "fused.ply").read_bytes()
    assert rec.fused.points > 0
    assert (tmp_path / "api" / "fused.ply").read_bytes() == cli_ply
    cli = json.loads((tmp_path / "cli" / "summary.json").read_text())["fusion"]["options"]
    api = json.loads((tmp_path / "api" / "summary.json").read_text())["fusion"]["options"]
    assert cli == api and api["conf"] == model.info.fusion_conf != 0.9
    for name in ("pair.txt", "depth_est/00000000.pfm", "levels/1/confidence/00000003.pfm"):
        assert (tmp_path / "api" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name


def test_a_stereo_pair_runs_with_sources_repeated(tmp_path):
    # Two photos: each view has one source, the bundled model takes four.
    scene_dir = write_scene(tmp_path / "pair", n_views=2, size=(96, 64))
    proc = run_cmd("pva-infer", str(scene_dir), "-o", str(tmp_path / "out"), "--levels", "1", "--min-views", "1")
    assert "warning: the model takes N=5 views but no view has more than 1 sources" in proc.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [v["sources"] for v in summary["views"]] == [[1, 1, 1, 1], [0, 0, 0, 0]]


def test_pva_fuse_on_an_infer_folder_alone_gives_the_same_cloud(tmp_path):
    # pva-fuse OUT: the scene is the one OUT/summary.json records, the sources OUT/pair.txt's.
    scene_dir = write_scene(tmp_path / "scene", n_views=5, size=(128, 96))
    run_cmd("pva-infer", str(scene_dir), "-o", str(tmp_path / "out"), "--levels", "1")
    run_cmd("pva-fuse", str(tmp_path / "out"), "-o", str(tmp_path / "again.ply"))
    assert (tmp_path / "again.ply").read_bytes() == (tmp_path / "out" / "fused.ply").read_bytes()
