"""The generated C for a Cortex-M4F (arm-none-eabi) and for armhf under qemu-arm.

Skipped only when the cross tools are absent (CI installs them, .ci/run).
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from dracon.codegen import generate
from dracon.codegen import harness as hz
from dracon.codegen.build import Build

TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-nm", "arm-none-eabi-size", "arm-linux-gnueabihf-gcc", "qemu-arm", "gcc")
pytestmark = pytest.mark.skipif(any(shutil.which(t) is None for t in TOOLS),
                                reason=f"cross tools missing: {[t for t in TOOLS if shutil.which(t) is None]}")

STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wfloat-conversion", "-Wdouble-promotion", "-Werror", "-O2"]
M4 = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
P = "yuan_book_1988"


def sh(*argv, cwd=None):
    p = subprocess.run([str(a) for a in argv], cwd=cwd, capture_output=True, text=True)
    assert p.returncode == 0 and p.stderr == "", p.stderr  # warning-free
    return p.stdout


@pytest.fixture(scope="module")
def paper(paper_design):
    return paper_design  # api.design(case="yuan-book-1988"), once per process (tests/conftest.py)


@pytest.fixture(scope="module", params=["float", "double"])
def m4(request, paper, tmp_path_factory):
    gen = generate(paper, request.param)
    root = tmp_path_factory.mktemp(f"m4_{request.param}")
    b = Build(paper, gen, root)
    objs = {}
    for src in b.controller:
        sh("arm-none-eabi-gcc", *STRICT, *M4, "-ffunction-sections", "-c", src, "-o", src[:-2] + ".o", cwd=root)
        objs[src] = root / (src[:-2] + ".o")
    return gen, b, objs


def undefined(obj):
    return set(sh("arm-none-eabi-nm", "-u", obj).split()) - {"U"}


def test_float_object_has_no_double(m4):
    gen, _, objs = m4
    for o in objs.values():
        u = {s for s in undefined(o) if not s.startswith(P + "_")}
        if gen.precision == "float":
            assert u <= {"fmaxf", "fabsf"}, u  # no __aeabi_f2d, __aeabi_d2f, __aeabi_d*, double libm
        elif "_j" in o.name:
            # positive control: the double build does need soft-double helpers, and nm shows them
            assert any(s.startswith("__aeabi_d") for s in u) and "fmax" in u


def test_flash_and_ram_per_joint(m4):
    gen, _, objs = m4
    for src, o in objs.items():
        text, data, bss = (int(v) for v in sh("arm-none-eabi-size", o).splitlines()[1].split()[:3])
        assert data + bss == 0  # no RAM: the state is the caller's
        if gen.precision == "float" and "_j" in src:
            sizes = {line.split()[3]: int(line.split()[1], 16)
                     for line in sh("arm-none-eabi-nm", "-S", "--defined-only", o).splitlines()
                     if len(line.split()) == 4}
            step = sizes[f"{P}_{src.split('_')[-1][:-2]}_step"]
            assert step <= 1024 and text <= 2048, (step, text)  # the 1 KB a joint step


def test_armhf_under_qemu_equals_host(paper, tmp_path):
    # tolerance: exact, bit for bit (only correctly rounded operations; -ffp-contract=off on both).
    # Double here; the float build's law, trajectory and plant under qemu-arm are the check
    # "armhf under qemu-arm equals host" that test_check_target_cortex_m4 requires to pass.
    gen = generate(paper, "double")
    b = Build(paper, gen, tmp_path)
    srcs = ["harness.c", *b.controller, *b.plant]
    sh("arm-linux-gnueabihf-gcc", *STRICT, "-ffp-contract=off", "-static", *srcs, "-o", "h_arm", "-lm", cwd=b.root)
    sh("gcc", *STRICT, "-ffp-contract=off", *srcs, "-o", "h_host", "-lm", cwd=b.root)
    rng = np.random.default_rng(8)
    for k in (1, 2):
        for X in hz.law_inputs(gen.functions.steps[k - 1], paper.joints[k - 1], paper.design.joints[k - 1],
                               rng, 2000).values():
            A = hz.run_harness(b.root / "h_arm", "s", k, X, 2, emulator="qemu-arm", cwd=b.root)
            H = hz.run_harness(b.root / "h_host", "s", k, X, 2, cwd=b.root)
            np.testing.assert_array_equal(A, H)


def test_check_target_cortex_m4(paper):
    from dracon.codegen.check import check

    rep = check(paper, generate(paper, "float"), "cortex-m4", count=1000, loop=False)
    by = {c.name: c for c in rep.checks}
    assert rep.passed, rep.summary()
    assert by["armhf under qemu-arm equals host"].passed
    # The float build with both host compilers and the warning set (written out above),
    # every file included (tests/test_codegen_c.py's test_cli_check_passes_on_the_paper: double).
    for compiler in ("gcc", "clang"):
        assert by[f"{compiler} strict"].detail == f"{compiler} {' '.join([*STRICT, '-ffp-contract=off'])}: no diagnostics"
    assert by["cortex-m4 flash per joint step"].value <= 1024
    assert {s["file"] for s in rep.sizes} == {f"{P}_j1.c", f"{P}_j2.c", f"{P}_arm.c"}
    assert all(s["ram"] == 0 for s in rep.sizes)
