"""The generator's public entry points: scenes and datasets on disk.

``generate_scene(out_dir, seed, n_views, size=(w, h), rig='arc'|'walk', ...)``
    one MVSNet-layout scene with ground-truth depth (see ``layouts``).
``generate_scenes(out_root, seeds, ...)``
    ``out_root/scene_%06d`` per seed plus ``out_root/<split>.txt`` listing them.
``generate_dtu_layout(out_root, seeds, ...)``
    MVSNet's DTU training layout: one shared rig, ``n_lights`` lightings per view.
"""
from __future__ import annotations

import os
from typing import Iterable

import numpy as np

from pvamvs.core.atomic import write_bytes_atomic
from pvamvs.core.errors import InputError
from pvamvs.synthetic.composition import check_mix_inputs
from pvamvs.synthetic.layouts import FEATURE_STRIDE, prepare_folder, write_dtu_cameras, write_dtu_scan, write_list, write_mvsnet_scene
from pvamvs.synthetic.pairs import pair_lists, view_scores
from pvamvs.synthetic.rigs import arc_rig
from pvamvs.synthetic.scene import RIG_STREAM, RenderedScene, depth_range, render_scene, with_range


def generate_scene(
    out_dir: str | os.PathLike,
    seed: int,
    n_views: int = 10,
    size: tuple[int, int] = (320, 256),
    rig: str = "arc",
    mix: str = "train",
    depth_num: int = 48,
    heterogeneity: float = 1.0,
    noise: bool = True,
    overwrite: bool = False,
    ss: int = 2,
    camera: str = "default",
) -> RenderedScene:
    """Render scene ``seed`` and write it to ``out_dir``; returns it (in memory too).

    The cam files' depth line has ``depth_num`` intervals, so a model with
    D = ``depth_num`` planes uses the file's range as is.
    """
    out_dir = os.fspath(out_dir)
    check_mix_inputs(mix)
    prepare_folder(out_dir, overwrite)  # fail before minutes of rendering
    scene = render_scene(seed, n_views, size, rig, mix, depth_num, heterogeneity, noise, 1, ss, camera=camera)
    write_mvsnet_scene(out_dir, scene, overwrite=True)
    return scene


def scene_dir_name(seed: int) -> str:
    return f"scene_{seed:06d}"


def generate_scenes(
    out_root: str | os.PathLike,
    seeds: Iterable[int],
    split: str = "train",
    rigs: tuple[str, ...] = ("arc", "walk"),
    rig_weights: tuple[float, ...] | None = None,
    skip_existing: bool = True,
    **kwargs,
) -> list[str]:
    """One scene folder per seed; the rig of each is drawn from the seed.

    A folder that already has its ``scene.json`` (written last) is kept, so an
    interrupted run can be restarted. ``out_root/<split>.txt`` keeps the complete
    scenes it listed and adds this call's after them, so that calls with other
    seeds add to a split rather than replace it. Returns the names it lists.
    """
    out_root = os.fspath(out_root)
    check_mix_inputs(kwargs.get("mix", "train"))
    os.makedirs(out_root, exist_ok=True)
    p = np.asarray(rig_weights if rig_weights is not None else [1.0] * len(rigs), np.float64)
    names = []
    for seed in seeds:
        name = scene_dir_name(seed)
        path = os.path.join(out_root, name)
        names.append(name)
        if skip_existing and os.path.isfile(os.path.join(path, "scene.json")):
            continue
        rig = str(np.random.default_rng([seed, 99]).choice(list(rigs), p=p / p.sum()))
        generate_scene(path, seed, rig=rig, overwrite=True, **kwargs)
    list_path = os.path.join(out_root, f"{split}.txt")
    listed = _listed_scenes(out_root, list_path)
    seen = set(listed)
    names = listed + [n for n in dict.fromkeys(names) if n not in seen]
    write_bytes_atomic(list_path, ("\n".join(names) + "\n").encode())
    return names


def _listed_scenes(out_root: str, list_path: str) -> list[str]:
    """The names ``list_path`` lists whose folder holds a complete scene (none without the file)."""
    if not os.path.isfile(list_path):
        return []
    with open(list_path, encoding="utf-8", errors="replace") as f:
        names = [line.strip() for line in f if line.strip()]
    return [n for n in dict.fromkeys(names) if os.path.isfile(os.path.join(out_root, n, "scene.json"))]


def generate_dtu_layout(
    out_root: str | os.PathLike,
    seeds: Iterable[int],
    n_views: int = 10,
    size: tuple[int, int] = (320, 256),
    n_lights: int = 3,
    rig_seed: int = 0,
    mix: str = "train",
    depth_num: int = 48,
    split: str = "train",
    heterogeneity: float = 1.0,
    ss: int = 2,
    overwrite: bool = False,
) -> list[RenderedScene]:
    """Scans ``scan<seed>`` seen by one arc rig (from ``rig_seed``), as DTU's 49-camera rig.

    The cameras' depth range covers every scan's visible depths (DTU uses
    one range, 425-935 mm, for all scans). Image sizes must be multiples of
    4 so that the 1/4 depth maps line up with ``K / 4``.
    """
    out_root = os.fspath(out_root)
    w, h = size
    if w % FEATURE_STRIDE or h % FEATURE_STRIDE:
        raise InputError(out_root, f"DTU layout needs sizes divisible by {FEATURE_STRIDE}, got {w}x{h}")
    check_mix_inputs(mix)
    prepare_folder(out_root, overwrite)
    rig = arc_rig(np.random.default_rng([rig_seed, RIG_STREAM]), n_views, (w, h))
    scenes = []
    for seed in seeds:
        scene = render_scene(seed, n_views, size, rig, mix, depth_num, heterogeneity, True, n_lights, ss)
        write_dtu_scan(out_root, scene)
        scenes.append(scene)
    dmin, dmax = depth_range([d for s in scenes for d in s.depths], 0.03)
    cams = [with_range(c, dmin, dmax, depth_num) for c in rig.cameras]
    # Pairs from all scans' depths together: the rig is shared, so its pairs are too.
    scores = sum(view_scores(rig.cameras, s.depths) for s in scenes)
    write_dtu_cameras(out_root, cams, pair_lists(scores))
    write_list(out_root, split, [f"scan{s.seed}" for s in scenes])
    return scenes
