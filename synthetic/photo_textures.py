"""Photographic textures: crops of freely licensed photographs, made tileable.

Procedural noise has the power spectrum of photographs but not their edges,
strokes, shading or grain, which are what a network trained on renders meets in
real captures. These textures come from the sample photographs that ship inside
scikit-image's wheel (the ``photos`` extra): only those whose documentation states
CC0, the public domain or no known copyright restrictions (``PHOTOS``). None is from a stereo or multi-view
benchmark; the wheel's Middlebury motorcycle pair is deliberately left out, as are
drawings, scans, microscopy and synthetic images.

The files are found through the installed package's location without importing
scikit-image (which would import SciPy's image stack for nothing).

    photo_folder() -> folder with the sample photographs
    load_photos(folder=None) -> list of float32 [H,W,3] images in [0,1]
    photo_texture(rng, photos, size) -> tileable float32 [size,size,3]
"""
from __future__ import annotations

import importlib.util
import os

import cv2
import numpy as np

from pvamvs.core.errors import InputError

# file -> licence, as scikit-image's skimage.data documents each image
PHOTOS = {
    "brick.png": "CC0 (CC0Textures)",
    "grass.png": "CC0 (DeviantArt, linolafett)",
    "gravel.png": "CC0 (CC0Textures)",
    "camera.png": "CC0 (Lav Varshney)",
    "chelsea.png": "CC0 (Stefan van der Walt)",
    "coffee.png": "CC0 (Rachel Michetti)",
    "clock_motion.png": "public domain (Stefan van der Walt)",
    "rocket.jpg": "public domain (SpaceX)",
    "coins.png": "no known copyright restrictions (Brooklyn Museum)",
    "astronaut.png": "no known copyright restrictions (NASA)",
}


def photo_folder() -> str:
    """scikit-image's folder of sample images (``pip install 'pvamvsnet[photos]'``)."""
    spec = importlib.util.find_spec("skimage")
    if spec is None or not spec.submodule_search_locations:
        raise InputError(None, "photographic textures need scikit-image's sample photographs: pip install 'pvamvsnet[photos]'")
    return os.path.join(list(spec.submodule_search_locations)[0], "data")


def load_photos(folder: str | None = None) -> list[np.ndarray]:
    """The listed photographs present in ``folder`` (default: :func:`photo_folder`), as RGB
    float32 in [0,1]; an error when none is there."""
    folder = photo_folder() if folder is None else folder
    photos = []
    for name in PHOTOS:
        path = os.path.join(folder, name)
        img = cv2.imread(path, cv2.IMREAD_COLOR_RGB) if os.path.isfile(path) else None
        if img is not None:
            photos.append(img.astype(np.float32) / 255.0)
    if not photos:
        raise InputError(folder, f"none of the sample photographs {', '.join(PHOTOS)} is there")
    return photos


def photo_texture(rng: np.random.Generator, photos: list[np.ndarray], size: int) -> np.ndarray:
    """A random square crop of a random photograph (a quarter to all of its short side),
    turned and flipped at random, mirrored into a [size,size] tile so that it wraps
    without a seam, its colours and contrast varied so that grey photographs and
    repeated crops do not look alike."""
    img = photos[int(rng.integers(len(photos)))]
    h, w = img.shape[:2]
    side = int(rng.uniform(0.25, 1.0) * min(h, w))
    y, x = int(rng.integers(0, h - side + 1)), int(rng.integers(0, w - side + 1))
    half = size // 2
    crop = cv2.resize(img[y : y + side, x : x + side], (half, half), interpolation=cv2.INTER_AREA)
    crop = np.rot90(crop, int(rng.integers(4)))
    if rng.random() < 0.5:
        crop = crop[:, ::-1]
    top = np.concatenate([crop, crop[:, ::-1]], axis=1)
    tile = np.concatenate([top, top[::-1]], axis=0)
    # colour: mostly the photograph's own, sometimes its grey under a tint
    if rng.random() < 0.3:
        tile = tile.mean(axis=2, keepdims=True) * rng.uniform(0.6, 1.0, 3)
    tile = tile * rng.uniform(0.85, 1.15, 3)
    mean = tile.mean(axis=(0, 1), keepdims=True)
    tile = mean + (tile - mean) * rng.uniform(0.4, 1.2)
    return np.clip(tile, 0.0, 1.0).astype(np.float32)
