"""Tests of ``dracon report`` (reports/): files, results.json, HTML, rendering, bad input.

Cost is kept down by building each report once per module and computing
each stage once: the paper's report by the CLI with no arguments in a
fresh process (the one subprocess); the paper's stages once in this
process, and from them a second report with every stage's compute
function made to raise (given results are used, never recomputed; it must
equal the first byte for byte apart from the timestamp: the same input
gives the same report, in another process, given or computed); a design
whose name is a C keyword (its codegen stage fails) and whose description
carries HTML and Markdown. A report of a design with other than two joints
and no claims of a paper is tests/test_report_extras.py's one-joint
pendulum (``test_a_one_joint_report_without_claims``).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from dracon import api
from dracon.cli import main
from dracon.errors import DesignError
from dracon.reports import pipeline
from dracon.reports.chromium import find_chromium, print_pdf, screenshot
from dracon.reports.markdown import escape
from dracon.reports.plots import matching_grid
from dracon.reports.progress import StageProgress
from dracon.reports.report import SCHEMA_PATH, clean
from dracon.results import to_json

PENDULUM_TOML = Path(__file__).resolve().parent / "data" / "pendulum-move.toml"
INJECT = "<script>alert(1)</script> **bold** _it_ [link](javascript:alert(2)) | # `tick` <img src=x>"
# The compute function behind each stage (each imported by its caller at call time, so patchable).
COMPUTE = (("dracon.api", "compute_design"), ("dracon.verify.checks", "verify"),
           ("dracon.verify.closure", "closure"), ("dracon.simulate", "simulate"), ("dracon.codegen.run", "codegen"))


def _load(out):
    return json.loads((out / "results.json").read_text())


def _cli(args, cwd):
    """`dracon report ARGS` in a fresh process (numbers then do not depend on what ran before)."""
    argv = [sys.executable, "-m", "dracon", "report", *args]
    # Verify bounds its cells on one local process per core it may use. Under pytest-xdist every
    # core already runs a test worker: the process gets one core (inherited from this thread, which
    # waits meanwhile), so it forks no pool (about 1.5 s of CPU), as tests/conftest.py arranges for
    # the in-process verify. The numbers do not depend on the worker count (tests/test_scale.py).
    cores = os.sched_getaffinity(0) if os.environ.get("PYTEST_XDIST_WORKER") and hasattr(os, "sched_setaffinity") \
        else None
    if cores:
        os.sched_setaffinity(0, {min(cores)})
    try:
        p = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=600, check=False)
    finally:
        if cores:
            os.sched_setaffinity(0, cores)
    return p.returncode, p.stderr


class Forbidden:
    """A stage's compute function that must not be called (the report was handed its result)."""

    def __init__(self, name):
        self.name = name

    def __call__(self, *args, **kwargs):
        raise AssertionError(f"{self.name} ran although its result was handed in")


def _forbid_compute(mp):
    import importlib

    for module, attr in COMPUTE:
        mp.setattr(importlib.import_module(module), attr, Forbidden(f"{module}.{attr}"))


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    """The paper's report, built by `dracon report` with no arguments in an empty directory."""
    cwd = tmp_path_factory.mktemp("paper")
    status, err = _cli([], cwd)
    assert "dracon report: verify done" in err  # plain progress lines when stderr is not a terminal
    return status, cwd / "report-yuan-book-1988"


@pytest.fixture(scope="module")
def computed(tmp_path_factory, paper_design, stages):
    """The paper's stages, each computed once in this process with the report's own settings
    (the design and the simulation: the session's, tests/conftest.py, which tests/test_readme.py's
    `dracon simulate` shares; computed in this process all the same)."""
    dr = paper_design
    vr = api.verify(dr, gap=pipeline.VERIFY_GAP, work=pipeline.VERIFY_WORK)
    sr = stages.simulate(case="yuan-book-1988")  # api.simulate(dr): the report's own call
    cg = api.codegen(dr, out=tmp_path_factory.mktemp("cg") / "c", check=True)
    return {"design": dr, "verify": vr, "simulate": sr, "codegen": cg}


@pytest.fixture(scope="module")
def given(computed, tmp_path_factory):
    """The paper's report from those results, every stage's compute function raising meanwhile."""
    out = tmp_path_factory.mktemp("given") / "r"
    with pytest.MonkeyPatch.context() as mp:
        _forbid_compute(mp)
        res = api.report(computed["design"], out=out, verify_result=computed["verify"],
                         simulate_result=computed["simulate"], codegen_result=computed["codegen"])
    return res, out


@pytest.fixture(scope="module")
def broken(tmp_path_factory):
    """A design named `int` (no C prefix: codegen fails) with markup in its description, into a
    directory that holds a stray file (replaced: --force); verify with a tiny budget (not under test).
    The one-joint pendulum of tests/data (a report of a few seconds; nothing here is about the arm)."""
    root = tmp_path_factory.mktemp("broken")
    text = PENDULUM_TOML.read_text()
    text, named = re.subn(r'^name = .*$', f'name = "int"\ndescription = {json.dumps(INJECT)}', text, count=1,
                          flags=re.M)
    assert named == 1 and "\ndescription" not in PENDULUM_TOML.read_text()
    src = root / "int.toml"
    src.write_text(text)
    out = root / "out"
    out.mkdir()
    (out / "stray.txt").write_text("old")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(pipeline, "VERIFY_WORK", 1)
        status = main(["report", str(src), "--out", str(out), "--force"])
    return status, out


def test_paper_report_has_every_file(paper):
    status, out = paper
    assert status == 0
    for f in ("report.html", "report.md", "results.json", "c/yuan_book_1988_j1.c", "c/yuan_book_1988.h",
              "figures/positions.svg", "figures/matching_heatmap.svg"):
        assert (out / f).is_file(), f
    # Nothing of the temporary build is left beside it.
    assert [p.name for p in out.parent.iterdir()] == [out.name]


def test_results_json_follows_its_schema(paper):
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads(SCHEMA_PATH.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(_load(paper[1]), schema, cls=jsonschema.Draft202012Validator)
    # Not asked for: no tune or robustness stage, and no key for them.
    r = _load(paper[1])
    assert not {"tune", "robustness"} & (set(r) | {s["name"] for s in r["stages"]})


def _same(x):
    return json.loads(to_json(clean(x.to_dict())))


def test_results_json_equals_what_the_stages_computed(given):
    res, out = given
    r = _load(out)
    # Exact equality (tolerance 0): the report copies the stages' values, never rounds them.
    for name in ("design", "verify", "closure", "simulate"):
        assert r[name] == _same(res.pipeline.result(name)), name
    cg = _same(res.pipeline.result("codegen"))
    assert r["codegen"] == {**cg, "out": "c"}


def test_paper_results_equal_a_second_computation(paper, computed):
    r = _load(paper[1])
    # Every stage is deterministic: equal to the last bit in another process.
    assert r["design"] == _same(computed["design"])
    assert r["verify"] == _same(computed["verify"])
    assert r["closure"] == _same(computed["verify"].closure)
    assert r["simulate"] == _same(computed["simulate"])
    assert r["codegen"] == {**_same(computed["codegen"]), "out": "c"}


def test_given_results_are_used_as_they_are(given, computed):
    res, out = given
    assert res.complete
    p = res.pipeline
    assert p.result("design") is computed["design"] and p.result("verify") is computed["verify"]
    assert p.result("closure") is computed["verify"].closure  # verify's own closure check
    assert p.result("simulate") is computed["simulate"] and p.result("codegen") is computed["codegen"]
    src = Path(computed["codegen"].out)
    for f in computed["codegen"].files:  # the given C sources, copied beside the report
        assert (out / "c" / f).read_bytes() == (src / f).read_bytes(), f


def test_the_same_input_gives_the_same_report(paper, given):
    # The paper's report computed in a fresh process, and built here from stages handed in: the
    # same files, byte for byte, apart from the one timestamp line of each document.
    first, again = paper[1], given[1]
    files = sorted(str(p.relative_to(first)) for p in first.rglob("*") if p.is_file())
    assert files == sorted(str(p.relative_to(again)) for p in again.rglob("*") if p.is_file())
    for f in files:
        a, b = (first / f).read_bytes(), (again / f).read_bytes()
        if f in ("report.html", "report.md", "results.json"):
            # The documents: only the line under the title (timestamp, ns per step); results.json:
            # only the lines of "generated" and "measured_here".
            diff = [(x, y) for x, y in zip(a.splitlines(), b.splitlines()) if x != y]
            assert len(a.splitlines()) == len(b.splitlines()) and len(diff) <= 1 + (f == "results.json"), \
                (f, diff[:3])
            assert all(x.lstrip().startswith((b'"generated"', b'"measured_here"')) if f == "results.json"
                       else b"Generated" in x for x, _ in diff)
        else:
            assert a == b, f


def test_a_result_of_another_design_is_refused(computed, tmp_path):
    other = api.design(PENDULUM_TOML)  # any design but the paper's (the one-joint pendulum: 0.1 s)
    with pytest.raises(DesignError) as info:
        api.report(other, out=tmp_path / "r", verify_result=computed["verify"],
                   simulate_result=computed["simulate"], codegen_result=computed["codegen"])
    text = " ".join(info.value.problems)
    for k in ("verify_result", "simulate_result", "codegen_result"):
        assert k in text, k
    with pytest.raises(DesignError, match="verify_result: must be a result of the verify stage"):
        api.report(other, out=tmp_path / "r", verify_result="not a result")
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_results_numbers_agree_with_an_independent_grid(paper, computed):
    res = _load(paper[1])
    dr = computed["design"]
    # Dense grid (81 x 81) values are attained, so they lie below the sups; the optimizer's sup
    # is within 2 % of the grid's best for this smooth function (measured 0.8 %).
    _, _, norm = matching_grid(dr)
    sup = res["design"]["matching"]["norm_E_sup"]
    assert norm.max() <= sup * (1 + 1e-9) and norm.max() >= 0.98 * sup
    lo, hi = dr.design.q_box
    eig = [np.linalg.eigvalsh(np.asarray(dr.dynamics.M([a, b]))) for a in np.linspace(lo[0], hi[0], 9)
           for b in np.linspace(lo[1], hi[1], 41)]
    e = res["design"]["inertia_eigenvalues"]
    assert min(x[0] for x in eig) >= e["min"] * (1 - 1e-9)  # relative 1e-9: rounding only
    assert max(x[-1] for x in eig) <= e["max"] * (1 + 1e-9)


class _Collect(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags, self.attrs, self.ids = [], [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.attrs += attrs
        self.ids += [v for k, v in attrs if k == "id"]


def _parse(path):
    text = path.read_text()
    html5lib = pytest.importorskip("html5lib")
    html5lib.HTMLParser(strict=True).parse(text)  # raises on any parse error
    c = _Collect()
    c.feed(text)
    return text, c


def test_html_parses_and_refers_to_nothing_outside(paper):
    text, c = _parse(paper[1] / "report.html")
    assert not re.search(r"(?i)\b(https?|ftp|file|javascript):|@import|url\((?!#)", text)
    assert not {"script", "link", "img", "iframe", "object", "embed"} & set(c.tags)
    for k, v in c.attrs:
        if k in ("href", "src"):
            # In-page anchors, and the heat map's raster embedded in its SVG.
            assert v.startswith(("#", "data:image/png;base64,")), (k, v[:40])
    assert len(c.ids) == len(set(c.ids))  # the inline SVGs do not share ids
    assert c.tags.count("math") == 3 and c.tags.count("svg") == len(_load(paper[1])["figures"])
    assert "@media print" in text


def test_figures_exist_and_are_not_empty(paper):
    res = _load(paper[1])
    stems = {f["stem"] for f in res["figures"]}
    assert {"positions", "velocities", "torques", "sliding_variable", "baselines", "matching_heatmap"} <= stems
    assert sum(s.startswith("position_error_") for s in stems) == 2  # Figs. 4, 5
    for f in res["figures"]:
        root = ET.parse(paper[1] / f["file"]).getroot()
        drawn = [e for e in root.iter() if e.tag.endswith(("path", "image", "use"))]
        assert len(drawn) > 20, f["file"]


def test_paper_table_takes_numbers_from_the_stages(paper):
    res = _load(paper[1])
    rows = {r["item"]: r for r in res["paper"]}
    eig = rows["eigenvalues of M (2-3)"]
    assert eig["verdict"] == "differs"
    assert "37.6" in eig["paper_says"] and f"{res['design']['inertia_eigenvalues']['min']:.4g}" in eig["dracon_finds"]
    assert rows["beta satisfies (2-3)"]["verdict"] == "fails"
    assert rows["rho"]["verdict"] == "fails" and rows["delta"]["verdict"] == "fails"
    assert rows["K_x (3-2)"]["verdict"] == "agrees"
    html = (paper[1] / "report.html").read_text()
    assert "the paper says" in html and f"{res['design']['matching']['norm_E_sup']:.6g}" in html
    # Every codegen check is in the page, passed or not.
    assert len(res["codegen"]["check"]["checks"]) >= 2
    for c in res["codegen"]["check"]["checks"]:
        assert f"<td>{c['name']}</td>" in html.replace("&#x27;", "'")


def test_ns_per_step_on_the_stamp_line_and_flash_per_joint(paper):
    out = paper[1]
    r = _load(out)
    t = r["measured_here"]
    assert len(t["joint_step_ns"]) == 2 and all(0 < x < 1e6 for x in (*t["joint_step_ns"], t["arm_step_ns"]))
    stamp = [ln for ln in (out / "report.md").read_text().splitlines() if ln.startswith("Generated 2")]
    assert len(stamp) == 1 and f"{t['arm_step_ns']:.4g} ns" in stamp[0]
    # Alone on its line in results.json (so that line is the only one that changes from run to run).
    assert sum('"measured_here"' in ln for ln in (out / "results.json").read_text().splitlines()) == 1
    if shutil.which("arm-none-eabi-gcc"):
        sizes = r["flash"]["joints"]
        assert [s["file"] for s in sizes] == ["yuan_book_1988_j1.c", "yuan_book_1988_j2.c"]
        # A joint's step is more than a handful of instructions and far below 64 kB (measured ~1.3 kB).
        assert all(200 < s["flash"] < 65536 for s in sizes)
        assert f"<td>{sizes[0]['flash']}</td>" in (out / "report.html").read_text()


@pytest.mark.skipif(find_chromium() is None, reason="chromium not installed (CI installs Debian's chromium)")
def test_html_renders_in_chromium_and_prints(paper, tmp_path):
    png = tmp_path / "shot.png"
    console = screenshot(find_chromium(), paper[1] / "report.html", png, size=(1000, 1400))
    assert console == []
    from matplotlib.image import imread

    img = imread(png)[:, :, :3]
    ink = np.mean(np.any(img < 0.9, axis=2))
    assert ink > 0.02  # more than 2 % of the pixels are not white: text, tables, figures
    pdf = tmp_path / "r.pdf"
    print_pdf(find_chromium(), paper[1] / "report.html", pdf)
    head = pdf.read_bytes()
    assert head.startswith(b"%PDF") and len(head) > 20000


def test_failing_stage_still_reports_and_text_cannot_inject(broken):
    status, out = broken
    assert status == 1
    assert not (out / "stray.txt").exists()  # --force replaced the directory
    r = _load(out)
    st = {s["name"]: s for s in r["stages"]}
    assert st["codegen"]["status"] == "failed" and "C identifier" in st["codegen"]["error"]
    assert st["simulate"]["status"] == "ok" and r["codegen"] is None
    text, c = _parse(out / "report.html")
    assert "stage codegen failed" in text
    assert "script" not in c.tags and "img" not in c.tags
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    md = (out / "report.md").read_text()
    assert "<script>" not in md and "&lt;script&gt;" in md
    # Rendered by a CommonMark parser that passes raw HTML through: the description stays text.
    markdown_it = pytest.importorskip("markdown_it")
    page = markdown_it.MarkdownIt("commonmark", {"html": True}).enable(["table", "strikethrough"]).render(md)
    assert "<script" not in page and "<img src=\"x\"" not in page and 'href="javascript' not in page
    assert "**bold** _it_ [link](javascript:alert(2)) | # `tick`" in page.replace("&lt;", "<").replace("&gt;", ">")


def test_existing_directory_is_kept_without_force(tmp_path, capsys):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    assert main(["report", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["mine.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["busy"]


def test_pdf_without_chromium_is_a_clear_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("DRACON_CHROMIUM", "no-such-chromium-here")
    assert main(["report", "--pdf", "--out", str(tmp_path / "r")]) == 2
    assert "Chromium" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_markdown_escape_is_literal():
    # Hand-written expectations: inline openers escaped, < > & as entities, block starts and
    # bare autolinks broken.
    assert escape("a*b_[c](d) <e> & |#`") == r"a\*b\_\[c\](d) &lt;e&gt; &amp; \|#\`"
    assert [escape(t) for t in ("# h", "12. x", "- i", "= e")] == [r"\# h", r"12\. x", r"\- i", r"\= e"]
    assert escape("https://a.b www.c.d e@f.g") == r"https\://a.b www\.c.d e\@f.g"


def test_progress_bars_on_a_terminal_and_lines_elsewhere():
    import io

    tty, plain = io.StringIO(), io.StringIO()
    for stream, flag in ((tty, True), (plain, False)):
        p = StageProgress(stream, tty=flag)
        p.start("design")
        p.done("design", ok=True)
        p.start("codegen")
        p.done("codegen", ok=False)
    assert "\r" in tty.getvalue() and "[" + "#" * 28 + "]" in tty.getvalue() and "FAILED" in tty.getvalue()
    assert plain.getvalue().splitlines()[0] == "dracon report: design ..."
    assert "\r" not in plain.getvalue() and "codegen FAILED" in plain.getvalue()
