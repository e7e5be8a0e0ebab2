"""Training/validation samples from the three on-disk layouts, as torch Datasets.

Every reader yields the same sample (NumPy arrays; the default collate makes
tensors of them):

* ``imgs``          float32 [N,3,H,W]  RGB in [0,1], view 0 the reference
* ``proj``          float32 [N,4,4]    ``[[K/4 @ [R|t]], [0 0 0 1]]`` at feature resolution
* ``depth_values``  float32 [D]        the reference's hypotheses
* ``depth``         float32 [H/4,W/4]  ground truth; map pixel (x, y) = image pixel (4x, 4y)
* ``mask``          float32 [H/4,W/4]  1 where the ground truth is valid and inside the depth range

Layouts:

* :class:`SyntheticDataset` - MVSNet scene folders (``images/``, ``cams/``,
  ``pair.txt``) with full-resolution ``depths/%08d.pfm``, as ``pvamvs.synthetic``
  writes; a list file names the scene folders.
* :class:`DTUDataset` - MVSNet's preprocessed DTU training release
  (``Cameras/train`` with K at 1/4, ``Cameras/pair.txt``, ``Rectified/<scan>_train``,
  ``Depths/<scan>_train`` at 1/4); every lighting is a sample, as in MVSNet.
* :class:`BlendedMVSDataset` - ``<pid>/blended_images``, ``<pid>/cams`` (with
  ``pair.txt``), ``<pid>/rendered_depth_maps`` at full resolution.

Sources are chosen by ``pva-infer``'s rule (:mod:`pvamvs.core.source_choice`): the
first N-1 of the reference's pair list scoring at least ``min_source_score`` of its
best (0, the default: the first N-1 whatever their scores), cycled when fewer. The depth range is the cam file's ``depth_min`` to
``depth_min + D_file * interval * interval_scale`` (``D_file`` = the cam file's plane
count, else ``default_depth_num``), sampled with D planes linearly or in inverse depth
exactly as the runtime samples them. Every file a sample needs is checked when
the dataset is built, so a bad dataset fails at once with the file's name.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import cv2
import numpy as np
from torch.utils.data import Dataset

from pvamvs.core.camera import Camera
from pvamvs.core.errors import InputError
from pvamvs.core.hypotheses import depth_hypotheses
from pvamvs.core.images import load_image
from pvamvs.core.mvsnet_files import find_image, read_cam_file, read_scored_pair_file
from pvamvs.core.pfm import read_pfm
from pvamvs.core.source_choice import select_sources
from pvamvs.models.config import PLANE_MULTIPLE, is_plane_count

STRIDE = 4  # network depth maps are 1/4 of the image
SIZE_MULTIPLE = 32


@dataclass(frozen=True)
class Augment:
    """Field-standard photometric augmentation, drawn independently per view.

    brightness/contrast/saturation are +- fractions, hue a +- shift in
    degrees, gamma a +- exponent change; ``noise`` the std of added Gaussian
    noise. ``crop`` picks the crop window at random (else centred).
    """

    brightness: float = 0.25
    contrast: float = 0.25
    saturation: float = 0.2
    hue: float = 4.0
    gamma: float = 0.15
    noise: float = 0.01
    crop: bool = True


NO_AUGMENT = Augment(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, crop=False)


def jitter_colour(img: np.ndarray, aug: Augment, rng: np.random.Generator) -> np.ndarray:
    """One view's colour jitter; img float32 [H,W,3] in [0,1]."""
    out = img
    if aug.hue > 0 or aug.saturation > 0:
        hsv = cv2.cvtColor(out, cv2.COLOR_RGB2HSV)  # float: H in degrees, S and V in [0,1]
        hsv[..., 0] = (hsv[..., 0] + rng.uniform(-aug.hue, aug.hue)) % 360.0
        hsv[..., 1] = np.clip(hsv[..., 1] * (1 + rng.uniform(-aug.saturation, aug.saturation)), 0, 1)
        out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    if aug.brightness > 0:
        out = out * (1 + rng.uniform(-aug.brightness, aug.brightness))
    if aug.contrast > 0:
        mean = out.mean()
        out = (out - mean) * (1 + rng.uniform(-aug.contrast, aug.contrast)) + mean
    out = np.clip(out, 0.0, 1.0)
    if aug.gamma > 0:
        out = out ** (1 + rng.uniform(-aug.gamma, aug.gamma))
    if aug.noise > 0:
        out = out + rng.normal(0, aug.noise, out.shape).astype(np.float32)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


@dataclass
class SampleSpec:
    """Everything one sample needs from disk; built and checked up front."""

    images: list[str]
    cams: list[str]
    depth: str
    mask: str | None = None  # a PNG mask (DTU's depth_visual); else depth > 0
    cams_at_quarter: bool = False  # DTU's Cameras/train hold K / 4
    depth_at_quarter: bool = False  # DTU's Depths are 1/4 size
    depth_num: int | None = None  # the plane count its list line gives; None: the batch's


def _require(path: str, what: str) -> str:
    if not os.path.isfile(path):
        raise InputError(path, f"missing {what}")
    return path


def read_list(path: str) -> list[str]:
    """Non-empty, non-comment lines of a list file."""
    try:
        with open(path, encoding="utf-8") as f:
            names = [ln.strip() for ln in f if ln.strip() and not ln.lstrip().startswith("#")]
    except OSError as e:
        raise InputError(path, f"cannot read list file ({e.strerror})") from None
    if not names:
        raise InputError(path, "list file names no scenes")
    return names


def read_scene_list(path: str) -> list[tuple[str, int | None]]:
    """A synthetic list file's (scene, plane count or None) pairs: a line is a folder,
    optionally followed by the plane count that scene's samples train at."""
    out = []
    for line in read_list(path):
        name, *rest = line.split()
        if len(rest) > 1 or (rest and not (rest[0].isdigit() and is_plane_count(int(rest[0])))):
            raise InputError(path, f"line {line!r}: expected a scene folder, optionally followed by a plane count (a positive multiple of {PLANE_MULTIPLE})")
        out.append((name, int(rest[0]) if rest else None))
    return out


class MVSDataset(Dataset):
    """Shared sample assembly; subclasses fill ``self.specs``."""

    def __init__(
        self,
        n_views: int,
        depth_num: int,
        depth_sampling: str = "linear",
        size: tuple[int, int] | None = None,
        augment: Augment | None = None,
        seed: int = 0,
        interval_scale: float = 1.0,
        default_depth_num: int = 192,
        min_source_score: float = 0.0,
    ):
        if n_views < 2:
            raise ValueError(f"n_views must be >= 2, got {n_views}")
        if size is not None and (size[0] % SIZE_MULTIPLE or size[1] % SIZE_MULTIPLE):
            raise ValueError(f"crop size must be a multiple of {SIZE_MULTIPLE}, got {size[0]}x{size[1]}")
        self.n_views = n_views
        self.depth_num = depth_num
        self.depth_sampling = depth_sampling
        self.size = size
        self.augment = augment
        self.seed = seed
        self.interval_scale = interval_scale
        self.default_depth_num = default_depth_num
        self.min_source_score = min_source_score
        self.epoch = 0
        self.specs: list[SampleSpec] = []

    def set_epoch(self, epoch: int) -> None:
        """Augmentations are a function of (seed, epoch, index): reproducible and resumable."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.specs)

    def plane_count(self, index: int, default: int) -> int:
        """The plane count sample ``index`` trains at: its list line's, else ``default``."""
        return self.specs[index].depth_num or default

    def has_listed_counts(self) -> bool:
        return any(s.depth_num is not None for s in self.specs)

    def _depth_values(self, cam: Camera, path: str, depth_num: int) -> tuple[np.ndarray, float, float]:
        if cam.depth_min is None or cam.depth_interval is None:
            raise InputError(path, "cam file has no depth line (needed for the hypotheses)")
        d_file = cam.depth_num or self.default_depth_num
        dmin = cam.depth_min
        dmax = dmin + d_file * cam.depth_interval * self.interval_scale
        return depth_hypotheses(cam, depth_num, self.depth_sampling, depth_range=(dmin, dmax)), dmin, dmax

    def __getitem__(self, index: int) -> dict:
        return self.sample(index, self.depth_num)

    def sample(self, index: int, depth_num: int) -> dict:
        """Sample ``index`` with ``depth_num`` hypotheses over its cam file's range."""
        spec = self.specs[index]
        rng = np.random.default_rng([self.seed, self.epoch, index])
        aug = self.augment or NO_AUGMENT
        imgs = [load_image(p) for p in spec.images]
        cams = []
        for p in spec.cams:
            cam = read_cam_file(p)
            cams.append(cam.scaled(STRIDE) if spec.cams_at_quarter else cam)
        raw = read_pfm(spec.depth)
        if raw.ndim != 2:
            raise InputError(spec.depth, "ground-truth depth must be a one-channel PFM")
        depth = raw if spec.depth_at_quarter else raw[::STRIDE, ::STRIDE]
        if spec.mask is not None:
            m = cv2.imread(spec.mask, cv2.IMREAD_GRAYSCALE)
            if m is None:
                raise InputError(spec.mask, "cannot decode mask image")
            valid = m > 127
        else:
            valid = depth > 0
        h, w = imgs[0].shape[:2]
        if any(im.shape[:2] != (h, w) for im in imgs):
            raise InputError(spec.images[0], "the views of a sample differ in size")
        if depth.shape != (h // STRIDE, w // STRIDE) and depth.shape != (-(-h // STRIDE), -(-w // STRIDE)):
            raise InputError(spec.depth, f"depth map is {depth.shape[1]}x{depth.shape[0]}, image {w}x{h} needs 1/{STRIDE} of it")
        if valid.shape != depth.shape:
            raise InputError(spec.mask or spec.depth, "mask and depth map differ in size")
        cw, ch = self.size or ((w // SIZE_MULTIPLE) * SIZE_MULTIPLE, (h // SIZE_MULTIPLE) * SIZE_MULTIPLE)
        if cw > w or ch > h or cw == 0 or ch == 0:
            raise InputError(spec.images[0], f"image {w}x{h} is smaller than the crop {cw}x{ch}")
        # Crop offsets are multiples of 4 so the 1/4 depth grid stays on image pixels (4x, 4y).
        if aug.crop:
            x0 = STRIDE * int(rng.integers(0, (w - cw) // STRIDE + 1))
            y0 = STRIDE * int(rng.integers(0, (h - ch) // STRIDE + 1))
        else:
            x0 = STRIDE * (((w - cw) // 2) // STRIDE)
            y0 = STRIDE * (((h - ch) // 2) // STRIDE)
        qy, qx = slice(y0 // STRIDE, (y0 + ch) // STRIDE), slice(x0 // STRIDE, (x0 + cw) // STRIDE)
        out_imgs, proj = [], []
        for im, cam in zip(imgs, cams):
            im = im[y0 : y0 + ch, x0 : x0 + cw]
            if self.augment is not None:
                im = jitter_colour(im, aug, rng)
            out_imgs.append(np.ascontiguousarray(im.transpose(2, 0, 1)))
            proj.append(cam.cropped(x0, y0).scaled(1.0 / STRIDE).projection())
        depth_values, dmin, dmax = self._depth_values(cams[0], spec.cams[0], depth_num)
        depth = np.ascontiguousarray(depth[qy, qx], dtype=np.float32)
        # Ground truth outside the cam file's range cannot be estimated: no loss there.
        valid = valid[qy, qx] & np.isfinite(depth) & (depth >= dmin) & (depth <= dmax)
        return {
            "imgs": np.stack(out_imgs).astype(np.float32),
            "proj": np.stack(proj).astype(np.float32),
            "depth_values": depth_values.astype(np.float32),
            "depth": np.where(valid, depth, 0.0).astype(np.float32),
            "mask": valid.astype(np.float32),
        }

    def _views(self, pairs: dict[int, list[tuple[int, float]]], pair_path: str) -> list[tuple[int, list[int]]]:
        """Each reference with its N-1 sources, chosen as ``pva-infer`` chooses them."""
        out = []
        for ref in sorted(pairs):
            ids, scores = [s for s, _ in pairs[ref]], [sc for _, sc in pairs[ref]]
            srcs = select_sources(ids, self.n_views - 1, scores, self.min_source_score)[0]
            if srcs:
                out.append((ref, srcs))
        if not out:
            raise InputError(pair_path, "no view has a source view")
        return out


class SyntheticDataset(MVSDataset):
    """Scene folders in the MVSNet layout with ``depths/`` (``pvamvs.synthetic``'s output).

    ``scenes``: a list of folders, or a root folder plus ``list_file`` naming
    its sub-folders (default ``<root>/train.txt``), each optionally with a plane count
    (:func:`read_scene_list`).
    """

    def __init__(self, root: str, list_file: str | None = None, scenes: list[str] | None = None, **kwargs):
        super().__init__(**kwargs)
        root = os.fspath(root)
        if scenes is None:
            list_file = list_file or os.path.join(root, "train.txt")
            listed = [(os.path.join(root, n), d) for n, d in read_scene_list(list_file)]
        else:
            listed = [(s, None) for s in scenes]
        for scene, depth_num in listed:
            if not os.path.isdir(scene):
                raise InputError(scene, "no such scene folder")
            pair_path = _require(os.path.join(scene, "pair.txt"), "pair file")
            for ref, srcs in self._views(read_scored_pair_file(pair_path), pair_path):
                ids = [ref] + srcs
                imgs = []
                for v in ids:
                    img = find_image(os.path.join(scene, "images"), v)
                    if img is None:
                        raise InputError(os.path.join(scene, "images", f"{v:08d}.*"), f"missing image for view {v}")
                    imgs.append(img)
                cams = [_require(os.path.join(scene, "cams", f"{v:08d}_cam.txt"), f"cam file for view {v}") for v in ids]
                depth = _require(os.path.join(scene, "depths", f"{ref:08d}.pfm"), f"ground-truth depth for view {ref}")
                self.specs.append(SampleSpec(imgs, cams, depth, depth_num=depth_num))


class DTUDataset(MVSDataset):
    """MVSNet's DTU training layout; ``lights`` picks lighting indices (DTU: 0-6)."""

    def __init__(self, root: str, list_file: str | None = None, lights: tuple[int, ...] | None = None, **kwargs):
        kwargs.setdefault("default_depth_num", 192)
        super().__init__(**kwargs)
        root = os.fspath(root)
        list_file = list_file or os.path.join(root, "lists", "train.txt")
        pair_path = _require(os.path.join(root, "Cameras", "pair.txt"), "pair file")
        views = self._views(read_scored_pair_file(pair_path), pair_path)
        cam = lambda v: _require(os.path.join(root, "Cameras", "train", f"{v:08d}_cam.txt"), f"cam file for view {v}")  # noqa: E731
        for scan in read_list(list_file):
            rect = os.path.join(root, "Rectified", f"{scan}_train")
            deps = os.path.join(root, "Depths", f"{scan}_train")
            if not os.path.isdir(rect):
                raise InputError(rect, f"missing image folder for {scan}")
            scan_lights = lights if lights is not None else self._lights_of(rect)
            for ref, srcs in views:
                ids = [ref] + srcs
                depth = _require(os.path.join(deps, f"depth_map_{ref:04d}.pfm"), f"depth map of view {ref}")
                mask = _require(os.path.join(deps, f"depth_visual_{ref:04d}.png"), f"mask of view {ref}")
                cams = [cam(v) for v in ids]
                for light in scan_lights:
                    imgs = [_require(os.path.join(rect, f"rect_{v + 1:03d}_{light}_r5000.png"), f"image of view {v}, light {light}") for v in ids]
                    self.specs.append(SampleSpec(imgs, cams, depth, mask, cams_at_quarter=True, depth_at_quarter=True))

    @staticmethod
    def _lights_of(rect: str) -> tuple[int, ...]:
        found = set()
        for name in os.listdir(rect):
            parts = name.split("_")
            if name.startswith("rect_001_") and len(parts) == 4 and parts[2].isdigit():
                found.add(int(parts[2]))
        if not found:
            raise InputError(os.path.join(rect, "rect_001_*_r5000.png"), "no images of view 0 found")
        return tuple(sorted(found))


class BlendedMVSDataset(MVSDataset):
    """BlendedMVS: ``list_file`` (default ``<root>/training_list.txt``) names the scene ids."""

    def __init__(self, root: str, list_file: str | None = None, **kwargs):
        super().__init__(**kwargs)
        root = os.fspath(root)
        list_file = list_file or os.path.join(root, "training_list.txt")
        for pid in read_list(list_file):
            scene = os.path.join(root, pid)
            pair_path = _require(os.path.join(scene, "cams", "pair.txt"), "pair file")
            for ref, srcs in self._views(read_scored_pair_file(pair_path), pair_path):
                ids = [ref] + srcs
                imgs = [_require(os.path.join(scene, "blended_images", f"{v:08d}.jpg"), f"image of view {v}") for v in ids]
                cams = [_require(os.path.join(scene, "cams", f"{v:08d}_cam.txt"), f"cam file for view {v}") for v in ids]
                depth = _require(os.path.join(scene, "rendered_depth_maps", f"{ref:08d}.pfm"), f"depth map of view {ref}")
                self.specs.append(SampleSpec(imgs, cams, depth))


FORMATS = {"synthetic": SyntheticDataset, "dtu": DTUDataset, "blendedmvs": BlendedMVSDataset}
