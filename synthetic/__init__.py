"""Torch-free synthetic multi-view scenes with exact depth, for training, tests and the demo.

NumPy and OpenCV only (``pva-demo`` runs without torch). Entry points::

    generate_scene(out_dir, seed, n_views=10, size=(320, 256), rig="arc", mix="train", depth_num=48)
    render_scene(seed, n_views, size, rig, mix, ...) -> RenderedScene   # in memory
    generate_scenes(out_root, seeds, split="train", ...)                # many, + list file
    generate_dtu_layout(out_root, seeds, ...)                           # MVSNet's DTU training layout
    gt_points(cameras, depths, step=4) / scene_gt_points(scene_dir)     # ground-truth cloud

Command line: ``python -m pvamvs.synthetic {scene,scenes,dtu,gt-cloud} ...``.
"""
from pvamvs.synthetic.composition import MIXES
from pvamvs.synthetic.generate import generate_dtu_layout, generate_scene, generate_scenes
from pvamvs.synthetic.ground_truth import gt_points, median_scene_depth, read_scene_depths, scene_gt_points
from pvamvs.synthetic.rigs import RIGS
from pvamvs.synthetic.scene import RenderedScene, render_scene

__all__ = [
    "MIXES",
    "RIGS",
    "RenderedScene",
    "generate_dtu_layout",
    "generate_scene",
    "generate_scenes",
    "gt_points",
    "median_scene_depth",
    "read_scene_depths",
    "render_scene",
    "scene_gt_points",
]
