"""Procedural, tileable colour textures and their mip pyramids.

Every texture is a float32 [T,T,3] image in [0,1] that wraps around in both
directions (so surfaces can repeat it without seams): noise is made in the
Fourier domain (periodic by construction), stripes and checkers use periods
that divide T. ``random_texture(rng)`` draws one of the kinds below, sometimes
blended with another through a noise mask, so that a scene holds fine and
coarse, high- and low-contrast, regular and irregular surfaces.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

TEXTURE_SIZE = 256
REMAP_ROW = 4096
KINDS = ("noise", "stripes", "checker", "marble", "spots", "cells")


def _frequencies(size: int) -> tuple[np.ndarray, np.ndarray]:
    """The (fx, fy) grid of a [size, size] real FFT (rfft2 layout), in cycles per tile."""
    return np.fft.rfftfreq(size)[None, :] * size, np.fft.fftfreq(size)[:, None] * size


def _noise_with_spectrum(rng: np.random.Generator, amp: np.ndarray, size: int) -> np.ndarray:
    """Random phases under the amplitude spectrum ``amp`` (rfft2 layout): periodic
    noise [size, size], normalised to zero mean, unit std."""
    spec = amp * (rng.standard_normal(amp.shape) + 1j * rng.standard_normal(amp.shape))
    n = np.fft.irfft2(spec, s=(size, size))
    n -= n.mean()
    return (n / (n.std() + 1e-12)).astype(np.float32)


def fourier_noise(rng: np.random.Generator, size: int, beta: float, low_cut: float = 1.0) -> np.ndarray:
    """Periodic 1/f^beta noise [size,size], normalised to zero mean, unit std."""
    fx, fy = _frequencies(size)
    f = np.sqrt(fx * fx + fy * fy)
    amp = np.where(f >= low_cut, np.maximum(f, 1e-9) ** (-beta / 2.0), 0.0)
    return _noise_with_spectrum(rng, amp, size)


def _palette(rng: np.random.Generator, k: int) -> np.ndarray:
    """k colours: a random hue family with spread, saturations and values."""
    base = rng.uniform(0, 180)
    hues = (base + rng.normal(0, rng.uniform(5, 60), k)) % 180
    sats = rng.uniform(0.1, 0.9, k) * 255
    vals = rng.uniform(0.15, 0.95, k) * 255
    hsv = np.stack([hues, sats, vals], axis=1).astype(np.uint8)[None]
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0].astype(np.float32) / 255.0


def _colourise(field: np.ndarray, palette: np.ndarray) -> np.ndarray:
    """Map a scalar field in [0,1] through a piecewise-linear colour ramp."""
    k = len(palette)
    x = np.clip(field, 0.0, 1.0) * (k - 1)
    i = np.minimum(x.astype(np.int64), k - 2)
    w = (x - i)[..., None]
    return palette[i] * (1 - w) + palette[i + 1] * w


def _to_unit(a: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(a, (1, 99))
    return np.clip((a - lo) / max(hi - lo, 1e-6), 0.0, 1.0)


def _grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    return x, y


def _noise_field(rng, size):
    return _to_unit(fourier_noise(rng, size, rng.uniform(1.6, 3.2)))


def _wavy_bands(rng, size: int, k_max: int, k_default: int, warp: tuple[float, float]) -> np.ndarray:
    """sin of a tileable plane wave (integer frequencies up to ``k_max`` per tile,
    never both 0) bent by low-frequency noise: stripes, wood, folds."""
    x, y = _grid(size)
    kx, ky = rng.integers(-k_max, k_max + 1, 2)
    if kx == 0 and ky == 0:
        kx = k_default
    phase = 2 * np.pi * (kx * x + ky * y) / size
    return np.sin(phase + fourier_noise(rng, size, 3.0) * rng.uniform(*warp))


def _stripes_field(rng, size):
    s = 0.5 + 0.5 * _wavy_bands(rng, size, 6, 3, (0.0, 2.5))  # wood-like wobble
    sharp = rng.uniform(1.0, 8.0)
    return 1.0 / (1.0 + np.exp(-sharp * (s - 0.5) * 2))


def _checker_field(rng, size):
    x, y = _grid(size)
    n = int(rng.choice([2, 4, 8, 16]))
    cell = size // n
    c = ((x // cell + y // cell) % 2).astype(np.float32)
    return np.clip(c * 0.8 + 0.1 + 0.15 * fourier_noise(rng, size, 2.5), 0, 1)


def _marble_field(rng, size):
    x, _ = _grid(size)
    k = int(rng.integers(1, 5))
    turb = np.abs(fourier_noise(rng, size, 2.2)) * rng.uniform(2.0, 6.0)
    return 0.5 + 0.5 * np.sin(2 * np.pi * k * x / size + turb)


def _spots_field(rng, size):
    n = fourier_noise(rng, size, rng.uniform(2.5, 4.0), low_cut=rng.uniform(3, 10))
    return 1.0 / (1.0 + np.exp(-6.0 * (n - rng.uniform(0.3, 1.0))))


def _cells_field(rng, size):
    """Distance to the nearest of a few random sites on the torus (Worley noise)."""
    x, y = _grid(size)
    sites = rng.uniform(0, size, (int(rng.integers(8, 40)), 2)).astype(np.float32)
    best = np.full((size, size), np.inf, np.float32)
    for sx, sy in sites:
        dx = np.abs(x - sx)
        dy = np.abs(y - sy)
        dx = np.minimum(dx, size - dx)
        dy = np.minimum(dy, size - dy)
        best = np.minimum(best, dx * dx + dy * dy)
    return _to_unit(np.sqrt(best))


_FIELDS = {
    "noise": _noise_field,
    "stripes": _stripes_field,
    "checker": _checker_field,
    "marble": _marble_field,
    "spots": _spots_field,
    "cells": _cells_field,
}


def make_texture(rng: np.random.Generator, kind: str, size: int = TEXTURE_SIZE, contrast: float = 1.0) -> np.ndarray:
    """One [size,size,3] texture of ``kind`` with fine grain added on top."""
    field = _FIELDS[kind](rng, size)
    tex = _colourise(field, _palette(rng, int(rng.integers(2, 5))))
    # Fine grain everywhere: real surfaces are rarely perfectly flat-coloured.
    grain = fourier_noise(rng, size, 1.2)[..., None] * rng.uniform(0.01, 0.06)
    mean = tex.mean(axis=(0, 1), keepdims=True)
    tex = mean + (tex - mean) * contrast + grain
    return np.clip(tex, 0.0, 1.0).astype(np.float32)


def random_texture(
    rng: np.random.Generator, kinds: tuple[str, ...] = KINDS, size: int = TEXTURE_SIZE, low_texture_prob: float = 0.08
) -> np.ndarray:
    """A texture of a random kind; a third of them blend two kinds through a noise mask."""
    contrast = rng.uniform(0.1, 0.3) if rng.random() < low_texture_prob else rng.uniform(0.6, 1.0)
    tex = make_texture(rng, str(rng.choice(kinds)), size, contrast)
    if rng.random() < 0.33:
        other = make_texture(rng, str(rng.choice(kinds)), size, contrast)
        mask = _spots_field(rng, size)[..., None]
        tex = tex * (1 - mask) + other * mask
    return tex.astype(np.float32)


@dataclass
class Texture:
    """A tileable texture and ``scale`` texels per world unit, with its mip levels."""

    image: np.ndarray
    scale: float

    def __post_init__(self) -> None:
        levels: list[np.ndarray] = [np.ascontiguousarray(self.image, dtype=np.float32)]
        while levels[-1].shape[0] > 4:
            levels.append(cv2.resize(levels[-1], None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA))
        self.levels = levels

    def sample(self, u: np.ndarray, v: np.ndarray, footprint: float) -> np.ndarray:
        """Bilinear, wrapped RGB at world-unit coordinates (u, v) -> [M,3].

        ``footprint`` is the size of one sample in texels of level 0; the mip
        level whose texels are about that size is used, so distant surfaces
        do not alias.
        """
        level = int(np.clip(np.floor(np.log2(max(footprint, 1e-6))), 0, len(self.levels) - 1))
        img = self.levels[level]
        s = self.scale / (2**level)
        size = img.shape[0]
        # Wrap explicitly (float32 remap coordinates lose precision far from 0).
        mu = np.mod(np.asarray(u, np.float64).ravel() * s, size).astype(np.float32)
        mv = np.mod(np.asarray(v, np.float64).ravel() * s, size).astype(np.float32)
        m = mu.size
        # cv2.remap maps must be under 32767 on a side: lay the samples out in rows.
        rows = -(-m // REMAP_ROW)
        pad = rows * REMAP_ROW - m
        mu = np.pad(mu, (0, pad)).reshape(rows, REMAP_ROW)
        mv = np.pad(mv, (0, pad)).reshape(rows, REMAP_ROW)
        out = cv2.remap(img, mu, mv, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        return out.reshape(-1, 3)[:m]


MATERIALS = ("plaster", "paint", "plastic")


def plain_texture(rng: np.random.Generator, material: str, size: int = TEXTURE_SIZE) -> tuple[np.ndarray, float, float]:
    """A weakly textured surface: (texture, specular, shininess).

    ``plaster`` is near-white with a faint grain and soft blotches, ``paint``
    one colour of any value with a fainter grain, ``plastic`` a saturated
    colour with a little gloss. Their texture contrast is a few percent, so
    matching has to rely on shading, edges and the grain, as on real
    plaster casts and painted walls.
    """
    if material == "plaster":
        base = np.array([1.0, rng.uniform(0.96, 1.0), rng.uniform(0.9, 1.0)]) * rng.uniform(0.72, 0.95)
        amp, spec, shin = rng.uniform(0.01, 0.05), rng.uniform(0.0, 0.03), rng.uniform(5.0, 15.0)
    elif material == "paint":
        hsv = np.array([[[rng.uniform(0, 180), rng.uniform(0.0, 0.6) * 255, rng.uniform(0.3, 0.92) * 255]]], np.uint8)
        base = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].astype(np.float64) / 255.0
        amp, spec, shin = rng.uniform(0.005, 0.03), rng.uniform(0.0, 0.06), rng.uniform(5.0, 20.0)
    elif material == "plastic":
        hsv = np.array([[[rng.uniform(0, 180), rng.uniform(0.5, 0.95) * 255, rng.uniform(0.35, 0.9) * 255]]], np.uint8)
        base = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].astype(np.float64) / 255.0
        amp, spec, shin = rng.uniform(0.005, 0.02), rng.uniform(0.05, 0.25), rng.uniform(15.0, 60.0)
    else:
        raise ValueError(f"unknown material {material!r} (choose from {', '.join(MATERIALS)})")
    grain = fourier_noise(rng, size, rng.uniform(0.8, 1.6))
    blotch = fourier_noise(rng, size, rng.uniform(2.5, 3.5))
    shade = 1.0 + amp * grain + 0.5 * amp * blotch
    tex = base[None, None, :] * shade[..., None]
    return np.clip(tex, 0.0, 1.0).astype(np.float32), float(spec), float(shin)


def dark_texture(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """A dark, low-contrast background (black cloth, a shaded studio)."""
    tex = random_texture(rng, size=size)
    mean = tex.mean(axis=(0, 1), keepdims=True)
    tex = mean + (tex - mean) * rng.uniform(0.05, 0.4)
    return np.clip(tex * rng.uniform(0.02, 0.2), 0.0, 1.0).astype(np.float32)


def void_texture(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """A near-black background (a black cloth in shadow): :func:`dark_texture` dimmed
    by another 2-50x, so that only noise and a faint structure remain."""
    return (dark_texture(rng, size) * rng.uniform(0.02, 0.5)).astype(np.float32)


def cloth_texture(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """A dark backdrop cloth lit near the subject: a near-neutral grey of 3-16% with
    a fine weave and soft folds (broad, wavy bands of shading), from nearly black
    to the grey of a black velvet under a lamp."""
    tint = 1.0 + rng.normal(0.0, 0.04, 3)
    base = rng.uniform(0.03, 0.16)
    return _shaded_cloth(rng, size, tint, base, 0.0, (0.06, 0.25))


def _shaded_cloth(rng: np.random.Generator, size: int, tint: np.ndarray, base: float, pile: np.ndarray | float, weave_amp: tuple[float, float]) -> np.ndarray:
    """The cloths' common part: ``base`` grey times a shading of ``pile`` (0 or a
    field), a weave of amplitude ``weave_amp``, folds and blotches, tinted."""
    weave = fourier_noise(rng, size, rng.uniform(0.2, 0.9)) * rng.uniform(*weave_amp)
    folds = _wavy_bands(rng, size, 3, 2, (0.5, 2.5)) * rng.uniform(0.15, 0.5)
    blotch = fourier_noise(rng, size, rng.uniform(2.5, 3.5)) * rng.uniform(0.05, 0.2)
    shade = np.clip(1.0 + pile + weave + folds + blotch, 0.05, None)
    return np.clip(base * shade[..., None] * tint, 0.0, 1.0).astype(np.float32)


def _fibre_noise(rng: np.random.Generator, size: int, stretch: float) -> np.ndarray:
    """Periodic noise stretched ``stretch`` times along a random direction (the
    streaks of a cloth's pile), zero mean, unit std."""
    fx, fy = _frequencies(size)
    th = rng.uniform(0, np.pi)
    u = fx * np.cos(th) + fy * np.sin(th)
    v = -fx * np.sin(th) + fy * np.cos(th)
    f = np.sqrt((u * stretch) ** 2 + (v / stretch) ** 2)
    amp = np.where(np.hypot(fx, fy) >= 1, np.maximum(f, 1e-9) ** (-rng.uniform(0.6, 1.4) / 2), 0.0)
    return _noise_with_spectrum(rng, amp, size)


def streaked_cloth_texture(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """:func:`cloth_texture` with the streaks of a cloth's pile along one direction,
    over a wider range of greys (3-22%, log-uniform: as often near black, sometimes
    brighter) and a fainter weave: the look of the cloth real object captures stand on
    where a lamp catches it."""
    tint = 1.0 + rng.normal(0.0, 0.04, 3)
    base = float(np.exp(rng.uniform(np.log(0.03), np.log(0.22))))
    fibres = _fibre_noise(rng, size, rng.uniform(3.0, 10.0)) * rng.uniform(0.1, 0.4)
    return _shaded_cloth(rng, size, tint, base, fibres, (0.03, 0.15))
