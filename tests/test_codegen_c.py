"""The generated C compiled on the host: strict warnings, sanitizers, clang, and the numbers.

References are independent of the generated code: CasADi's evaluation of the
law Function (design/law.py), the trajectory's numpy pieces
(design/trajectory.desired), the Python sampled-data run (cvodes), and the
compilers' and binutils' own output. Each module fixture compiles once.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from dracon import api
from dracon.codegen import generate
from dracon.codegen import harness as hz
from dracon.codegen.build import Build
from dracon.codegen.check import check
from dracon.codegen.reference_run import BackgroundRun, sampled_run
from dracon.design.law import arm_step
from dracon.design.trajectory import desired

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler (gcc) on PATH")

# The warning set of the issue, written out here (not imported from the code under test).
FLAGS = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wfloat-conversion", "-Wdouble-promotion", "-Werror", "-O2",
         "-ffp-contract=off"]
SAN = ["-fsanitize=address,undefined,float-divide-by-zero", "-fno-sanitize-recover=all"]
P = "yuan_book_1988"


def cc(compiler, flags, sources, out, cwd, link=True):
    argv = [compiler, *flags, *([] if link else ["-c"]), *sources, "-o", out, *(["-lm"] if link else [])]
    assert not any(a.startswith("-Wno-") for a in argv)
    p = subprocess.run(argv, cwd=cwd, capture_output=True, text=True)
    assert p.returncode == 0 and p.stderr == "", p.stderr  # no diagnostics at all
    return cwd / out


@pytest.fixture(scope="module")
def paper(paper_design):
    return paper_design  # api.design(case="yuan-book-1988"), once per process (tests/conftest.py)


@pytest.fixture(scope="module")
def builder(paper, tmp_path_factory):
    """precision -> (generated, build dir, harness exe, controller objects), each built once."""
    cache = {}

    def get(precision):
        if precision not in cache:
            gen = generate(paper, precision)
            root = tmp_path_factory.mktemp(f"c_{precision}")
            b = Build(paper, gen, root)
            # Each source compiled once (-fstack-usage only writes the .su files the stack
            # test reads), the harness and the example linked from the same objects.
            objs = [cc("gcc", [*FLAGS, "-fstack-usage"], [s], s[:-2] + ".o", root, link=False)
                    for s in ["harness.c", "main.c", *b.controller, *b.plant]]
            lib = [o.name for o in objs[2:]]
            exe = cc("gcc", FLAGS, ["harness.o", *lib], "harness", root)
            cc("gcc", FLAGS, ["main.o", *lib], "example", root)
            cache[precision] = gen, root, exe, objs[2:2 + len(b.controller)]
        return cache[precision]

    return get


@pytest.fixture(scope="module", params=["double", "float"])
def built(request, builder):
    return builder(request.param)


def tol(gen):
    # tolerances of the issue: relative to the output's scale
    return 1e-12 if gen.precision == "double" else 1e-5


def as_real(gen, X):
    return X.astype(np.float32).astype(np.float64) if gen.precision == "float" else X


def law_cases(paper, gen, seed=0, count=10000):
    rng = np.random.default_rng(seed)
    return [(k, cls, as_real(gen, X)) for k in (1, 2)
            for cls, X in hz.law_inputs(gen.functions.steps[k - 1], paper.joints[k - 1],
                                        paper.design.joints[k - 1], rng, count).items()]


# --------------------------------------------------------------------------
# Compilers


# clang with FLAGS on every generated file (harness and example included), warning-free: the
# "clang strict" check of `codegen --check`, which test_cli_check_passes_on_the_paper (double)
# and tests/test_codegen_cross.py::test_check_target_cortex_m4 (float) run and hold to these
# flags, written out in each test file.


def test_sanitizers_clean_and_equal(paper, built):
    gen, root, exe, _ = built
    srcs = [f"{P}_j1.c", f"{P}_j2.c", f"{P}_arm.c", f"{P}_plant.c"]
    san = cc("gcc", [*FLAGS, *SAN, "-g"], ["harness.c", *srcs], "harness_san", root)
    rows = 0
    for k, _, X in law_cases(paper, gen, seed=5, count=2000):
        Xn = X.copy()
        Xn[::7, k % 6] = np.nan  # NaN and inf must not be undefined behaviour either
        Xn[1::7, (k + 2) % 6] = np.inf
        for Z in (X, Xn):
            # tolerance: exact (the same source, another instrumentation)
            np.testing.assert_array_equal(hz.run_harness(san, "s", k, Z, 2, cwd=root),
                                          hz.run_harness(exe, "s", k, Z, 2, cwd=root))
            rows += len(Z)
    assert rows > 4000
    t = np.linspace(-1, 8, 500)[:, None]
    np.testing.assert_array_equal(hz.run_harness(san, "d", 1, t, 2, cwd=root), hz.run_harness(exe, "d", 1, t, 2, cwd=root))


# --------------------------------------------------------------------------
# Numbers


def rel_err(C, R):
    """max over outputs of max |C - R| / max |R| (the output's scale in the class)."""
    scale = np.max(np.abs(R), axis=0)
    diff = np.max(np.abs(C - R), axis=0)
    assert np.all((scale > 0) | (diff == 0))
    return float(np.max(np.where(scale > 0, diff / np.where(scale > 0, scale, 1), 0)))


def test_back_to_back_law(paper, built):
    # tolerance: 1e-12 (double), 1e-5 (float), max |C - CasADi| / max |CasADi| per output and class
    gen, root, exe, _ = built
    n_rows = 0
    for k, cls, X in law_cases(paper, gen):
        C = hz.run_harness(exe, "s", k, X, 2, cwd=root)
        R = np.hstack([np.asarray(o.full()).T for o in gen.functions.steps[k - 1].map(len(X))(*X.T)])
        assert rel_err(C, R) <= tol(gen), (k, cls)
        n_rows += len(X)
        if cls == "s_zero":  # x_m = x exactly: s = 0 and psi = 0 exactly
            assert np.all(C[:, 1] == 0) and np.all(C[:, 2] == 0)
        if cls == "s_delta" and gen.precision == "double":  # |s| = delta exactly: |psi| = rho (to rounding)
            assert len(X) > 100 and np.all(np.abs(C[:, 1]) == paper.design.joints[k - 1].delta)
            assert np.allclose(np.abs(C[:, 2]), paper.design.joints[k - 1].rho, rtol=1e-12, atol=0)
        if cls == "huge":  # far outside the layer psi = rho sign(s)
            out = np.abs(C[:, 1]) > 10 * paper.design.joints[k - 1].delta
            assert out.sum() > 1000
            assert np.allclose(C[out, 2], paper.design.joints[k - 1].rho * np.sign(C[out, 1]), rtol=tol(gen), atol=0)
    assert n_rows >= 2 * 10000 - 2


# u reads every input; s and psi read the errors; w_next reads the errors and w.
DEPENDS = {"u": "q dq qm dqm r w", "s": "q dq qm dqm", "psi": "q dq qm dqm", "w_next": "q dq qm dqm w"}


def test_nan_gives_documented_result(paper, built):
    # exact: a NaN input makes NaN exactly the outputs that read it (documented in the header)
    gen, root, exe, _ = built
    assert "a NaN input gives NaN in every output that depends on it" in gen.files[f"{P}.h"]
    names = ("q", "dq", "qm", "dqm", "r", "w")
    X0 = law_cases(paper, gen, seed=2, count=200)[0][2]
    base = hz.run_harness(exe, "s", 1, X0, 2, cwd=root)
    for j, name in enumerate(names):
        X = X0.copy()
        X[:, j] = np.nan
        C = hz.run_harness(exe, "s", 1, X, 2, cwd=root)
        for o, out in enumerate(("u", "s", "psi", "w_next")):
            if name in DEPENDS[out].split():
                assert np.all(np.isnan(C[:, o])), (name, out)
            else:
                np.testing.assert_array_equal(C[:, o], base[:, o])


def test_trajectory_matches_numpy_pieces(paper, built):
    # tolerance: 1e-12 (double) / 1e-5 (float) of each signal's scale; float times
    # keep 1e-5 s away from the breakpoints (a float t may round onto the other piece)
    gen, root, exe, _ = built
    t = np.concatenate([np.linspace(-0.5, 7.0, 3001), [0.0, 1.25, 3.75, 5.0]])
    if gen.precision == "float":
        t = as_real(gen, t[np.min(np.abs(t[:, None] - np.array([0.0, 1.25, 3.75, 5.0])), axis=1) > 1e-5])
    qd, dqd, ddqd = desired([j.trajectory for j in paper.design.joints], t)
    for k in (1, 2):
        ref = paper.joints[k - 1].reference
        R = np.column_stack([qd[:, k - 1], dqd[:, k - 1],
                             ref.reference_input(qd[:, k - 1], dqd[:, k - 1], ddqd[:, k - 1])])
        C = hz.run_harness(exe, "d", k, t[:, None], 2, cwd=root)
        assert rel_err(C, R) <= tol(gen) * 10, k  # Horner vs powers: a few ulps of the scale


def test_plant_matches_fd(paper, built):
    # tolerance: 1e-12 (double), 1e-4 (float: the 2x2 solve of M, cond(M) ~ 50)
    gen, root, exe, _ = built
    X = as_real(gen, hz.plant_inputs(paper.design, np.random.default_rng(4), 2000))
    C = hz.run_harness(exe, "f", 0, X, 2, cwd=root)
    R = np.asarray(paper.dynamics.fd.map(len(X))(X[:, :2].T, X[:, 2:4].T, X[:, 4:].T).full()).T
    assert rel_err(C, R) <= (1e-12 if gen.precision == "double" else 1e-4)


def test_arm_is_decentralized(paper, built):
    """The C arm's observed dependencies equal the sparsity of the law's arm Function."""
    gen, root, exe, _ = built
    F = arm_step(paper, gen.period)
    # tau and w_next against q, dq, w: the structural pattern of design/law.py's arm step
    want = np.zeros((4, 6), bool)
    for o, out in ((0, "u"), (1, "w_next")):
        for c, inp in ((0, "q"), (1, "dq"), (2, "w")):
            sp = np.array(ca.DM(F.sparsity_jac(F.index_in(inp), F.index_out(out)), 1).full()) != 0
            want[2 * o:2 * o + 2, 2 * c:2 * c + 2] = sp
    assert not want[0:2, 0:2][~np.eye(2, dtype=bool)].any()  # block diagonal
    rng = np.random.default_rng(6)
    X = as_real(gen, np.column_stack([rng.uniform(0, 1.5, (30, 2)), rng.uniform(-0.4, 0.4, (30, 2)),
                                      rng.uniform(0, 6, 30), rng.normal(0, 5, (30, 2))]))
    Y0 = hz.run_harness(exe, "a", 0, X, 2, cwd=root)
    seen = np.zeros((4, 6), bool)
    for c, col in enumerate((0, 1, 2, 3, 5, 6)):  # q1 q2 dq1 dq2 w1 w2 (column 4 is t)
        Xp = X.copy()
        Xp[:, col] += 0.01 * (1 + np.abs(Xp[:, col]))
        seen[:, c] = np.any(hz.run_harness(exe, "a", 0, Xp, 2, cwd=root) != Y0, axis=0)
    np.testing.assert_array_equal(seen, want)


def test_software_in_the_loop(paper, builder):
    # tolerance: 1e-9 of each signal's scale (double build); the reference runs cvodes at rtol 1e-14
    gen, root, _, _ = builder("double")
    out = subprocess.run([root / "example", "--trace"], capture_output=True, text=True, check=True).stdout
    T = np.array([[float(v) for v in line.split()] for line in out.splitlines()])
    ref = sampled_run(paper, gen.period, gen.t_end)
    assert T.shape == (len(ref.t), 9)
    np.testing.assert_array_equal(T[:, 0], ref.t)
    for j, sig in enumerate((ref.q, ref.dq, ref.w, ref.tau)):
        C = T[:, 1 + 2 * j:3 + 2 * j]
        assert np.max(np.abs(C - sig)) <= 1e-9 * np.max(np.abs(sig)), j
    # and the summary the example prints is the same tracking error
    summary = subprocess.run([root / "example"], capture_output=True, text=True, check=True).stdout
    qd = desired([j.trajectory for j in paper.design.joints], ref.t)[0]
    for k in (1, 2):
        m = re.search(rf"joint {k}: max \|q_d - q\| = (\S+) rad", summary)
        assert float(m.group(1)) == pytest.approx(np.max(np.abs(qd[:, k - 1] - ref.q[:, k - 1])), rel=1e-6)


def test_background_reference_run_is_the_in_process_run(paper):
    # tolerance: exact; the forked process runs the same code on the same inputs
    gen = generate(paper, "double")
    t_end = min(gen.t_end, 0.5)  # a prefix of the run is enough to compare, and cheap
    bg = BackgroundRun(paper, gen.period, t_end)
    ref = sampled_run(paper, gen.period, t_end)
    got = bg.result()
    for sig in ("t", "q", "dq", "w", "tau"):
        np.testing.assert_array_equal(getattr(got, sig), getattr(ref, sig), sig)
    assert bg.result() is got  # taken once


def test_background_reference_run_raises_the_run_s_error(paper):
    gen = generate(paper, "double")
    bg = BackgroundRun(paper, -1.0, 0.5)  # a negative period: sampled_run itself fails
    with pytest.raises(Exception) as in_process:
        sampled_run(paper, -1.0, 0.5)
    with pytest.raises(type(in_process.value)):
        bg.result()
    BackgroundRun(paper, gen.period, 0.5).close()  # stopping an untaken run returns


# --------------------------------------------------------------------------
# Objects


def nm(*args):
    return subprocess.run(["nm", *map(str, args)], capture_output=True, text=True, check=True).stdout


def test_objects_symbols(built):
    gen, root, _, objs = built
    libm = {"fmax", "fabs"} if gen.precision == "double" else {"fmaxf", "fabsf"}
    for o in objs:
        for line in nm("--defined-only", o).splitlines():
            typ, name = line.split()[1:]
            assert typ not in "DdBbCGgSs", (o.name, line)  # no writable data: no mutable globals
            if typ.isupper():
                assert name.startswith(P + "_"), name
        undefined = set(nm("-u", o).split()) - {"U"}
        assert {u for u in undefined if not u.startswith(P + "_")} <= libm, undefined
        assert not undefined & {"malloc", "free", "calloc", "printf", "abort", "memcpy"}


def test_stack_is_static_and_small(built):
    gen, root, _, objs = built
    for o in objs:
        for line in (root / (o.stem + ".su")).read_text().splitlines():
            _, size, kind = line.rsplit(None, 2) if "\t" not in line else line.split("\t")
            assert kind.strip() == "static" and int(size) <= 256, line


def test_float_objects_have_no_double(builder):
    gen, root, _, objs = builder("float")
    for o in objs:
        assert not set(nm("-u", o).split()) & {"fabs", "fmax", "sin", "cos", "sqrt", "__extendsfdf2"}
        dis = subprocess.run(["objdump", "-d", o], capture_output=True, text=True, check=True).stdout
        assert not re.search(r"\b(cvtss2sd|cvtsd2ss|addsd|subsd|mulsd|divsd|maxsd|comisd|ucomisd)\b", dis)


def test_two_designs_link_into_one_program(paper, planar3_design, tmp_path):
    a = generate(paper)
    b = generate(planar3_design, "float")
    for g in (a, b):
        for name, text in g.files.items():
            if name.endswith((".c", ".h")) and name != "main.c":
                (tmp_path / name).write_text(text)
    (tmp_path / "both.c").write_text(
        '#include "yuan_book_1988.h"\n#include "planar_3_link.h"\n#include <stdio.h>\n'
        "int main(void) {\n  yuan_book_1988_arm a; planar_3_link_arm b;\n"
        "  double q[2] = {0.1, 0.2}, dq[2] = {0, 0}, tau[2];\n  float qf[3] = {0, 0, 0}, dqf[3] = {0, 0, 0}, tf[3];\n"
        "  yuan_book_1988_arm_init(&a); planar_3_link_arm_init(&b);\n"
        "  yuan_book_1988_arm_step(&a, q, dq, 0.5, tau); planar_3_link_arm_step(&b, qf, dqf, 0.5f, tf);\n"
        '  printf("%.17g %.9g\\n", tau[0], (double)tf[0]);\n  return 0;\n}\n')
    srcs = ["both.c"] + [n for g in (a, b) for n in g.files if n.endswith(".c") and n != "main.c"
                         and "plant" not in n]
    exe = cc("gcc", FLAGS, srcs, "both", tmp_path)
    t0, t1 = (float(v) for v in subprocess.run([exe], capture_output=True, text=True, check=True).stdout.split())
    # tolerance: 1e-12 / 1e-6 relative, against CasADi's evaluation of the law
    ya = a.functions.steps[0](0.1, 0.0, *(float(v) for v in a.functions.desired[0](0.5)[:2]),
                              float(a.functions.desired[0](0.5)[2]), 0.0)
    assert t0 == pytest.approx(float(ya[0]), rel=1e-12)
    yb = b.functions.steps[0](0.0, 0.0, *(float(v) for v in b.functions.desired[0](0.5)[:2]),
                              float(b.functions.desired[0](0.5)[2]), 0.0)
    assert t1 == pytest.approx(float(yb[0]), rel=1e-5, abs=1e-5)


# --------------------------------------------------------------------------
# The --check command


def test_cli_check_passes_on_the_paper(tmp_path, capsys):
    from dracon.cli import main

    status = main(["codegen", "--out", str(tmp_path / "c"), "--check", "--json"])
    data = json.loads(capsys.readouterr().out)
    assert status == 0 and data["passed"] is True
    by = {c["name"]: c for c in data["check"]["checks"]}
    assert {"gcc strict", "clang strict", "decentralized", "symbols (nm)"} <= set(by)
    assert all(c["passed"] for c in data["check"]["checks"])
    # Both compilers with the warning set (FLAGS above, not the code's own list), no -Wno-*:
    # every generated file, the harness and the example, and no diagnostics at all.
    for compiler in ("gcc", "clang"):
        assert by[f"{compiler} strict"]["detail"] == f"{compiler} {' '.join(FLAGS)}: no diagnostics"


def test_loop_check_undecided_when_the_python_run_chatters(planar3_design):
    """planar-3-link at h = 1 ms chatters: its Python run changes by O(1) with the cvodes tolerance,
    so the loop check must not pass (it says why) while every arithmetic check passes."""
    r = planar3_design  # api.design(case="planar-3-link"), once per process (tests/conftest.py)
    rep = check(r, generate(r), count=1000)
    by = {c.name: c for c in rep.checks}
    sil = by["software in the loop (example vs Python sampled run)"]
    assert not sil.passed and sil.detail.startswith("UNDECIDED")
    assert all(c.passed for c in rep.checks if c is not sil)


def test_compile_cache_gives_the_compilers_own_files(tmp_path, monkeypatch):
    """A compile repeated on the same bytes writes what the compiler wrote (the .su file too); a
    changed header compiles again; a compile with a diagnostic is never kept."""
    from dracon.codegen.emit import CodegenError
    from dracon.codegen.toolchain import COMPILE_CACHE, compile_c

    token = os.urandom(8).hex()  # sources no earlier compile of this process has seen

    def tree(name, header="#define K 2.0\n", body="double f(double x) { return K * x; }\n"):
        d = tmp_path / name
        d.mkdir()
        (d / "k.h").write_text(f"/* {token} */\n" + header)
        (d / "f.c").write_text('#include "k.h"\n' + body)
        return d

    flags = [*FLAGS, "-fstack-usage"]
    runs = []
    for name, header, cache in (("a", "#define K 2.0\n", True), ("b", "#define K 2.0\n", True),
                                ("c", "#define K 3.0\n", True), ("fresh", "#define K 2.0\n", False)):
        before = COMPILE_CACHE.hits
        d = tree(name, header)
        obj = compile_c("gcc", flags, ["f.c"], "f.o", cwd=d, cache=cache)
        runs.append((COMPILE_CACHE.hits - before, obj.read_bytes(), (d / "f.su").read_text()))
    assert [r[0] for r in runs] == [0, 1, 0, 0]  # b is a's inputs again; c has another header
    assert runs[1][1:] == runs[3][1:]  # the kept files are the compiler's: as a compile without the cache
    assert runs[2][1] != runs[0][1]
    monkeypatch.setenv("DRACON_COMPILE_CACHE", "0")
    before = COMPILE_CACHE.hits
    compile_c("gcc", flags, ["f.c"], "f2.o", cwd=tree("off"), cache=True)
    assert COMPILE_CACHE.hits == before  # turned off
    monkeypatch.delenv("DRACON_COMPILE_CACHE")
    for name in ("w1", "w2"):  # -Wfloat-conversion: an error under -Werror, each time
        with pytest.raises(CodegenError, match="float-conversion"):
            compile_c("gcc", FLAGS, ["f.c"], "f.o", cwd=tree(name, body="float g(double x) { return x; }\n"),
                      cache=True)


def test_compile_cache_directory_gives_another_process_the_compilers_files(tmp_path, monkeypatch):
    """With DRACON_COMPILE_CACHE_DIR a compile kept by one process is found by another (a cache that
    has seen nothing, as in a fresh process): the compiler's own bytes; a damaged entry is a miss."""
    from dracon.codegen.toolchain import CompileCache, compile_c

    monkeypatch.setenv("DRACON_COMPILE_CACHE_DIR", str(tmp_path / "shared"))
    token = os.urandom(8).hex()  # sources no earlier compile has seen
    dirs = []
    for name in ("first", "other", "fresh"):
        d = tmp_path / name
        d.mkdir()
        (d / "f.c").write_text(f"/* {token} */\ndouble f(double x) {{ return 2.0 * x; }}\n")
        dirs.append(d)
    first, other, fresh = dirs
    compile_c("gcc", FLAGS, ["f.c"], "f.o", cwd=first, cache=True)  # kept, and written to the directory
    argv = ["gcc", *FLAGS, "-c", "f.c", "-o", "f.o"]
    key = CompileCache.key(argv, other)
    assert key == CompileCache.key(argv, first)
    assert CompileCache().restore(key, other)  # nothing in memory: read from the directory
    compile_c("gcc", FLAGS, ["f.c"], "f.o", cwd=fresh, cache=False)
    assert (other / "f.o").read_bytes() == (fresh / "f.o").read_bytes() == (first / "f.o").read_bytes()
    (entry,) = (tmp_path / "shared").glob("*.entry")
    entry.write_bytes(entry.read_bytes()[:-1])  # truncated: not used
    assert not CompileCache().restore(key, tmp_path)


def test_check_catches_a_planted_fault(paper):
    # After test_cli_check_passes_on_the_paper in this process, only the planted file and the
    # programs linking it are compiled again (COMPILE_CACHE, checked above).
    gen = generate(paper)
    name = f"{P}_j1.c"
    assert gen.files[name].count("a3=5.;") == 1  # delta = 5 in joint 1's kernel
    bad = dataclasses.replace(gen, files={**gen.files, name: gen.files[name].replace("a3=5.;", "a3=5.000001;")})
    rep = check(paper, bad, count=1000, loop=False)
    by = {c.name: c for c in rep.checks}
    assert not rep.passed and not by["back-to-back law (gcc vs CasADi)"].passed
    assert by["back-to-back plant (gcc vs CasADi)"].passed


def _write(paper, tmp_path):
    gen = generate(paper)
    for name, text in gen.files.items():
        (tmp_path / name).write_text(text)


@pytest.mark.skipif(shutil.which("make") is None, reason="make not on PATH")
def test_makefile_builds_the_example(paper, tmp_path):
    """The shipped Makefile works as it is (the user's compiler, its default flags)."""
    _write(paper, tmp_path)
    subprocess.run(["make", "-s", "CC=gcc"], cwd=tmp_path, check=True, capture_output=True)
    out = subprocess.run([tmp_path / "example"], capture_output=True, text=True, check=True).stdout
    assert out.count("max |q_d - q|") == 2
    assert (tmp_path / f"lib{P}.a").is_file()


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not on PATH")
def test_cmake_builds_the_example(paper, tmp_path):
    _write(paper, tmp_path)
    build = tmp_path / "cmake-build"
    subprocess.run(["cmake", "-S", tmp_path, "-B", build, "-DCMAKE_C_COMPILER=gcc"], check=True, capture_output=True)
    subprocess.run(["cmake", "--build", build], check=True, capture_output=True)
    out = subprocess.run([build / f"{P}_example"], capture_output=True, text=True, check=True).stdout
    assert out.count("max |q_d - q|") == 2


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not on PATH")
def test_valgrind_clean(paper, builder):
    # memcheck: no invalid read/write or uninitialised value in the step, trajectory, plant or arm
    gen, root, exe, _ = builder("double")
    rng = np.random.default_rng(9)
    X = hz.law_inputs(gen.functions.steps[0], paper.joints[0], paper.design.joints[0], rng, 300)["typical"]
    X[::5, 2] = np.nan
    arm = np.column_stack([rng.uniform(0, 1.5, (50, 4)), rng.uniform(0, 6, 50), rng.normal(0, 5, (50, 2))])
    for mode, Z in (("s", X), ("d", np.linspace(-1, 7, 50)[:, None]), ("f", hz.plant_inputs(paper.design, rng, 50)),
                    ("a", arm)):
        p = subprocess.run(["valgrind", "-q", "--error-exitcode=9", exe, mode, "1"], input=Z.tobytes(),
                           capture_output=True)
        assert p.returncode == 0 and p.stderr == b"", p.stderr.decode()[-2000:]


def test_loop_check_passes_on_a_design_with_a_quantizing_drive(tmp_path):
    """The example reads its plant's true state, so a ``[drive]`` table (a hardware encoder, a
    finite-difference velocity, a sample of delay) must not make the loop check fail or be
    undecided: the reference run reads the true state too. Before that, this design's Python run
    quantized q and the example did not, and the two loops differed by O(1) relative. A one-joint
    arm also checks the harness's buffers (they were sized 2N, 3N+1: too small for N = 1, which
    gcc's -Warray-bounds caught)."""
    src = (Path(__file__).parent / "data" / "pendulum-move.toml").read_text()
    src += '\n[drive]\nencoder_counts = 4096\nvelocity = "difference"\ndelay = 1\n'
    f = tmp_path / "pendulum-drive.toml"
    f.write_text(src)
    r = api.design(f)
    rep = check(r, generate(r), count=200)
    sil = {c.name: c for c in rep.checks}["software in the loop (example vs Python sampled run)"]
    # tolerance: SIL_TOLERANCE (1e-9 relative), as for every design
    assert sil.passed, sil.detail


def test_loop_check_undecided_when_the_python_run_fails(tmp_path, monkeypatch):
    """A design whose sampled loop diverges at its period (puma560-nomotor at 1 ms: cvodes runs out of
    steps) has no reference run: the loop check says so (it ended the whole --check with that
    error), and every other check still runs. The same pendulum as above (its compiles are cached),
    its reference made to fail."""
    from dracon.simulate import SimulationError

    def fails(self):
        raise SimulationError("sampled-data run (h = 0.001 s) failed: cvodes returned CV_TOO_MUCH_WORK")

    src = (Path(__file__).parent / "data" / "pendulum-move.toml").read_text()
    f = tmp_path / "pendulum-drive.toml"
    f.write_text(src + '\n[drive]\nencoder_counts = 4096\nvelocity = "difference"\ndelay = 1\n')
    r = api.design(f)
    monkeypatch.setattr(BackgroundRun, "result", fails)
    rep = check(r, generate(r), count=200)
    by = {c.name: c for c in rep.checks}
    sil = by.pop("software in the loop (example vs Python sampled run)")
    assert not sil.passed and sil.detail.startswith("UNDECIDED: the Python sampled-data run, the reference, fails (")
    assert "CV_TOO_MUCH_WORK" in sil.detail and by and all(c.passed for c in by.values())
