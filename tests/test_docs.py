"""The docs agree with the code: the schema reference with the validator's
answers, every shown command with what it prints, the method's sections with
their citations; the warnings of legal but suspicious values; the build is
warning-free.
"""

import contextlib
import copy
import importlib.util
import io
import json
import re
import tomllib
import warnings
from pathlib import Path

import pytest

from dracon import api
from dracon.cli import main
from dracon.design.cases import case_names, load_case
from dracon.design.config import loads_design, parse_design
from dracon.errors import DesignError, DesignWarning
from dracon.reports import figures
from dracon.simulate import SimOptions

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

_spec = importlib.util.spec_from_file_location("dracon_docs", DOCS / "_ext" / "dracon_docs.py")
dracon_docs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(dracon_docs)


# ---------------------------------------------------------------------------
# The generated schema reference, read back as a user reads it.


def reference_tables():
    """{table id: [(key, required-or-default cell), ...]} from the generated page."""
    text = dracon_docs.schema_markdown()
    out = {}
    for part in text.split("(schema-")[1:]:
        tid = part.split(")=", 1)[0].replace("-", "_")
        out[tid] = [(m.group(1), m.group(2).strip())
                    for m in re.finditer(r"^\| `([A-Za-z_0-9]+)` \| [^|]*?\| ([^|]*?) \|", part, flags=re.M)]
    return out


REF = reference_tables()


def ref_keys(tid, kind=None):
    keys = set()
    for key, cell in REF[tid]:
        kinds = re.search(r"kind ([a-z, ]+)", cell)
        if kind is None or kinds is None or kind in [k.strip() for k in kinds.group(1).split(",")]:
            keys.add(key)
    return keys


def ref_required(tid, kind=None):
    out = []
    for key, cell in REF[tid]:
        m = re.fullmatch(r"required(?: for kind ([a-z, ]+))?", cell)
        if m and (m.group(1) is None or (kind is not None and kind in m.group(1).split(", "))):
            out.append(key)
    return out


JOINT = {
    "reference": {"a1": -4.0, "a2": -4.0, "beta_m": 4.0},
    "Q": [[1.0, 0.0], [0.0, 1.0]], "rho": 10.0, "delta": 0.1, "alpha": 1.0,
    "position": [-0.1, 1.1], "velocity": [-1.0, 1.0],
    "trajectory": {"kind": "trapezoid", "q0": 0.0, "qf": 1.0, "duration": 2.0, "v_max": 0.8},
}


def planar_design():
    """A valid one-link planar design with every table filled in."""
    return {
        "name": "t", "description": "probe", "gravity": True, "beta": 0.5,
        "robot": {"name": "r", "kind": "planar", "gravity": [0.0, -9.81, 0.0], "source": "test",
                  "links": [{"name": "j1", "length": 1.0, "mass": 2.0, "com": 0.5, "inertia": 1 / 6,
                             "point_masses": [{"position": 1.0, "mass": 0.5}]}]},
        "defaults": {"rho": 10.0},
        "joints": [{"name": "j1", **copy.deepcopy(JOINT)}],
        "claims": {"source": "s", "matching": True},
        "simulate": {"t_end": 1.0},
    }


def dh_design():
    d = planar_design()
    d["robot"] = {"name": "r", "kind": "dh", "convention": "standard",
                  "links": [{"name": "j1", "a": 1.0, "alpha": 0.0, "d": 0.0, "offset": 0.0, "mass": 2.0,
                             "com": [-0.5, 0.0, 0.0],
                             "inertia": [[0.01, 0, 0], [0, 0.17, 0], [0, 0, 0.17]]}]}
    return d


def urdf_design():
    text = (ROOT / "examples" / "two-link-urdf.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


def probe(tid, kind=None):
    """(design dict, the table of ``tid`` inside it, its key path, base_dir)."""
    if tid == "dh_link":
        d = dh_design()
        return d, d["robot"]["links"][0], "robot.links[0]", None
    if tid == "robot" and kind == "urdf":
        d = urdf_design()
        return d, d["robot"], "robot", ROOT / "examples"
    d = planar_design()
    where = {
        "design": (d, ""), "robot": (d["robot"], "robot"),
        "planar_link": (d["robot"]["links"][0], "robot.links[0]"),
        "point_mass": (d["robot"]["links"][0]["point_masses"][0], "robot.links[0].point_masses[0]"),
        "joint": (d["joints"][0], "joints[0]"), "defaults": (d["defaults"], "defaults"),
        "reference": (d["joints"][0]["reference"], "joints[0].reference"),
        "trajectory": (d["joints"][0]["trajectory"], "joints[0].trajectory"),
        "claims": (d["claims"], "claims"), "simulate": (d["simulate"], "simulate"),
        "drive": (d.setdefault("drive", {}), "drive"),
    }[tid]
    table, path = where
    if tid == "trajectory" and kind == "quintic":
        table = d["joints"][0]["trajectory"] = {"kind": "quintic", "q0": 0.0, "qf": 1.0, "duration": 2.0}
    return d, table, path, None


def problems(data, base_dir=None):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DesignWarning)
            parse_design(data, "probe", base_dir)
    except DesignError as exc:
        return exc.problems
    return []


def allowed_by_validator(tid, kind=None):
    """The keys the validator lists when the table holds an unknown key."""
    data, table, path, base = probe(tid, kind)
    table["zz_unknown"] = 1.0
    head = f"{path}.zz_unknown" if path else "zz_unknown"
    for p in problems(data, base):
        m = re.fullmatch(re.escape(head) + r": unknown key \(allowed: (.*)\)", p)
        if m:
            return set(m.group(1).split(", "))
    raise AssertionError(f"no unknown-key problem for {head}")


@pytest.mark.parametrize("tid,kind", [
    ("design", None), ("robot", None), ("planar_link", None), ("point_mass", None), ("dh_link", None),
    ("joint", None), ("reference", None), ("trajectory", "trapezoid"), ("trajectory", "quintic"),
    ("claims", None), ("simulate", None), ("drive", None)])
def test_reference_lists_exactly_the_keys_the_validator_allows(tid, kind):
    assert ref_keys(tid, kind) == allowed_by_validator(tid, kind)


def test_defaults_take_every_joint_key_but_name():
    # The reference's joint table says: [defaults] takes every key but name.
    assert allowed_by_validator("defaults") == ref_keys("joint") - {"name"}


def test_every_table_of_the_reference_is_probed():
    assert set(REF) == {"design", "robot", "planar_link", "point_mass", "dh_link", "joint", "reference",
                        "trajectory", "claims", "simulate", "drive"}


@pytest.mark.parametrize("tid,kind", [
    ("design", None), ("robot", None), ("robot", "planar"), ("robot", "dh"), ("robot", "urdf"),
    ("planar_link", None), ("point_mass", None), ("dh_link", None), ("joint", None), ("reference", None),
    ("trajectory", "trapezoid"), ("trajectory", "quintic")])
def test_each_required_key_of_the_reference_is_required(tid, kind):
    keys = ref_required(tid, kind)
    assert keys
    for key in keys:
        data, table, path, base = probe("dh_link" if (tid, kind) == ("robot", "dh") else tid, kind)
        if (tid, kind) == ("robot", "dh"):
            table, path = data["robot"], "robot"
        del table[key]
        if tid == "joint":
            data["defaults"].pop(key, None)
        head = f"{path}.{key}" if path else key
        found = problems(data, base)
        assert any(p.startswith(head + ":") for p in found), (head, found)


def test_the_required_keys_alone_make_a_valid_design():
    # Everything the reference does not mark required is dropped: still valid.
    d = planar_design()
    keep = {k: v for k, v in d.items() if k in ref_required("design")}
    keep["robot"] = {k: v for k, v in d["robot"].items() if k in ref_required("robot", "planar")}
    keep["robot"]["links"] = [{k: v for k, v in d["robot"]["links"][0].items()
                               if k in ref_required("planar_link")}]
    keep["joints"] = [{k: v for k, v in d["joints"][0].items() if k in ref_required("joint")}]
    assert problems(keep) == []


def test_simulate_defaults_of_the_reference_are_simoptions_defaults():
    # The reference's defaults, read as TOML values, against SimOptions' own.
    cells = dict(REF["simulate"])
    opts = SimOptions()
    checked = 0
    for key, cell in cells.items():
        m = re.fullmatch(r"default `(.*)`", cell)
        if m:
            value = tomllib.loads(f"x = {m.group(1)}")["x"]
            assert getattr(opts, key) == value, key
            checked += 1
    assert checked >= 9
    assert set(cells) <= set(opts.to_dict())


# ---------------------------------------------------------------------------
# Warnings for legal but suspicious values.


def warnings_of(data):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parse_design(data, "probe")
    return [str(w.message) for w in caught if issubclass(w.category, DesignWarning)]


def test_a_plausible_design_gives_no_warning():
    # A uniform rod: com at L/2, inertia m L^2 / 12; a point mass at the tip.
    assert warnings_of(planar_design()) == []
    assert warnings_of(dh_design()) == []


def test_planar_com_given_in_centimetres_is_named():
    d = planar_design()
    d["robot"]["links"][0]["com"] = 50.0          # 0.5 m written in cm
    (w,) = warnings_of(d)
    assert w.startswith("robot.links[0].com: 50 m from the joint lies outside the link [0, 1] m")


def test_planar_com_measured_from_the_wrong_end_is_named():
    d = planar_design()
    d["robot"]["links"][0]["com"] = -0.5
    (w,) = warnings_of(d)
    assert w.startswith("robot.links[0].com:")


def test_point_mass_beyond_the_link_is_named():
    d = planar_design()
    d["robot"]["links"][0]["point_masses"][0]["position"] = 100.0   # cm again
    (w,) = warnings_of(d)
    assert w.startswith("robot.links[0].point_masses[0].position:")


def test_planar_inertia_in_g_cm2_is_named():
    d = planar_design()
    # m L^2 / 12 for 2 kg, 1 m is 1/6 kg m^2 = 1.667e6 g cm^2.
    d["robot"]["links"][0]["inertia"] = 1 / 6 * 1e7
    (w,) = warnings_of(d)
    assert w.startswith("robot.links[0].inertia:")


def test_dh_inertia_in_kg_mm2_is_named():
    d = dh_design()
    d["robot"]["links"][0]["inertia"] = [[1e4, 0, 0], [0, 1.7e5, 0], [0, 0, 1.7e5]]
    (w,) = warnings_of(d)
    assert w.startswith("robot.links[0].inertia:")


def test_a_mass_in_grams_among_kilograms_is_named():
    d = planar_design()
    link = copy.deepcopy(d["robot"]["links"][0])
    link["name"], link["mass"] = "j2", 1500.0     # 1.5 kg written in g
    link["inertia"] = 1500.0 / 12                 # consistent with its mass: only the mass ratio is odd
    d["robot"]["links"].append(link)
    d["joints"].append({"name": "j2", **copy.deepcopy(JOINT)})
    (w,) = warnings_of(d)
    assert w.startswith("robot.links[1].mass:")


def test_a_position_box_in_degrees_is_named_once_for_defaults():
    d = planar_design()
    d["joints"][0].pop("position")
    d["defaults"]["position"] = [-10.0, 100.0]
    d["joints"][0]["trajectory"] = {"kind": "quintic", "q0": 0.0, "qf": 90.0, "duration": 200.0}
    (w,) = warnings_of(d)
    assert w.startswith("defaults.position:")


@pytest.mark.parametrize("name", case_names())
def test_builtin_cases_give_no_warning(name):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        load_case(name)
    assert [str(w.message) for w in caught if issubclass(w.category, DesignWarning)] == []


def test_cli_prints_the_warning_on_stderr_and_keeps_json_clean(tmp_path, capsys):
    text = (DOCS / "tutorial" / "my-arm.toml").read_text(encoding="utf-8")
    bad = tmp_path / "arm.toml"
    bad.write_text(text.replace("com = 0.25", "com = 25.0", 1), encoding="utf-8")
    assert main(["design", str(bad), "--json"]) == 0
    out, err = capsys.readouterr()
    json.loads(out)
    assert err.startswith("dracon: warning: robot.links[0].com: 25 m from the joint")


# ---------------------------------------------------------------------------
# Every command shown in the docs runs and prints what is shown.

def console_blocks():
    out = []
    for page in sorted(DOCS.glob("*.md")):
        for command, shown in dracon_docs.console_blocks(page.read_text(encoding="utf-8")):
            out.append(pytest.param(command, shown, id=f"{page.name}: {command[:60]}"))
    return out


@pytest.mark.parametrize("command,shown", console_blocks())
def test_docs_command_prints_what_is_shown(command, shown, tmp_path, monkeypatch, shared_stages):
    # The stages answer from the session's memo (tests/conftest.py): the
    # tutorial's v2 is verified once for its command and its Python example.
    monkeypatch.chdir(ROOT)
    # `dracon simulate ... --out figures/`: the CLI hands the run to write_figures with that
    # directory (checked below), as in tests/test_readme.py; the drawing itself (about 1.4 s of CPU
    # for nine figures, SVG and PNG) is tests/test_simulate.py::test_write_figures's, and the
    # report's figures are drawn by the reports' own commands here and in tests/test_report.py.
    drawn = []
    monkeypatch.setattr(figures, "write_figures", lambda res, out: drawn.append((res, out)) or [])
    got, expected, real = dracon_docs.run_shown(command, tmp_path / "figures")
    assert got == expected, command
    if " simulate " in f" {command} " and "--out figures/" in command:
        (res, out), = drawn
        assert out == str(tmp_path / "figures") and res.design_result.design.name == command.split()[2].split("/")[-1][:-5]
    else:
        assert drawn == []
    # `python docs/_ext/dracon_docs.py --refresh docs/tutorial.md` rewrites outputs that changed.
    assert dracon_docs.shown_in(shown, real), f"not in the output of {command!r}:\n" + "\n".join(shown) + \
        "\n--- real output:\n" + "\n".join(real)


def test_shown_output_matching():
    # Numbers to 1 % (the certified gap), text exactly, "..." skips lines, order kept.
    real = ["a 1.000 b", "x", "c 2e-12", "d"]
    assert dracon_docs.shown_in(["a 1.005 b", "...", "c 0", "d"], real)
    assert not dracon_docs.shown_in(["a 1.02 b"], real)
    assert not dracon_docs.shown_in(["a 1.0 B"], real)
    assert not dracon_docs.shown_in(["a 1 b", "c 0"], real)        # not contiguous without "..."
    assert not dracon_docs.shown_in(["d", "...", "x"], real)        # out of order


def test_console_blocks_exist():
    assert len(console_blocks()) >= 7


def test_tutorial_python_example_runs(monkeypatch, shared_stages):
    monkeypatch.chdir(ROOT)
    text = (DOCS / "tutorial.md").read_text(encoding="utf-8")
    (code,) = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    ns = {}
    with contextlib.redirect_stdout(io.StringIO()) as out:
        exec(compile(code, "tutorial.md", "exec"), ns)  # our own documentation, not input
    # v2 passes every check on the bounds and fails closure (the tutorial says so)
    v = ns["v"]
    assert {c.name: c.verdict for c in v.checks} == {"reference_model": "pass", "lyapunov": "pass",
                                                    "matching": "pass", "rho": "pass", "closure": "fail"}
    assert v.passed is False and out.getvalue().strip() == "False"


def test_tutorial_files_are_the_ones_described():
    # v2 is v1 with the proposed beta and rho; v3 is v2 with delta = 0.002.
    v1, v2, v3 = (api.load(str(DOCS / "tutorial" / f)) for f in ("my-arm.toml", "my-arm-v2.toml", "my-arm-v3.toml"))
    assert v1.beta == "optimal" and list(v2.beta) == [0.8699, 5.493]
    assert [j.rho for j in v2.joints] == [133.6, 52.0] and [j.delta for j in v3.joints] == [0.002, 0.002]
    assert v2.robot.joints[1].body.mass == v1.robot.joints[1].body.mass == v3.robot.joints[1].body.mass


# ---------------------------------------------------------------------------
# CLI reference, method sections, citations.


def test_cli_reference_has_every_command_with_its_help():
    cmds = [n for n, _ in dracon_docs.cli_commands()]
    assert {"cases", "design", "verify", "propose", "simulate", "dynamics"} <= set(cmds)
    page = dracon_docs.cli_markdown()
    for n in cmds:
        assert f"(cli-{n})=\n## dracon {n}" in page
        assert dracon_docs.cli_help([n, "--help"]).startswith(f"usage: dracon {n} ")


def test_method_page_has_sections_s1_to_s7_in_order():
    text = (DOCS / "method.md").read_text(encoding="utf-8")
    found = re.findall(r"^\(s(\d)\)=\n## s\.(\d) ", text, flags=re.M)
    assert found == [(str(i), str(i)) for i in range(1, 8)]


def test_every_citation_of_the_method_page_names_a_section():
    cited = 0
    for path in list(ROOT.glob("*.md")) + [p for d in ("design", "dracon", "verify", "simulate", "reports",
                                                        "docs", "examples", "tools")
                                           for p in (ROOT / d).rglob("*") if p.suffix in (".py", ".md", ".toml")]:
        for m in re.finditer(r"docs/method\.md s\.(\d+)", path.read_text(encoding="utf-8")):
            assert 1 <= int(m.group(1)) <= 7, (path, m.group(0))
            cited += 1
    assert cited >= 5


SPHINX = all(importlib.util.find_spec(m) for m in ("sphinx", "myst_parser", "numpydoc"))


@pytest.mark.skipif(not SPHINX, reason="sphinx, myst-parser, numpydoc not installed (pip install -e '.[docs]')")
def test_docs_build_without_warnings(docs_build):
    # The session's one build (tests/conftest.py; tests/test_docs_offline.py reads its pages).
    run, html = docs_build
    assert run.returncode == 0 and run.stderr == "", run.stderr
    assert (html / "reference" / "schema.html").exists()


def test_guide_toml_examples_make_valid_designs():
    # The skeleton alone; then with the guide's planar [robot] table and its motor/friction lines.
    blocks = re.findall(r"```toml\n(.*?)```", (DOCS / "guide.md").read_text(encoding="utf-8"), flags=re.S)
    skeleton, planar, urdf, drives = blocks
    assert "kind = \"urdf\"" in urdf
    with warnings.catch_warnings():
        warnings.simplefilter("error", DesignWarning)  # a plausible example warns of nothing
        assert loads_design(skeleton).n == 2
        robot = planar.replace('kind = "planar"\n', 'kind = "planar"\n' + drives.replace("# or directly: armature", "# armature"))
        own = loads_design(skeleton.replace('robot = "yuan-book-1988-arm"', "") + "\n" + robot)
    assert own.robot.name == "two-link" and own.robot.armature.tolist() == pytest.approx([1.0, 0.32], rel=1e-12)
