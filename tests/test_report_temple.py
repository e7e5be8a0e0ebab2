"""The report of a real run in a real browser: pva-infer on the temple photos (MVSNet
layout, 16 views of 640x480, here capped at 320 px) with the bundled model."""
from __future__ import annotations

import json

import pytest
from browser import assert_report_works_in_browser, find_browser
from support import run_cmd, shared_path

FOUND = find_browser()


@pytest.mark.skipif(isinstance(FOUND, str), reason=str(FOUND))
def test_temple_report_draws_the_cloud_in_a_browser(tmp_path):
    scene = shared_path("data", "mvsnet_format", "temple")
    out = tmp_path / "temple"
    proc = run_cmd("pva-infer", str(scene), "-o", str(out), "--max-size", "320", "--levels", "2")
    assert "report " in proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["views"]) == 16 and summary["fusion"]["points"] > 1000
    assert_report_works_in_browser(out / "report.html", out / "fused.ply", views=16)
