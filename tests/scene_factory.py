"""Small real scenes on disk for CLI tests: textured images, MVSNet cams, pair.txt."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pvamvs.core.camera import Camera
from pvamvs.core.mvsnet_files import format_cam


def write_scene(root: Path, n_views: int = 4, size=(96, 64), seed: int = 0, depth=(1.0, 0.05, 16)) -> Path:
    """A camera arc looking at a textured plane 1.5 units away."""
    rng = np.random.default_rng(seed)
    w, h = size
    (root / "images").mkdir(parents=True)
    (root / "cams").mkdir()
    K = np.array([[0.9 * w, 0, w / 2], [0, 0.9 * w, h / 2], [0, 0, 1.0]])
    texture = cv2.resize(rng.random((h // 4, w // 4, 3)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    for i in range(n_views):
        shift = (i - n_views / 2) * 2
        img = np.roll(texture, int(shift), axis=1)
        cv2.imwrite(str(root / "images" / f"{i:08d}.png"), (img.clip(0, 1) * 255).astype(np.uint8))
        E = np.eye(4)
        E[0, 3] = -0.05 * i
        cam = Camera(K, E, *depth[:2], depth[2])
        text = format_cam(cam).rstrip("\n") + f"\n{depth[0]} {depth[1]} {depth[2]}\n"
        (root / "cams" / f"{i:08d}_cam.txt").write_text(text)
    lines = [str(n_views)]
    for i in range(n_views):
        others = [j for j in range(n_views) if j != i]
        lines += [str(i), f"{len(others)} " + " ".join(f"{j} {1.0 / (1 + abs(i - j)):.3f}" for j in others)]
    (root / "pair.txt").write_text("\n".join(lines) + "\n")
    return root
