"""The report's stages on request: ``dracon report --tune RAD --robustness RUNS``.

One small report (a 1-joint pendulum sampled every 4 ms, a 3-run study, ~3 s
of CPU): the tuner is run by the report (with a small search,
:class:`SmallSearch`), the robustness study is computed here and handed in
(its compute function raising during the build), and so is the C code,
without its compile-and-compare check (test_report.py has it). It is also
the suite's report of a design with other than two joints and no claims.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

from pathlib import Path

import pytest

from dracon import api
from dracon.cli import main
from dracon.reports.report import SCHEMA_PATH, clean
from dracon.results import to_json

# The pendulum sampled every 4 ms instead of the file's 1 ms: each of the tuner's ~35 sampled runs
# (and the simulation's) is that much shorter, and nothing here depends on the period (test_tune.py
# tests the search on this pendulum at 2 ms and 1 ms).
PENDULUM = (Path(__file__).parent / "data" / "pendulum-move.toml").read_text() + "\n[simulate]\nperiod = 4e-3\n"
STUDY = {"runs": 3, "payload": (0.0, 0.5), "mass_scale": (0.9, 1.1), "offset": 0.01, "seed": 7}


class Forbidden:
    def __call__(self, *args, **kwargs):
        raise AssertionError("the robustness study ran although its result was handed in")


class SmallSearch:
    """``api.tune`` as the report calls it, with the smallest search tests/test_tune.py uses (its
    coarse grid and descents, no explore or polish trials instead of 30 and 40): the search itself
    is tested there; here, that the report runs the tuner with the request's spec and reports its
    result, which does not depend on the search's size."""

    def __init__(self, tune):
        self.tune = tune

    def __call__(self, *args, **kwargs):
        assert "explore" not in kwargs and "polish" not in kwargs  # the report leaves them to tune
        return self.tune(*args, **kwargs, explore=0, polish=0)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("extras")
    src = root / "pendulum.toml"
    src.write_text(PENDULUM)
    dr = api.design(src)
    study = api.robustness(dr, **STUDY)
    with pytest.MonkeyPatch.context() as mp:
        import dracon.simulate.robustness as rob

        mp.setattr(rob, "run_study", Forbidden())
        mp.setattr(api, "tune", SmallSearch(api.tune))
        res = api.report(dr, out=root / "r", tune_tolerance=0.005, payload=(0.0, 0.5),
                         robustness_result=study, codegen_result=api.codegen(dr, out=root / "c"))
    return res, root / "r", study, src


def _load(out):
    return json.loads((out / "results.json").read_text())


def _same(x):
    return json.loads(to_json(clean(x.to_dict())))


def test_tune_and_robustness_numbers_are_the_stages(built):
    res, out, study, _ = built
    assert res.complete
    r = _load(out)
    # Exact (tolerance 0): results.json copies the stages' values.
    assert r["tune"] == _same(res.pipeline.result("tune"))
    assert res.pipeline.result("robustness") is study and r["robustness"] == _same(study)
    assert r["tune"]["spec"]["tolerance"] == 0.005 and r["tune"]["spec"]["payload"] == [0.0, 0.5]
    assert [s["name"] for s in r["stages"]][-2:] == ["tune", "robustness"]
    # The study again, from scratch: the same numbers (each run depends on the seed and its index only).
    # "execution" says where it ran (processes, workers), which may differ between the two calls.
    again = _same(api.robustness(res.pipeline.result("design"), **STUDY))
    assert {k: v for k, v in r["robustness"].items() if k != "execution"} == \
        {k: v for k, v in again.items() if k != "execution"}


def test_sections_figures_and_schema(built):
    _, out, _, _ = built
    r = _load(out)
    html = (out / "report.html").read_text()
    assert "Tuning (dracon tune)" in html and "Robustness (dracon robustness)" in html
    ch = r["tune"]["chosen"]
    assert f"{ch['worst_error']:.4g}" in html  # the chosen design's worst error, as the table prints it
    stems = {f["stem"] for f in r["figures"]}
    assert {"tune_front", "robustness_errors", "robustness_worst"} <= stems
    for f in r["figures"]:
        if f["stem"].startswith(("tune", "robustness")):
            drawn = [e for e in ET.parse(out / f["file"]).getroot().iter() if e.tag.endswith(("path", "use"))]
            assert len(drawn) > 20, f["file"]
    jsonschema = pytest.importorskip("jsonschema")
    jsonschema.validate(r, json.loads(SCHEMA_PATH.read_text()), cls=jsonschema.Draft202012Validator)


def test_bad_requests_are_refused_before_anything_runs(built, tmp_path, capsys):
    # Refused before any stage runs, naming the flags; nothing is written.
    _, _, _, src = built
    assert main(["report", str(src), "--tune", "-1", "--robustness", "0", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "--tune: must be" in err and "--robustness: must be" in err
    assert not (tmp_path / "x").exists()


def test_a_one_joint_report_without_claims(built):
    # A design of other than the paper's two joints, stating no claims, with its C code handed in
    # without the compile-and-compare check (in place of a 3-joint planar chain, whose verify alone
    # costs ~4 s: the report's branches on the joint count are "two joints" or not, and one joint is
    # the other side of each).
    res, out, _, _ = built
    r = _load(out)
    assert res.complete and len(r["design"]["joints"]) == 1
    assert r["codegen"]["check"] is None  # handed in without it
    assert "matching_heatmap" not in {f["stem"] for f in r["figures"]}  # the heat map is for 2 joints
    assert r["paper"] == []  # this design states no claims
    html5lib = pytest.importorskip("html5lib")
    html5lib.HTMLParser(strict=True).parse((out / "report.html").read_text())  # raises on any parse error
    assert (out / "c" / "pendulum_move_j1.c").is_file()
