"""Which sources the network sees: the first N-1 that score near the view's best."""
from __future__ import annotations

import json

import numpy as np
from scene_factory import write_scene
from support import run_cmd

from pvamvs.core.source_choice import select_sources


def test_sources_far_below_the_best_are_left_out_and_the_rest_repeated():
    chosen, note = select_sources([9, 1, 8, 10, 13], 4, [0.21, 0.2, 3e-4, 4e-6, 0.0], 0.05)
    assert chosen == [9, 1, 9, 1]
    assert note == "sources 8, 10 scored under 5% of the best one's; 2 used, repeated to fill 4"


def test_the_best_source_need_not_come_first():
    assert select_sources([3, 4, 5], 2, [0.001, 1.0, 0.5], 0.05) == ([4, 5], "")


def test_without_scores_or_with_the_rule_off_the_first_sources_are_used():
    pairs, scores = [9, 1, 8, 10, 13], [0.21, 0.2, 3e-4, 4e-6, 0.0]
    assert select_sources(pairs, 4, scores, 0.0) == ([9, 1, 8, 10], "")
    assert select_sources(pairs, 4, None, 0.05) == ([9, 1, 8, 10], "")
    assert select_sources(pairs, 4, [0.0] * 5, 0.05) == ([9, 1, 8, 10], "")  # a pair file without real scores
    assert select_sources(pairs, 4, [np.nan, 0.2, 3e-4, 4e-6, 0.0], 0.05) == ([9, 1, 8, 10], "")
    assert select_sources([2], 3) == ([2, 2, 2], "only 1 sources, repeated to fill 3")
    assert select_sources([], 3) == ([], "no source views")


def _weaken(scene_dir, view, weak):
    """Rewrite pair.txt so that ``view``'s sources ``weak`` score 1e-4 of the others."""
    lines = (scene_dir / "pair.txt").read_text().split("\n")
    at = lines.index(str(view)) + 1
    tok = lines[at].split()
    for k in range(1, len(tok), 2):
        tok[k + 1] = "0.0001" if int(tok[k]) in weak else "1.0"
    lines[at] = " ".join(tok)
    (scene_dir / "pair.txt").write_text("\n".join(lines))


def test_pva_infer_leaves_weak_sources_out_unless_told_not_to(tmp_path):
    scene_dir = write_scene(tmp_path / "scene", n_views=5, size=(96, 64))
    _weaken(scene_dir, 0, {3, 4})
    flags = ["--levels", "1", "--no-fusion", "--no-report"]
    proc = run_cmd("pva-infer", str(scene_dir), "-o", str(tmp_path / "out"), *flags)
    assert "view 0: sources 3, 4 scored under 5% of the best one's; 2 used, repeated to fill 4" in proc.stderr
    views = {v["ref"]: v for v in json.loads((tmp_path / "out" / "summary.json").read_text())["views"]}
    assert views[0]["sources"] == [1, 2, 1, 2]
    assert views[1]["sources"] == [0, 2, 3, 4] and views[1]["note"] == ""
    # the run's pair.txt keeps every source with its score: fusion checks against all of them
    assert "4 1 1.000000 2 1.000000 3 0.000100 4 0.000100" in (tmp_path / "out" / "pair.txt").read_text()

    run_cmd("pva-infer", str(scene_dir), "-o", str(tmp_path / "all"), *flags, "--min-source-score", "0")
    views = {v["ref"]: v for v in json.loads((tmp_path / "all" / "summary.json").read_text())["views"]}
    assert views[0]["sources"] == [1, 2, 3, 4] and views[0]["note"] == ""
