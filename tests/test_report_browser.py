"""The report in a real browser: headless Chromium opens OUT/report.html from disk.

The 3D view must be drawn (pixels of the plot area off the background, in the colours
of the cloud's points, and the camera frusta), every thumbnail must have loaded, the
console must hold no error, and the page must load nothing from anywhere.
Skips with the reason where Chromium or chromedriver is not installed.
"""
from __future__ import annotations

import pytest
from browser import assert_report_works_in_browser, find_browser
from support import run_cmd

FOUND = find_browser()
pytestmark = pytest.mark.skipif(isinstance(FOUND, str), reason=str(FOUND))


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """README's first command: pva-demo -o pva-demo (10 views of 320x256, the bundled model)."""
    out = tmp_path_factory.mktemp("report") / "pva-demo"
    run_cmd("pva-demo", "-o", str(out))
    return out


def test_demo_report_draws_the_cloud_and_loads_every_thumbnail(demo):
    assert_report_works_in_browser(demo / "report.html", demo / "reconstruction" / "fused.ply", views=10)


def test_a_subsampled_report_from_pva_report_works_too(demo, tmp_path):
    page = tmp_path / "small.html"
    proc = run_cmd("pva-report", str(demo), "-o", str(page), "--max-points", "500")
    assert "showing 500 of" in proc.stderr
    assert_report_works_in_browser(page, demo / "reconstruction" / "fused.ply", views=10)
