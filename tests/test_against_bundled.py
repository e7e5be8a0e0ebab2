"""training/against_bundled.py: the re-bundling rule, and the bundled model run against its own record."""
from __future__ import annotations

import json

import pytest
from support import REPO, training_tool

from pvamvs.core.errors import InputError
from pvamvs.runtime.bundled import bundled_model_path


def _tool():
    return training_tool("against_bundled")


def test_the_rule_allows_noise_on_a_scene_but_no_loss_on_the_mean_or_the_temple():
    passes = _tool().passes
    assert passes([(0.80, 0.79), (0.70, 0.70)], None)
    assert not passes([(0.70, 0.70)], None)  # the same model is not better
    assert not passes([], None)
    assert passes([(0.82, 0.79), (0.695, 0.70)], None)  # a scene within the tolerance, the mean higher
    assert not passes([(0.90, 0.79), (0.68, 0.70)], None)  # a scene 0.02 lower is enough to refuse
    assert not passes([(0.82, 0.79), (0.695, 0.70)], None, tolerance=0)  # the strict rule: none lower
    assert not passes([(0.794, 0.79), (0.695, 0.70)], None)  # each within the tolerance, the mean lower
    temple_up, temple_down = ((20_000, 0.995), (17_000, 0.943)), ((20_000, 0.940), (17_000, 0.943))
    assert passes([(0.70, 0.70)], temple_up)  # equal synthetic scores, more and cleaner temple points
    assert passes([(0.705, 0.70), (0.696, 0.70)], temple_up)
    assert not passes([(0.80, 0.79)], temple_down)  # more points, but a lower share near the box
    assert not passes([(0.69, 0.70)], temple_up)  # a better temple does not buy a lower mean


def test_recorded_cases_follow_the_records_keys():
    cases = _tool().recorded_cases({"demo_seeds": {"100100": {"fscore": 0.7}}, "holdout": {"100110 walk": {"fscore": 0.5}}})
    assert [(c.key, c.demo_args(), f) for c, f in cases] == [
        ("100100", ["--seed", "100100"], 0.7),
        ("100110 walk", ["--seed", "100110", "--mix", "holdout", "--rig", "walk"], 0.5),
    ]


def test_the_bundled_model_against_a_lowered_record(tmp_path, capsys):
    try:
        model = bundled_model_path()
    except InputError as e:
        pytest.skip(f"no bundled model: {e}")
    recorded = json.loads(open(model.replace(".onnx", ".json")).read())["demo_seeds"]["100100"]["fscore"]
    record = tmp_path / "record.json"
    record.write_text(json.dumps({"demo_seeds": {"100100": {"fscore": recorded - 0.02}}}))
    assert _tool().main([model, "--record", str(record)]) == 0
    out = capsys.readouterr().out.splitlines()
    new = float(out[1].split()[3])
    assert abs(new - recorded) < 0.01  # pva-demo reproduces the bundled model's recorded score
    assert out[-1].endswith("passes the rule: yes")


def test_bad_input_is_one_line(tmp_path, capsys):
    assert _tool().main([str(tmp_path / "none.onnx")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none.onnx" in err[0]
    (tmp_path / "m.onnx").write_bytes(b"")
    (tmp_path / "r.json").write_text("{}")
    assert _tool().main([str(tmp_path / "m.onnx"), "--record", str(tmp_path / "r.json")]) == 2
    assert "records no pva-demo scores" in capsys.readouterr().err
    (tmp_path / "r.json").write_text(json.dumps({"demo_seeds": {"100100": {"fscore": 0.7}}}))
    assert _tool().main([str(tmp_path / "m.onnx"), "--record", str(tmp_path / "r.json"), "--temple", str(tmp_path / "none")]) == 2
    assert "none: no such scene folder" in capsys.readouterr().err


@pytest.mark.parametrize("where", ["runtime/data/default.onnx", "training/stage2.onnx", "training/stage3.onnx"])
def test_each_kept_model_is_the_one_its_record_describes(where):
    ort = pytest.importorskip("onnxruntime")
    path = REPO / where
    options = ort.SessionOptions()
    options.log_severity_level = 3
    meta = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"]).get_modelmeta().custom_metadata_map
    record = json.loads(path.with_suffix(".json").read_text())
    assert meta["pva.source_sha256"] == record["checkpoint_sha256"]
    assert float(meta["pva.fusion_conf"]) == record["exported"]["fusion_conf"]
    # the rule compares a candidate with this record: every scene it scores must be there
    assert len(_tool().recorded_cases(record)) == 18
