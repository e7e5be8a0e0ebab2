"""Ray casting: exact depth maps and shaded, noisy photographs of a scene.

Pixel convention (the one ``runtime.camera.Camera.scaled`` and the network
use): pixel (x, y) is the image-plane point (x, y), no half-pixel shift. The
depth map holds, at every integer pixel, the camera-z of the first surface
along that pixel's ray. Colour is the mean of ``ss`` x ``ss`` sub-samples
centred on the pixel (anti-aliasing); texture lookups use mip levels matched
to the sample footprint.

Appearance per view (:class:`ViewLook`): light strength, colour and
direction jitter, ambient level, exposure, white balance, gamma, vignetting,
defocus blur and read/shot noise -- the photometric heterogeneity between
views that view aggregation is meant to cope with. Cast shadows come from the
scene's fixed key light (they do not move between views, as in a real scene).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pvamvs.core.camera import Camera
from pvamvs.synthetic.composition import BACKGROUND, SceneContent
from pvamvs.synthetic.primitives import Ground

SHADOW_EPS = 1e-4


@dataclass
class ViewLook:
    light_gain: float = 1.0
    light_tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    light_jitter: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ambient: float = 0.35
    exposure: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gamma: float = 1.0
    vignetting: float = 0.0
    blur_sigma: float = 0.0
    read_noise: float = 0.0
    shot_noise: float = 0.0
    jpeg_quality: int = 0  # 0: no compression


# How views are photographed: "default" (the bundled model's training data) or
# "real" (stronger camera effects of hand-held captures, JPEG files).
CAMERAS = ("default", "real")


def random_look(rng: np.random.Generator, heterogeneity: float = 1.0, noise: bool = True, camera: str = "default") -> ViewLook:
    """A view's appearance; ``heterogeneity`` 0 gives every view the same look.

    ``camera="real"`` draws the default look, then (from further draws, so
    the default looks stay as they were) stronger vignetting, defocus more
    often, wider exposure and white-balance differences between views, a
    dimmer ambient (a studio with one key light), more sensor noise and JPEG
    compression at quality 55-95.
    """
    if camera not in CAMERAS:
        raise ValueError(f"unknown camera {camera!r} (choose from {', '.join(CAMERAS)})")
    look = _default_look(rng, heterogeneity, noise)
    if camera == "real":
        h = float(heterogeneity)
        look.vignetting = float(h * rng.uniform(0.0, 0.55))
        look.blur_sigma = float(h * rng.uniform(0.2, 1.3)) if rng.random() < 0.6 else 0.0
        look.exposure = float(1.0 + h * rng.uniform(-0.4, 0.35))
        wb = 1.0 + h * rng.uniform(-0.12, 0.12, 3)
        look.white_balance = (float(wb[0]), float(wb[1]), float(wb[2]))
        look.ambient = float(rng.uniform(0.12, 0.35))
        look.light_gain = float(rng.uniform(1.0, 1.6))
        if noise:
            look.read_noise = float(rng.uniform(0.004, 0.02))
            look.shot_noise = float(rng.uniform(0.01, 0.035))
        look.jpeg_quality = int(rng.integers(55, 96)) if rng.random() < 0.85 else 0
    return look


def _default_look(rng: np.random.Generator, heterogeneity: float, noise: bool) -> ViewLook:
    h = float(heterogeneity)

    def around(centre, spread, k=None):
        return centre + h * rng.uniform(-spread, spread, k)

    def rgb(values) -> tuple[float, float, float]:
        r, g, b = (float(v) for v in values)
        return r, g, b

    return ViewLook(
        light_gain=float(around(0.85, 0.25)),
        light_tint=rgb(around(1.0, 0.06, 3)),
        light_jitter=rgb(h * rng.normal(0, 0.15, 3)),
        ambient=float(around(0.35, 0.1)),
        exposure=float(around(1.0, 0.25)),
        white_balance=rgb(around(1.0, 0.06, 3)),
        gamma=float(around(1.0, 0.12)),
        vignetting=float(h * rng.uniform(0.0, 0.3)),
        blur_sigma=float(h * rng.uniform(0.0, 0.7)) if rng.random() < 0.4 else 0.0,
        read_noise=float(rng.uniform(0.002, 0.01)) if noise else 0.0,
        shot_noise=float(rng.uniform(0.004, 0.02)) if noise else 0.0,
    )


def camera_rays(cam: Camera, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """World directions [M,3] whose camera-z component is 1, so that t = depth."""
    m = cam.R.T @ np.linalg.inv(cam.K)  # pixel [x, y, 1] -> world direction
    x, y = xs.reshape(-1, 1), ys.reshape(-1, 1)
    return x * m[:, 0] + y * m[:, 1] + m[:, 2]


def trace(scene: SceneContent, origin: np.ndarray, dirs: np.ndarray, first: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(t [M], primitive index [M], -1 where nothing is hit) for primitives[first:]."""
    best = np.full(dirs.shape[0], np.inf)
    idx = np.full(dirs.shape[0], -1, np.int64)
    dd = np.einsum("ij,ij->i", dirs, dirs)
    for i, prim in enumerate(scene.primitives[first:], start=first):
        t = prim.intersect(origin, dirs, dd)
        closer = t < best
        best = np.where(closer, t, best)
        idx = np.where(closer, i, idx)
    return best, idx


def depth_map(scene: SceneContent, cam: Camera, size: tuple[int, int]) -> np.ndarray:
    """float32 [h,w] exact depth at integer pixels (0 where no surface)."""
    w, h = size
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    t, idx = trace(scene, cam.center, camera_rays(cam, xs, ys))
    return _depth_of(scene, t, idx).reshape(h, w)


def _depth_of(scene: SceneContent, t: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """float32 depth per ray: 0 where nothing is hit, or only a void's ground or room."""
    surface = np.isfinite(t)
    if scene.void:
        surface &= idx >= BACKGROUND
    return np.where(surface, t, 0.0).astype(np.float32)


def _triplanar(scene: SceneContent, prim, p_local: np.ndarray, n_local: np.ndarray, footprint_world: float) -> np.ndarray:
    tex = scene.textures[prim.texture]
    fp = footprint_world * tex.scale
    if isinstance(prim, Ground):
        return tex.sample(p_local[:, 0], p_local[:, 1], fp)
    w = np.abs(n_local) ** 4
    w /= w.sum(axis=1, keepdims=True)
    out = np.zeros((p_local.shape[0], 3), np.float32)
    # Offsets per plane so that the three projections do not repeat each other.
    for axis, (a, b), off in ((0, (1, 2), 0.37), (1, (0, 2), 0.71), (2, (0, 1), 0.13)):
        sel = w[:, axis] > 1e-3
        if sel.any():
            col = tex.sample(p_local[sel, a] + off * 256 / tex.scale, p_local[sel, b], fp)
            out[sel] += col * w[sel, axis : axis + 1].astype(np.float32)
    return out


def _lit(scene: SceneContent, points: np.ndarray, normals: np.ndarray, light: np.ndarray) -> np.ndarray:
    """1 where the key light reaches the point, 0 in an object's cast shadow."""
    if len(scene.primitives) <= 2 or points.shape[0] == 0:
        return np.ones(points.shape[0], np.float32)
    origins = points + SHADOW_EPS * normals * max(1.0, float(np.abs(points).max()))
    dirs = np.broadcast_to(light, points.shape)
    blocked = np.zeros(points.shape[0], bool)
    for prim in scene.primitives[2:]:
        blocked |= np.isfinite(prim.intersect(origins, dirs))
    return (~blocked).astype(np.float32)


def pixel_shadows(scene: SceneContent, cam: Camera, dirs: np.ndarray, t: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """float32 [M] key-light visibility at the surfaces hit by the pixel-centre rays.

    Computed once per pixel and shared by its sub-samples: shadow edges are
    then as sharp as the pixel grid, which costs nothing visible and saves
    most of the shadow rays.
    """
    lit = np.ones(dirs.shape[0], np.float32)
    hit = np.isfinite(t)
    if not hit.any():
        return lit
    points = cam.center + dirs[hit] * t[hit, None]
    normals = np.zeros_like(points)
    for i, prim in enumerate(scene.primitives):
        sel = idx[hit] == i
        if sel.any():
            normals[sel] = prim.normal_world((points[sel] - prim.center) @ prim.rotation)
    lit[hit] = _lit(scene, points, normals, scene.light_dir)
    return lit


def shade(
    scene: SceneContent,
    cam: Camera,
    dirs: np.ndarray,
    looks: list[ViewLook],
    sample_spacing: float,
    lit_per_ray: np.ndarray | None = None,
) -> list[np.ndarray]:
    """Linear radiance [M,3] per look for rays ``dirs`` from the camera centre.

    ``lit_per_ray`` is the key light's visibility per ray (see
    :func:`pixel_shadows`); None traces shadow rays for these rays.
    """
    origin = cam.center
    t, idx = trace(scene, origin, dirs)
    m = dirs.shape[0]
    albedo = np.zeros((m, 3), np.float32)
    normal = np.zeros((m, 3))
    spec_k = np.zeros(m)
    shin = np.ones(m)
    hit = np.isfinite(t)
    points = origin + dirs * np.where(hit, t, 0.0)[:, None]
    focal = cam.K[0, 0]
    for i, prim in enumerate(scene.primitives):
        sel = np.nonzero(idx == i)[0]
        if sel.size == 0:
            continue
        p_local = (points[sel] - prim.center) @ prim.rotation
        n_local = prim.normal_local(p_local)
        # World size of one sub-sample at this primitive's typical distance.
        footprint = float(np.median(t[sel])) * sample_spacing / focal
        albedo[sel] = _triplanar(scene, prim, p_local, n_local, footprint)
        normal[sel] = n_local @ prim.rotation.T
        spec_k[sel] = prim.specular
        shin[sel] = prim.shininess
    view = -dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    if lit_per_ray is None:
        lit_all = np.ones(m, np.float32)
        lit_all[hit] = _lit(scene, points[hit], normal[hit], scene.light_dir)
    else:
        lit_all = lit_per_ray
    out = []
    for look in looks:
        l = scene.light_dir + np.asarray(look.light_jitter)
        l = l / np.linalg.norm(l)
        ndl = np.clip(normal @ l, 0.0, None)
        half = view + l
        half /= np.linalg.norm(half, axis=1, keepdims=True) + 1e-12
        ndh = np.clip(np.einsum("ij,ij->i", normal, half), 0.0, None)
        sh = lit_all
        tint = np.asarray(look.light_tint, np.float32)
        diffuse = (look.ambient + look.light_gain * ndl * sh)[:, None] * tint
        spec = (look.light_gain * spec_k * ndh**shin * sh)[:, None] * tint
        rad = albedo * diffuse + spec.astype(np.float32)
        rad[~hit] = 0.0
        out.append(rad.astype(np.float32))
    return out


def develop(radiance: np.ndarray, look: ViewLook, rng: np.random.Generator) -> np.ndarray:
    """Camera response: exposure, white balance, vignetting, gamma, blur, noise -> uint8 [h,w,3]."""
    h, w = radiance.shape[:2]
    img: np.ndarray = radiance * look.exposure * np.asarray(look.white_balance, np.float32)
    if look.vignetting > 0:
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((xs - w / 2) ** 2 + (ys - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
        img = img * (1.0 - look.vignetting * r2)[..., None]
    img = np.clip(img, 0.0, None) ** (1.0 / look.gamma)
    if look.blur_sigma > 0.05:
        img = cv2.GaussianBlur(img, (0, 0), look.blur_sigma)
    if look.read_noise > 0 or look.shot_noise > 0:
        sigma = np.sqrt(look.read_noise**2 + look.shot_noise**2 * np.clip(img, 0, 1))
        img = img + sigma * rng.standard_normal(img.shape).astype(np.float32)
    out = (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if look.jpeg_quality > 0:  # blocking and ringing of a camera's JPEG files
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(look.jpeg_quality)])
        decoded = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if ok else None
        if decoded is not None:
            out = decoded.reshape(out.shape)
    return out


def render_view(
    scene: SceneContent, cam: Camera, size: tuple[int, int], looks: list[ViewLook], rng: np.random.Generator, ss: int = 2
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Exact depth float32 [h,w] (0 = no surface) and one uint8 RGB image [h,w,3]
    per look, ``ss`` x ``ss`` super-sampled."""
    w, h = size
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    acc = [np.zeros((h * w, 3), np.float32) for _ in looks]
    centre_dirs = camera_rays(cam, xs, ys)
    t, idx = trace(scene, cam.center, centre_dirs)
    lit = pixel_shadows(scene, cam, centre_dirs, t, idx)
    depth = _depth_of(scene, t, idx).reshape(h, w)
    for oy in offs:
        for ox in offs:
            rads = shade(scene, cam, camera_rays(cam, xs + ox, ys + oy), looks, 1.0 / ss, lit)
            for a, r in zip(acc, rads):
                a += r
    return depth, [develop((a / (ss * ss)).reshape(h, w, 3), look, rng) for a, look in zip(acc, looks)]
