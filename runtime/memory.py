"""Peak memory of a run, estimated before it starts, and the memory the machine has.

A reference view's network call holds the cost volume of D planes of 32-channel
features at a quarter of the image resolution and the per-view feature network's
activations, so its working set grows with H x W x D and H x W x N:

    network_bytes(W, H, N, D) = NETWORK_FIXED + W*H*(PER_PIXEL_PLANE*D + PER_PIXEL_VIEW*N)

fitted on ``bench/bench_memory.py`` (peak RSS of a process running one view, less
its RSS once the model is loaded; VA-MVSNet, N=5 and 7, D=192, 64x64 to 1600x1184:
within 10% of each; ``docs/performance.md``). Other architectures and D use the
same coefficients (not calibrated separately). A whole run adds what
it keeps across views: every view's decoded image and pyramid levels
(float32 RGB), the feature cache of a format-2 model, the depth and confidence maps.
Decoding one image at full size is a transient that peaks before its network call.

:func:`available_bytes` is what the process may still take: ``PVA_MEMORY_LIMIT``
(a total for the process, e.g. ``8G``, less what it holds now), else the smaller
of ``/proc/meminfo``'s MemAvailable and the cgroup's limit less its usage.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

MEMORY_LIMIT_ENV = "PVA_MEMORY_LIMIT"

# Fitted to peak RSS less the loaded model's RSS, one view each (least squares on
# relative error: 4.5 MiB, 8.6 and 78 B; rounded up a little, since an estimate
# that errs should err high), on the 11 measurements in docs/performance.md.
NETWORK_FIXED = 9 << 19  # 4.5 MiB
PER_PIXEL_PLANE = 8.8  # bytes per image pixel per depth plane (one 32-channel volume at H/4 x W/4 is 8)
PER_PIXEL_VIEW = 80.0  # bytes per image pixel per view
FEATURE_BYTES_PER_PIXEL = 32 * 4 / 16  # one cached feature map: 32 float32 channels at H/4 x W/4
IMAGE_BYTES_PER_PIXEL = 3 * 4  # float32 RGB
DECODE_BYTES_PER_PIXEL = 3 + 3 + 4 * 3 * 2  # decoded uint8, its RGB conversion, float32 and its scaled copy
MAP_BYTES_PER_PIXEL = 2 * 4 / 16  # depth + confidence at H/4 x W/4
ARCH_FACTOR = {"vamvsnet": 1.0, "vamvsnet-voxel": 1.0, "vamvsnet-pixel": 1.0, "mvsnet": 1.0}


def network_bytes(width: int, height: int, views: int, depth: int, arch: str = "vamvsnet") -> int:
    """What one reference view's network call adds to a process that holds
    nothing else: its N input images, onnxruntime's working set and the N
    feature maps a format-2 model caches afterwards."""
    px = width * height
    return int(ARCH_FACTOR.get(arch, 1.0) * (NETWORK_FIXED + px * (PER_PIXEL_PLANE * depth + PER_PIXEL_VIEW * views)))


@dataclass(frozen=True)
class RunShape:
    """What a run's memory depends on: the largest reference view's network size
    (level 0), the largest image file's size, the scene's views and the model."""

    width: int  # level-0 network size of the largest reference
    height: int
    views: int  # N
    depth: int  # D at level 0
    levels: int = 1
    scene_views: int = 0  # images kept across references (0: just N)
    source_pixels: int = 0  # the largest image as decoded (before --max-size)
    base_pixels: int = 0  # the largest image after --max-size (0: width x height)
    format: int = 2
    feature_cache: int = 32
    arch: str = "vamvsnet"


def level_pixels(width: int, height: int, levels: int) -> int:
    """Pixels of levels 0..levels-1 (each level halves both sides)."""
    return int(sum(width * height / 4**k for k in range(levels)))


def run_bytes(shape: RunShape) -> int:
    """Memory a run adds to the process at its peak: the network call of the
    largest view (or the decoding of the largest image, whichever is more) plus
    what the run keeps across views beyond that call's N images and N feature maps."""
    s = shape
    px0 = s.width * s.height
    network = network_bytes(s.width, s.height, s.views, s.depth, s.arch)
    decode = s.source_pixels * DECODE_BYTES_PER_PIXEL
    kept = max(s.scene_views, s.views)
    pyramid = level_pixels(s.width, s.height, s.levels)
    base_px = s.base_pixels or px0
    # the other kept views' base images and levels; the call's views' base images and higher levels
    images = IMAGE_BYTES_PER_PIXEL * ((kept - s.views) * (base_px + pyramid) + s.views * (base_px - px0 + pyramid - px0))
    features = 0.0
    if s.format >= 2 and s.feature_cache > 0:
        features = max(0, min(s.feature_cache, kept * s.levels) - s.views) * FEATURE_BYTES_PER_PIXEL * px0
    maps = kept * MAP_BYTES_PER_PIXEL * pyramid
    return int(max(network, decode) + max(0, images) + features + maps)


def parse_bytes(text: str) -> int:
    """``8G``, ``1500M``, ``512k`` or a plain number of bytes (binary units); ValueError otherwise."""
    t = text.strip().upper().removesuffix("B").removesuffix("I")
    scale = 1
    for suffix, power in (("K", 10), ("M", 20), ("G", 30), ("T", 40)):
        if t.endswith(suffix):
            t, scale = t[:-1], 1 << power
            break
    value = float(t)
    if not value > 0 or value != value or value == float("inf"):
        raise ValueError(text)
    return int(value * scale)


def current_rss_bytes() -> int:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def _read_int(path: str) -> int | None:
    try:
        with open(path) as f:
            text = f.read().strip()
    except OSError:
        return None
    if text == "max":
        return None
    try:
        value = int(text)
    except ValueError:
        return None
    return None if value >= 1 << 60 else value


def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _cgroup_free(root: str = "/sys/fs/cgroup") -> int | None:
    """The cgroup's limit less its usage (reclaimable file pages counted free)."""
    try:
        with open("/proc/self/cgroup") as f:
            lines = f.read().splitlines()
    except OSError:
        return None
    for line in lines:
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        _, controllers, rel = parts
        rel = rel.lstrip("/")
        if controllers == "":  # v2
            for folder in (os.path.join(root, rel), root):
                limit = _read_int(os.path.join(folder, "memory.max"))
                if limit is not None:
                    used = _read_int(os.path.join(folder, "memory.current")) or 0
                    return max(0, limit - used + _stat(os.path.join(folder, "memory.stat"), "inactive_file"))
        elif "memory" in controllers.split(","):  # v1
            for folder in (os.path.join(root, "memory", rel), os.path.join(root, "memory")):
                limit = _read_int(os.path.join(folder, "memory.limit_in_bytes"))
                if limit is not None:
                    used = _read_int(os.path.join(folder, "memory.usage_in_bytes")) or 0
                    return max(0, limit - used + _stat(os.path.join(folder, "memory.stat"), "total_inactive_file"))
    return None


def _stat(path: str, key: str) -> int:
    try:
        with open(path) as f:
            for line in f:
                name, _, value = line.partition(" ")
                if name == key:
                    return int(value)
    except (OSError, ValueError):
        pass
    return 0


def available_bytes() -> tuple[int | None, str]:
    """(bytes this process may still take, where that came from); None: unknown.

    ``PVA_MEMORY_LIMIT`` (``off`` turns the check off) is a total for the
    process: what it holds now is taken off."""
    env = os.environ.get(MEMORY_LIMIT_ENV, "").strip()
    if env:
        if env.lower() in ("off", "none", "0"):
            return None, f"{MEMORY_LIMIT_ENV}=off"
        return max(0, parse_bytes(env) - current_rss_bytes()), MEMORY_LIMIT_ENV
    found = [(v, name) for v, name in ((_meminfo_available(), "MemAvailable"), (_cgroup_free(), "the cgroup's limit")) if v is not None]
    if not found:
        return None, "unknown"
    return min(found)


def gib(n: float) -> str:
    """``n`` bytes for a person: MiB below 1 GiB, else GiB."""
    return f"{n / 2**20:.0f} MiB" if n < 2**30 else f"{n / 2**30:.1f} GiB"
