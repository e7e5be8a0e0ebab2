"""pipeline.fuse.fuse_result: MMP's unset thresholds follow the fusion threshold, as the CLIs set them."""
from __future__ import annotations

import numpy as np
import pytest

from pvamvs.core.errors import InputError
from pvamvs.fusion.filter_fuse import FusionOptions
from pvamvs.fusion.mmp import MMPOptions
from pvamvs.pipeline.fuse import fuse_result
from pvamvs.pipeline.infer import InferOptions, infer_scene
from pvamvs.runtime.bundled import bundled_model_path
from pvamvs.runtime.onnx_model import DepthModel
from pvamvs.runtime.scene_loader import load_scene
from pvamvs.synthetic import generate_scene


def test_mmp_thresholds_left_unset_follow_the_fusion_threshold(tmp_path):
    try:
        model = DepthModel(bundled_model_path(), threads=1)
    except InputError as e:
        pytest.skip(f"no bundled model: {e}")
    # a rendered scene on which the two MMP rules replace different pixels at threshold 0.3
    generate_scene(tmp_path / "scene", 100140, n_views=5, size=(128, 96), mix="demo")
    scene = load_scene(tmp_path / "scene")
    result = infer_scene(model, scene, str(tmp_path / "out"), InferOptions(levels=2, previews=False))
    fusion = FusionOptions(conf=0.3, min_views=1)

    def fused(mmp):
        return fuse_result(result, scene, str(tmp_path / "fused.ply"), fusion, mmp)

    implicit, following, paper = fused(None), fused(MMPOptions().for_threshold(0.3)), fused(MMPOptions(eps_low=0.5, eps_high=0.9))
    assert following.mmp_replaced != paper.mmp_replaced  # the two rules differ on this scene
    assert implicit.mmp_replaced == following.mmp_replaced and np.array_equal(implicit.xyz, following.xyz)
