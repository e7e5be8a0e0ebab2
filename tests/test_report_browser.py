"""The report in a real browser: headless Chromium opens OUT/report.html from disk.

The 3D view must be drawn (pixels of the plot area off the background, in the colours
of the cloud's points, and the camera frusta), every thumbnail must have loaded, the
console must hold no error, and the page must load nothing from anywhere.
Skips with the reason where Chromium or chromedriver is not installed.
"""
from __future__ import annotations

import numpy as np
import pytest
from browser import cloud_pixels, find_browser, look_at_report
from support import run_cmd

from pvamvs.core.ply import read_ply
from pvamvs.pipeline.report import FRUSTUM_COLOR, SCENE_BG

FOUND = find_browser()
pytestmark = pytest.mark.skipif(isinstance(FOUND, str), reason=str(FOUND))


def assert_report_works_in_browser(page, ply, views: int) -> None:
    """The checks of this module on one page; ``views``: reconstructed views in it."""
    look = look_at_report(page)
    severe = [e for e in look.console if e.get("level") == "SEVERE"]
    assert severe == [], severe
    assert look.errors == ""
    # Self-contained: nothing but data: URIs was loaded.
    assert [r for r in look.resources if not r.startswith("data:")] == []
    # photo, depth and confidence per view, all decoded
    assert len(look.images) == 3 * views, look.images
    assert all(i["complete"] and i["naturalWidth"] > 0 for i in look.images), [i for i in look.images if not i["naturalWidth"]]
    _, colors = read_ply(ply)
    drawn, matching = cloud_pixels(look, SCENE_BG, colors)
    assert drawn > 2000, f"only {drawn} pixels of the 3D view differ from the background"
    assert matching > 0.5 * drawn, f"{matching} of {drawn} drawn pixels have the colour of some point"
    _, frusta = cloud_pixels(look, SCENE_BG, np.array([[int(FRUSTUM_COLOR[i:i + 2], 16) for i in (1, 3, 5)]]), tolerance=40)
    assert frusta > 50, "no camera frustum drawn"


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "demo"
    run_cmd("pva-demo", "-o", str(out), "--views", "5", "--size", "160x128", "--levels", "2")
    return out


def test_demo_report_draws_the_cloud_and_loads_every_thumbnail(demo):
    assert_report_works_in_browser(demo / "report.html", demo / "reconstruction" / "fused.ply", views=5)


def test_a_subsampled_report_from_pva_report_works_too(demo, tmp_path):
    page = tmp_path / "small.html"
    proc = run_cmd("pva-report", str(demo), "-o", str(page), "--max-points", "500")
    assert "showing 500 of" in proc.stderr
    assert_report_works_in_browser(page, demo / "reconstruction" / "fused.ply", views=5)
