"""Photographic textures: the listed photographs, tiles that wrap, the ``photo`` mix."""
from __future__ import annotations

import os
import re
import subprocess
import sys

import numpy as np
import pytest

from pvamvs.core.errors import InputError
from pvamvs.synthetic.composition import MIXES, compose_scene
from pvamvs.synthetic.photo_textures import PHOTOS, load_photos, photo_folder, photo_texture
from pvamvs.synthetic.rigs import make_rig


@pytest.fixture(scope="module")
def photos():
    return load_photos()


def test_only_freely_licensed_photographs_and_no_benchmark_images(photos):
    assert not any("motorcycle" in name for name in PHOTOS)  # Middlebury stereo 2014: evaluation data
    assert all(("CC0" in lic) or ("public domain" in lic) or ("no known copyright" in lic) for lic in PHOTOS.values())
    assert len(photos) == len(PHOTOS), f"missing from {photo_folder()}"
    for img in photos:
        assert img.dtype == np.float32 and img.ndim == 3 and img.shape[2] == 3
        assert 0.0 <= img.min() and img.max() <= 1.0 and img.std() > 0.05


def test_tile_wraps_without_a_seam_and_depends_on_the_seed(photos):
    a = photo_texture(np.random.default_rng(3), photos, 64)
    b = photo_texture(np.random.default_rng(3), photos, 64)
    c = photo_texture(np.random.default_rng(4), photos, 64)
    assert a.shape == (64, 64, 3) and a.dtype == np.float32
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # the rows and columns on either side of the wrap are equal: no seam when tiled
    np.testing.assert_array_equal(a[0], a[-1])
    np.testing.assert_array_equal(a[:, 0], a[:, -1])
    assert 0.0 <= a.min() and a.max() <= 1.0 and a.std() > 0.01


def test_a_folder_without_the_photographs_is_a_one_line_error(tmp_path):
    with pytest.raises(InputError, match=re.escape(str(tmp_path))):
        load_photos(str(tmp_path))


def _mirrored(image: np.ndarray) -> bool:
    return bool(np.array_equal(image, image[::-1]) and np.array_equal(image, image[:, ::-1]))


def test_the_photo_mix_takes_photographs_for_about_half_its_textures():
    counts = {}
    for mix in ("train", "photo"):
        tiles = []
        for seed in range(6):
            rng = np.random.default_rng(seed)
            rig = make_rig("ring", rng, 8, (64, 48))
            tiles += [_mirrored(t.image) for t in compose_scene(rng, rig, MIXES[mix]).textures]
        counts[mix] = float(np.mean(tiles))
    assert counts["train"] == 0.0
    assert 0.25 < counts["photo"] < 0.75, counts


def test_without_the_photographs_the_photo_mix_fails_in_one_line_and_writes_nothing(tmp_path):
    # an installed scikit-image without its sample data, found first on the path
    (tmp_path / "site" / "skimage").mkdir(parents=True)
    (tmp_path / "site" / "skimage" / "__init__.py").write_text("")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path / "site"), os.environ.get("PYTHONPATH", "")]))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "pvamvs.synthetic", "scene", str(out), "--seed", "1", "--mix", "photo", "--size", "64x48", "--views", "3"],
                       capture_output=True, text=True, env=env)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "none of the sample photographs" in lines[0] and "Traceback" not in r.stderr
    assert not out.exists()
