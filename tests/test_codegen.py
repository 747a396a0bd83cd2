"""dracon.codegen without a compiler: the generated text, its names, the output directory, the CLI.

The compiled code is tested in test_codegen_c.py (host) and
test_codegen_cross.py (Cortex-M4F, armhf under qemu).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from dracon import __version__, api
from dracon.cli import main
from dracon.codegen import CodegenError, c_prefix, check_identifier, generate, kernel, write_files
from dracon.codegen.output import existing_hash
from dracon.errors import DesignError


def run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    return status, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def paper(paper_design):
    return paper_design  # api.design(case="yuan-book-1988"), once per process (tests/conftest.py)


@pytest.fixture(scope="module")
def gen(paper):
    return generate(paper, "double")


@pytest.fixture(scope="module")
def gen_float(paper):
    return generate(paper, "float")


def _strip_comments(text):
    return re.sub(r"/\*.*?\*/", "", text, flags=re.S)


# --------------------------------------------------------------------------
# The file set and the header


def test_file_set(gen):
    p = "yuan_book_1988"
    assert sorted(gen.files) == sorted([f"{p}.h", f"{p}_j1.c", f"{p}_j2.c", f"{p}_arm.c", f"{p}_plant.h",
                                        f"{p}_plant.c", "main.c", "Makefile", "CMakeLists.txt",
                                        "dracon_codegen.json"])
    manifest = json.loads(gen.files["dracon_codegen.json"])
    assert manifest["hash"] == gen.hash and manifest["files"] == sorted(gen.files)
    assert re.fullmatch(r"[0-9a-f]{64}", gen.hash)
    for name, text in gen.files.items():
        if name != "dracon_codegen.json":
            assert gen.hash in text, name  # every file says which design it belongs to


def test_header_documents_every_design_number(paper, gen):
    h = gen.files["yuan_book_1988.h"]
    assert f"dracon {__version__}" in h and f"CasADi {ca.__version__}" in h
    assert "#define YUAN_BOOK_1988_PERIOD 0.001" in h
    for g, jd in zip(paper.joints, paper.design.joints):
        for v in (g.beta, *g.K_x, g.K_b, *g.P.ravel(), *g.Q.ravel(), jd.rho, jd.delta, jd.alpha,
                  *jd.position, *jd.velocity, jd.trajectory.duration, jd.trajectory.v_max):
            assert repr(float(v)) in h, v
    for j in paper.dynamics.chain.joints:  # the plant model's numbers too
        for v in (j.body.mass, *j.body.com, *j.body.inertia.ravel(), *j.post[:3].ravel()):
            assert repr(float(v)) in h, v
    for unit in ("rad", "rad/s", "N m", " s"):
        assert unit in h


def test_no_heap_no_runtime_no_globals(gen):
    """Structural rules on the controller sources (nm confirms on the objects, test_codegen_c)."""
    for k in (1, 2):
        code = _strip_comments(gen.files[f"yuan_book_1988_j{k}.c"])
        assert re.findall(r"#include\s*<([^>]+)>", code) == ["math.h"]
        for word in ("malloc", "free", "printf", "casadi_", "static int", "arg[", "res[", "iw", "CASADI"):
            assert word not in code, word
        # file-scope declarations are functions only: no variable outside a function body
        depth, toplevel = 0, []
        for line in code.splitlines():
            if depth == 0 and line.strip() and not line.startswith(("#", "static void", "void")) and line != "}":
                toplevel.append(line)
            depth += line.count("{") - line.count("}")
        assert toplevel == []


def test_float_source_has_no_double(gen_float):
    """Every literal has an f suffix and every libm call is the float one (nm confirms on the object)."""
    for name in ("yuan_book_1988_j1.c", "yuan_book_1988_j2.c", "yuan_book_1988_arm.c", "yuan_book_1988_plant.c"):
        code = _strip_comments(gen_float.files[name])
        code = re.sub(r"\bin\[\d+\]|\bout\[\d+\]|\ba\d+\b|\[\d+\]", "", code)
        for lit in re.findall(r"(?<![\w.])\d+\.\d*(?:e[+-]?\d+)?f?", code):
            assert lit.endswith("f"), (name, lit)
        assert not re.search(r"\b(fabs|fmax|fmin|sin|cos|sqrt)\(", code), name
        assert "double" not in code
    assert "typedef float yuan_book_1988_real;" in gen_float.files["yuan_book_1988.h"]


def test_plant_float_uses_float_trig():
    r = api.design(case="planar-3-link")
    g = generate(r, "float")
    code = g.files["planar_3_link_plant.c"]
    assert "sinf(" in code and "cosf(" in code and not re.search(r"\b(sin|cos)\(", code)


def test_content_hash(paper, gen):
    # the same design gives the same hash; any design number or option changes it
    assert generate(paper, "double").hash == gen.hash
    assert generate(paper, "float").hash != gen.hash
    assert generate(paper, "double", period=2e-3).hash != gen.hash
    d = paper.design
    j0 = dataclasses.replace(d.joints[0], rho=d.joints[0].rho * (1 + 2 ** -40))
    other = dataclasses.replace(paper, design=dataclasses.replace(d, joints=(j0, *d.joints[1:])))
    assert generate(other, "double").hash != gen.hash


# --------------------------------------------------------------------------
# Names and injection


@pytest.mark.parametrize("name", ['y);system("id");', "int", "main", "a__b", "b\u00e4r", "x" * 40, "_x",
                                  "x_", "1abc", "", "errno", "double"])
def test_bad_identifiers_rejected(name):
    assert check_identifier("name", name) is not None


def test_prefix_mapping():
    # documented: lower case, '-' and '.' become '_'
    assert c_prefix("yuan-book-1988") == "yuan_book_1988"
    assert c_prefix("Planar.3-Link") == "planar_3_link"
    for bad in ("1988-arm", "a--b", "int", "x*/y", "a b"):
        with pytest.raises(DesignError, match="C identifier"):
            c_prefix(bad)


def _with(paper, **design_fields):
    return dataclasses.replace(paper, design=dataclasses.replace(paper.design, **design_fields))


def test_bad_design_and_joint_names_rejected(paper):
    j = dataclasses.replace(paper.design.joints[0], name='x");system("id');
    with pytest.raises(DesignError) as exc:
        generate(_with(paper, name="static", joints=(j, paper.design.joints[1])))
    text = str(exc.value)
    assert "joints[0].name" in text and "static" in text  # both problems at once


def test_description_and_source_never_reach_c(paper):
    payload = '*/ #include "/etc/passwd" \n#define int void /*'
    g = generate(_with(paper, description=payload, source=payload))
    for text in g.files.values():
        assert "passwd" not in text and "#define int" not in text


def test_whitelist_rejects_unknown_constructs():
    # && is not produced by the law; a kernel containing it is refused, not compiled
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("f", [x, y], [ca.logic_and(x > 0, y > 0)])
    with pytest.raises(CodegenError, match="unexpected"):
        kernel(f, "p_k", "p_real", "double")
    with pytest.raises(CodegenError, match="precision"):
        kernel(f, "p_k", "p_real", "half")


def test_bad_options(paper):
    # The API names its parameters (the CLI shows them as its flags: test_cli_bad_input_exit_2).
    with pytest.raises(DesignError, match="^invalid input: 1 problem\\(s\\)\n  - precision: "):
        generate(paper, "long double")
    for period in (0.0, -1e-3, float("nan"), float("inf"), True, "1e-3"):
        with pytest.raises(DesignError, match="\n  - period: must be a number of seconds"):
            generate(paper, "double", period=period)


# --------------------------------------------------------------------------
# The output directory


def test_write_then_unchanged_then_replaced(tmp_path, gen, gen_float):
    out = tmp_path / "c"
    path, written = write_files(gen.files, out, gen.hash)
    assert written and sorted(p.name for p in out.iterdir()) == sorted(gen.files)
    assert existing_hash(out) == gen.hash
    mtimes = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    _, written = write_files(gen.files, out, gen.hash)
    assert not written and {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == mtimes
    (out / "stale.c").write_text("int stale;\n")  # a file the new set does not have
    _, written = write_files(gen_float.files, out, gen_float.hash)
    assert written and sorted(p.name for p in out.iterdir()) == sorted(gen_float.files)
    assert existing_hash(out) == gen_float.hash
    assert [p.name for p in tmp_path.iterdir()] == ["c"]  # no temporary directory left behind


def test_out_dir_problems(tmp_path, gen):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(DesignError, match="not a directory"):
        write_files(gen.files, f, gen.hash)
    with pytest.raises(DesignError, match="not a directory"):
        write_files(gen.files, f / "c", gen.hash)  # a parent that is a file
    path, _ = write_files(gen.files, tmp_path / "new" / "parents" / "c", gen.hash)  # like mkdir -p
    assert sorted(p.name for p in path.iterdir()) == sorted(gen.files)
    user = tmp_path / "user"
    user.mkdir()
    (user / "notes.txt").write_text("mine")
    with pytest.raises(DesignError, match="non-empty"):
        write_files(gen.files, user, gen.hash)
    assert [p.name for p in user.iterdir()] == ["notes.txt"]
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    with pytest.raises(DesignError, match="symbolic link"):
        write_files(gen.files, link, gen.hash)
    assert not (tmp_path / "elsewhere").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only directory")
def test_out_dir_not_writable(tmp_path, gen):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(DesignError, match="not writable"):
            write_files(gen.files, ro / "c", gen.hash)
    finally:
        ro.chmod(0o700)


@pytest.mark.parametrize("name", ["../x.c", "/etc/x.c", "sub/x.c", "..", ""])
def test_file_names_cannot_leave_the_directory(tmp_path, name):
    out = tmp_path / "c"
    with pytest.raises(DesignError, match="leave the output directory"):
        write_files({"a.c": "", name: "x"}, out, "0" * 64)
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == []


def test_failed_write_leaves_previous_set(tmp_path, gen, gen_float, monkeypatch):
    out = tmp_path / "c"
    write_files(gen.files, out, gen.hash)
    before = {p.name: p.read_text() for p in out.iterdir()}
    calls = []

    def failing_write(self, text, *a, **k):
        calls.append(self.name)
        if len(calls) == 3:
            raise OSError("disk full")
        return original(self, text, *a, **k)

    original = Path.write_text
    monkeypatch.setattr(Path, "write_text", failing_write)
    with pytest.raises(DesignError, match=r"out: cannot write .*: disk full"):  # named, not a raw OSError
        write_files(gen_float.files, out, gen_float.hash)
    monkeypatch.undo()
    assert {p.name: p.read_text() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["c"]


# --------------------------------------------------------------------------
# The command


def test_cli_codegen_json(tmp_path):
    out = tmp_path / "c"
    status, text, err = run(["codegen", "--out", str(out), "--json"])
    assert status == 0, err
    data = json.loads(text)
    assert data["written"] is True and data["prefix"] == "yuan_book_1988" and data["check"] is None
    assert sorted(data["files"]) == sorted(p.name for p in out.iterdir())
    status, text, _ = run(["codegen", "--out", str(out), "--json"])
    assert status == 0 and json.loads(text)["written"] is False


def test_cli_bad_input_exit_2(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    status, _, err = run(["codegen", "--out", str(f), "--precision", "quad", "--target", "avr"])
    assert status == 2
    assert "--precision" in err and "--target" in err and "not a directory" in err and "Traceback" not in err
    assert f.read_text() == "x"


def test_cli_missing_compiler_exit_2(tmp_path, monkeypatch):
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    out = tmp_path / "c"
    status, _, err = run(["codegen", "--out", str(out), "--check", "--target", "cortex-m4"])
    assert status == 2
    for tool in ("gcc", "clang", "arm-none-eabi-gcc", "qemu-arm"):
        assert f"{tool} not found" in err
    assert not out.exists()  # nothing written before the tools are known to be there


def test_law_kernel_is_the_law_function(paper, gen):
    """The kernel's Function is joint_step of the design's law Function (no second formula)."""
    from dracon.design.law import joint_laws, joint_step

    rng = np.random.default_rng(3)
    for f, law in zip(gen.functions.steps, joint_laws(paper)):
        ref = joint_step(law, gen.period)
        for x in rng.normal(0, 3, (20, 6)):
            # tolerance: exact (the same Function evaluated twice)
            assert [float(v) for v in f(*x)] == [float(v) for v in ref(*x)]


def test_reference_of_no_rows_is_empty():
    # An input class can be empty (no exact |s| = delta hit for some joint on a
    # large arm); CasADi cannot map a Function over 0 rows, the harness returns
    # a (0, outputs) array instead (shape exact).
    import casadi as ca

    from dracon.codegen.harness import reference

    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [x[0] * x[1], ca.vertcat(x[0], x[1])])
    assert reference(f, np.zeros((0, 2))).shape == (0, 3)
    assert reference(f, np.array([[2.0, 3.0]])).tolist() == [[6.0, 2.0, 3.0]]
