"""The ``dracon`` command line (dracon/cli.py), run in-process through
``main(argv)`` plus a few subprocess runs (the console script, ``python -m
dracon``, Ctrl-C).

Exit status: 0 success, 1 no passing result, 2 bad input with every problem
on stderr (or as JSON with --json) and no traceback, 3 internal error, 130
interrupted. The paper's numbers (docs/method.md s.7) are checked against
independent computations, never against the code's own output.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from dracon.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "yuan-book-1988.toml"


def run(argv):
    """(status, stdout, stderr) of ``main(argv)`` (usable outside capsys)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    return status, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def design_json():
    """`dracon design --json` on the default case, run once for the module."""
    status, out, err = run(["design", "--json"])
    assert status == 0, err
    return json.loads(out)


# --------------------------------------------------------------------------
# cases


def test_cases_lists_the_papers_case(capsys):
    assert main(["cases"]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    lines = out.splitlines()
    assert any(line.split()[0] == "yuan-book-1988" for line in lines)
    assert "Yuan & Book" in out


def test_cases_json(capsys):
    assert main(["cases", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    names = [c["name"] for c in data["cases"]]
    assert "yuan-book-1988" in names
    assert all(isinstance(c["description"], str) for c in data["cases"])


# --------------------------------------------------------------------------
# design --json: structure


def _strict_json_number(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def test_design_json_structure(design_json):
    d = design_json
    for key in ("case", "joints", "inertia_eigenvalues", "matching", "beta_optimal", "findings"):
        assert key in d, key
    assert d["case"] == "yuan-book-1988"
    assert len(d["joints"]) == 2
    for j in d["joints"]:
        for key in ("name", "beta", "K_x", "K_b", "A_m", "Q", "P", "lyapunov_residual"):
            assert key in j, key
        assert isinstance(j["name"], str)
        assert _strict_json_number(j["beta"]) and _strict_json_number(j["K_b"])
        assert _strict_json_number(j["lyapunov_residual"])
        assert len(j["K_x"]) == 2 and all(map(_strict_json_number, j["K_x"]))
        for m in ("A_m", "Q", "P"):
            assert np.array(j[m], dtype=float).shape == (2, 2)
    assert [j["name"] for j in d["joints"]] == ["shoulder", "elbow"]
    ie = d["inertia_eigenvalues"]
    for key in ("min", "max", "argmin", "argmax"):
        assert key in ie, key
    assert len(ie["argmin"]) == 2 and len(ie["argmax"]) == 2
    assert {"norm_E_sup", "satisfied"} <= d["matching"].keys()
    assert isinstance(d["matching"]["satisfied"], bool)
    assert {"scalar", "diagonal"} <= d["beta_optimal"].keys()
    assert len(d["beta_optimal"]["diagonal"]) == 2
    assert isinstance(d["findings"], list) and d["findings"]
    for f in d["findings"]:
        assert isinstance(f["code"], str) and f["code"]
        assert isinstance(f["message"], str) and f["message"]


# --------------------------------------------------------------------------
# design --json: the paper's numbers, checked independently


def test_paper_gains(design_json):
    # docs/method.md s.7: a_m1 = -1, a_m2 = -2, beta_m = 1, beta = 0.001 -> K_x = [-1000, -2000], K_b = 1000.
    for j in design_json["joints"]:
        assert j["beta"] == pytest.approx(0.001, rel=1e-15)
        np.testing.assert_allclose(j["K_x"], [-1000.0, -2000.0], rtol=1e-12)
        assert j["K_b"] == pytest.approx(1000.0, rel=1e-12)
        np.testing.assert_array_equal(j["A_m"], [[0.0, 1.0], [-1.0, -2.0]])
        np.testing.assert_array_equal(j["Q"], [[2.0, 0.0], [0.0, 2.0]])


def test_paper_P_by_independent_lyapunov_solve(design_json):
    A = np.array([[0.0, 1.0], [-1.0, -2.0]])
    Q = 2.0 * np.eye(2)
    # scipy solves a X + X a^H = q, so A^T P + P A = -Q is (a, q) = (A^T, -Q) (RELIABILITY.md).
    P_ref = scipy.linalg.solve_continuous_lyapunov(A.T, -Q)
    np.testing.assert_allclose(A.T @ P_ref + P_ref @ A, -Q, atol=1e-13)
    np.testing.assert_allclose(P_ref, [[3.0, 1.0], [1.0, 1.0]], atol=1e-13)  # by hand, too
    for j in design_json["joints"]:
        P = np.array(j["P"])
        np.testing.assert_allclose(P, P_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(P, P.T, atol=1e-15)
        np.linalg.cholesky(P)  # P > 0
        res = np.linalg.norm(A.T @ P + P @ A + Q) / np.linalg.norm(Q)
        assert res <= 1e-10 and j["lyapunov_residual"] <= 1e-10


def test_papers_stated_P_is_flagged(design_json):
    # The paper's P (4-1) = [[1.5, .5], [.5, .5]] solves (3-4) for Q = I, not the stated Q = 2I.
    A = np.array([[0.0, 1.0], [-1.0, -2.0]])
    P_paper = np.array([[1.5, 0.5], [0.5, 0.5]])
    np.testing.assert_allclose(-(A.T @ P_paper + P_paper @ A), np.eye(2), atol=1e-15)
    codes = [f["code"] for f in design_json["findings"]]
    assert "P-differs" in codes
    assert "K_x-differs" not in codes and "K_b-differs" not in codes


def _yuan_M(q2):
    """Closed-form M(q2) of the two-link arm under the model's stated assumptions:
    3 m links, 12 and 13 kg uniform rods (inertia m l^2 / 12 about the centre),
    20 kg at the elbow, 30 kg at the tip, relative joint angles."""
    l1 = l2 = 3.0
    m1, m2, p1, p2 = 12.0, 13.0, 20.0, 30.0
    a1 = m1 * l1**2 / 12 + m1 * (l1 / 2) ** 2 + p1 * l1**2  # body 1 about joint 1
    J2 = m2 * l2**2 / 12 + m2 * (l2 / 2) ** 2 + p2 * l2**2  # body 2 about joint 2
    s2 = m2 * l2 / 2 + p2 * l2  # first moment of body 2 about joint 2
    c = np.cos(q2)
    m11 = a1 + J2 + (m2 + p2) * l1**2 + 2 * l1 * s2 * c
    m12 = J2 + l1 * s2 * c
    return np.array([[m11, m12], [m12, J2]])


def test_inertia_eigenvalues_against_closed_form(design_json):
    q2 = np.linspace(-0.1, 1.6, 4001)  # the position box of joint 2; M does not depend on q1
    ev = np.array([np.linalg.eigvalsh(_yuan_M(x)) for x in q2])
    lo, hi = ev[:, 0].min(), ev[:, 1].max()
    ie = design_json["inertia_eigenvalues"]
    assert ie["min"] == pytest.approx(lo, rel=1e-6)
    assert ie["max"] == pytest.approx(hi, rel=1e-6)
    assert ie["min"] <= lo * (1 + 1e-9) and ie["max"] >= hi * (1 - 1e-9)  # optimizer beats the grid
    for arg, k in (("argmin", 0), ("argmax", 1)):
        q = np.array(ie[arg])
        assert np.all(q >= -0.1 - 1e-12) and np.all(q <= 1.6 + 1e-12)
        assert np.linalg.eigvalsh(_yuan_M(q[1]))[k] == pytest.approx(ie["min" if k == 0 else "max"], rel=1e-9)
    # The paper states [37.6, 1805.4]: more than 1 % away, so it must be a finding.
    assert abs(lo - 37.6) / 37.6 > 0.01
    assert "inertia-eigenvalues-differ" in [f["code"] for f in design_json["findings"]]


def test_matching_condition_against_closed_form(design_json):
    # E = beta^-1 M^-1 - I (docs/method.md s.2); for equal beta its 2-norm is max |1/(beta lambda) - 1|.
    q2 = np.linspace(-0.1, 1.6, 4001)
    ev = np.array([np.linalg.eigvalsh(_yuan_M(x)) for x in q2])
    lo, hi = ev[:, 0].min(), ev[:, 1].max()
    beta = 0.001
    sup_E = max(abs(1 / (beta * lo) - 1), abs(1 / (beta * hi) - 1))
    m = design_json["matching"]
    assert m["norm_E_sup"] == pytest.approx(sup_E, rel=1e-6)
    assert sup_E > 1 and m["satisfied"] is False
    assert "matching-violated" in [f["code"] for f in design_json["findings"]]
    # Optimal equal beta = (1/lambda_min + 1/lambda_max) / 2 (docs/method.md s.2).
    b_opt = (1 / lo + 1 / hi) / 2
    bo = design_json["beta_optimal"]
    assert bo["scalar"] == pytest.approx(b_opt, rel=1e-6)
    k = hi / lo
    assert bo["scalar_norm_E_sup"] == pytest.approx((k - 1) / (k + 1), rel=1e-6)
    assert bo["diagonal_norm_E_sup"] <= bo["scalar_norm_E_sup"] * (1 + 1e-9)


def test_design_json_is_strict_json(design_json):
    # allow_nan=False on output: re-serializing must not need NaN/Infinity.
    json.dumps(design_json, allow_nan=False)


# --------------------------------------------------------------------------
# design from a file


def test_design_example_file_text_summary(capsys):
    assert main(["design", str(EXAMPLE)]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    assert "yuan-book-1988" in out
    assert "joint shoulder" in out and "joint elbow" in out
    assert "P-differs" in out and "matching-violated" in out


def test_design_of_custom_valid_file_runs_no_code(tmp_path, capsys):
    marker = tmp_path / "PWNED_x"
    payload = f"__import__('os').system('touch {marker}')"
    text = EXAMPLE.read_text(encoding="utf-8")
    text = text.replace('description = "Two-link arm of Yuan & Book (ACC 1988), Section IV, as published"',
                        f'description = "{payload}"')
    text = text.replace('source = "Yuan & Book 1988, Sec. IV"', f'source = "{payload}"')
    assert text.count(payload) == 2
    p = tmp_path / "payload.toml"
    p.write_text(text, encoding="utf-8")
    assert main(["design", str(p), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["case"] == "yuan-book-1988"
    assert not marker.exists()


# --------------------------------------------------------------------------
# bad input: exit 2, every problem on stderr, no traceback


def test_file_and_case_together_is_exit_2(capsys):
    assert main(["design", str(EXAMPLE), "--case", "yuan-book-1988"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert "FILE or --case" in err and "Traceback" not in err


def test_unknown_case_is_exit_2(capsys):
    assert main(["design", "--case", "no-such-case"]) == 2
    err = capsys.readouterr().err
    assert "unknown built-in design 'no-such-case'" in err and "Traceback" not in err


def test_bad_file_prints_every_problem(tmp_path, capsys):
    text = EXAMPLE.read_text(encoding="utf-8")
    bad = {
        "rho = 1000.0": "rho = nan",
        "delta = 5.0": "delta = -1.0",
        "alpha = 1000.0": "alpha = 1000.0\nrh0 = 1.0",
        "beta = 0.001": 'beta = "foo"',
        "K_b = 1000.0": "K_b = [1000.0]",
        "velocity = [-0.5, 0.5]": "velocity = [0.5, -0.5]",
    }
    for a, b in bad.items():
        assert text.count(a) == 1, a
        text = text.replace(a, b)
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    assert main(["design", str(p)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert "Traceback" not in err
    assert str(p) in err
    listed = [line[4:] for line in err.splitlines() if line.startswith("  - ")]
    # 6 distinct problems. (A bad [defaults] value is currently listed once per
    # joint that inherits it, so the count in the header can be larger; reported.)
    assert len(set(listed)) == 6, listed
    for line in (
        "defaults.rho: must be finite, got nan",
        "defaults.delta: must be > 0, got -1",
        "joints[1].rh0: unknown key",
        "beta: must be a number, a list of 2 numbers, or \"optimal\", got 'foo'",
        "claims.K_b: must be a number, got [1000.0]",
        "defaults.velocity: must be [low, high] with low < high, got [0.5, -0.5]",
    ):
        assert f"  - {line}" in err, (line, err)


@pytest.mark.parametrize("kind", ["missing", "directory", "malformed", "latin1", "deep", "huge"])
def test_unreadable_files_exit_2(kind, tmp_path, capsys):
    p = tmp_path / "x.toml"
    if kind == "directory":
        p.mkdir()
    elif kind == "malformed":
        p.write_text('name = "x\n', encoding="utf-8")
    elif kind == "latin1":
        p.write_bytes('name = "ñ"\n'.encode("latin-1"))
    elif kind == "deep":
        p.write_text("a = " + "[" * 10000 + "]" * 10000, encoding="utf-8")
    elif kind == "huge":
        p.write_bytes(b"#" * ((1 << 20) + 1))
    assert main(["design", str(p)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "Traceback" not in err
    assert err.startswith("dracon design: invalid design")
    assert "  - <file>: " in err


def test_argument_errors_exit_2(capsys):
    # argparse's usage errors: usage and one message on stderr, exit 2.
    assert main(["design", "--no-such-flag"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "unrecognized arguments: --no-such-flag" in err and "Traceback" not in err
    assert main([]) == 2
    assert "usage: dracon" in capsys.readouterr().err
    assert main(["verify", "--gap", "abc", "--json"]) == 2
    out, err = capsys.readouterr()
    assert json.loads(out) == {"errors": ["argument --gap: invalid float value: 'abc'"]} and err == ""


def test_console_script_bad_input_exit_2(tmp_path):
    exe = shutil.which("dracon")
    if exe is None:  # pragma: no cover - the package is installed editable
        pytest.skip("the dracon console script is not on PATH")
    p = tmp_path / "bad.toml"
    p.write_text('name = "x"\nrobot = "no-such-robot"\njoints = [{}]\nnmae = 1\n', encoding="utf-8")
    proc = subprocess.run([exe, "design", str(p)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    assert "robot: unknown built-in model 'no-such-robot'" in proc.stderr
    assert "nmae: unknown key" in proc.stderr


def test_design_latex_matches_closed_form(capsys):
    # The sympy face, simplified for display, shows the hand-computed
    # M11 = 912 + 657 cos q2 of the paper's arm (uniform-rod assumption).
    from dracon.cli import main

    assert main(["design", "--latex"]) == 0
    out = capsys.readouterr().out
    assert "657.0 \\cos{\\left(q_{2} \\right)} + 912.0" in out
    assert main(["design", "--case", "yuan-book-1988", "--latex", "--json"]) == 0
    import json

    assert set(json.loads(capsys.readouterr().out)) == {"M", "C", "g"}


# --------------------------------------------------------------------------
# Errors: flags in messages, JSON errors, engine and internal errors, Ctrl-C


def test_api_parameters_become_flags(capsys):
    assert main(["verify", "--gap", "-1", "--max-seconds", "0", "--check", "nope", "--case", "yuan-book-1988"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    listed = [line[4:] for line in err.splitlines() if line.startswith("  - ")]
    assert [p.split(":")[0] for p in listed] == ["--gap", "--max-seconds", "--check"], err
    assert main(["propose", "--margin", "2"]) == 2
    assert "  - --margin: must be in [0, 1], got 2.0" in capsys.readouterr().err
    assert main(["design", "--case", "no-such-case"]) == 2
    assert "  - --case: unknown built-in design 'no-such-case'" in capsys.readouterr().err


def test_flagged_maps_only_parameters():
    from dracon.cli import flagged

    flags = {"gap": "--gap", "check": "--check", "file": "FILE", "t_end": "--t-end"}
    assert flagged("gap: must be > 0", flags) == "--gap: must be > 0"
    assert flagged("checks: unknown check 'x'", flags) == "--check: unknown check 'x'"  # API name != dest
    assert flagged("source: must be a path", flags) == "FILE: must be a path"
    assert flagged("t_end[0]: must be > 0", flags) == "--t-end[0]: must be > 0"
    # Keys of a design file are not parameters: unchanged.
    for p in ("joints[1].rho: must be > 0", "beta: must be > 0", "<file>: not UTF-8", "simulate.t_end: x"):
        assert flagged(p, flags) == p


def test_json_errors_on_stdout(tmp_path, capsys):
    assert main(["verify", "--gap", "-1", "--json"]) == 2
    out, err = capsys.readouterr()
    assert err == "" and json.loads(out) == {"errors": ["--gap: must be a number in (0, 1], got -1.0"]}
    p = tmp_path / "bad.toml"
    p.write_text(EXAMPLE.read_text(encoding="utf-8").replace("delta = 5.0", "delta = -1.0"), encoding="utf-8")
    assert main(["design", str(p), "--json"]) == 2
    data = json.loads(capsys.readouterr().out)
    assert data == {"errors": ["defaults.delta: must be > 0, got -1"], "source": str(p)}


def test_internal_error_is_one_line_exit_3(monkeypatch, capsys):
    from dracon import api

    def broken(design):
        return 1 / 0

    monkeypatch.setattr(api, "compute_design", broken)
    assert main(["design"]) == 3
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("dracon design: internal error (ZeroDivisionError: division by zero)")
    assert "please report" in err
    assert main(["design", "--json"]) == 3
    (message,) = json.loads(capsys.readouterr().out)["errors"]
    assert "internal error" in message


def test_engine_errors_are_clean(monkeypatch, capsys):
    import casadi as ca

    from dracon import api

    class UnsupportedOperationError(ValueError):  # matched by name, wherever the engine defines it
        pass

    def unsupported(design):
        raise UnsupportedOperationError("operation OP_ATAN2 on a box\nsecond line")

    monkeypatch.setattr(api, "compute_design", unsupported)
    assert main(["design"]) == 2
    err = capsys.readouterr().err
    assert err == "dracon design: the certified engine does not support this model: " \
                  "operation OP_ATAN2 on a box second line\n"

    def casadi_fails(design):
        x = ca.SX.sym("x")
        ca.Function("f", [x], [ca.SX.sym("free")])  # a free variable: CasADi raises RuntimeError

    monkeypatch.setattr(api, "compute_design", casadi_fails)
    assert main(["design"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("dracon design: a CasADi solver failed: ") and err.count("\n") == 1
    assert "casadi/core" not in err and "free" in err


def test_keyboard_interrupt_is_exit_130(monkeypatch, capsys):
    from dracon import api

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(api, "cases", interrupted)
    assert main(["cases", "--json"]) == 130
    out, err = capsys.readouterr()
    assert out == "" and err == "dracon cases: interrupted\n"


# --------------------------------------------------------------------------
# --help: description, every default, exit statuses

OPTION_DEFAULTS = {"--case": "yuan-book-1988", "--gap": "0.01", "--budget": "none", "--work": "100000", "--max-seconds": "none", "--engine": "float",
                   "--margin": "0.05", "--period": "0.001"}


@pytest.mark.parametrize("command", ["cases", "design", "verify", "propose", "simulate", "tune"])
def test_help_has_description_defaults_and_exit_statuses(command, capsys):
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    head, _, rest = text.partition("\n\n")
    description, _, rest = rest.partition("\n\n")
    assert len(description.split()) >= 5 and not description.startswith(("positional", "options"))
    options = rest[rest.index("options:"):rest.index("exit status:")]
    entries = re.split(r"\n  (?=-)", options)[1:]
    assert entries
    for entry in entries:
        if entry.startswith("-h"):
            continue
        flat = " ".join(entry.split())
        assert "default" in flat, entry
        flag = entry.split()[0]
        if flag in OPTION_DEFAULTS:
            assert OPTION_DEFAULTS[flag] in flat, flat
    statuses = rest[rest.index("exit status:"):]
    for code in ("0", "1", "2", "3", "130"):
        assert re.search(rf"^  {code}\s+\S", statuses, flags=re.M), (code, statuses)


# --------------------------------------------------------------------------
# A real process: python -m dracon and Ctrl-C


def test_ctrl_c_ends_with_one_line_and_130(tmp_path):
    # Also the test of `python -m dracon`. SIGINT while verification runs, often inside
    # IPOPT, where CasADi catches the KeyboardInterrupt (dracon.cli.CtrlC re-delivers it).
    # --workers 1: the process bounds the cells itself, so the signal lands in its own
    # solvers (not while it waits on a pool), and its first progress line comes after one
    # quantity instead of the pool's first four (about 2 s of CPU sooner).
    proc = subprocess.Popen([sys.executable, "-m", "dracon", "verify", "--workers", "1"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stderr.readline()  # the first progress line: verification is under way
        assert first.strip(), "no progress line"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    # Progress lines may precede it; after Ctrl-C comes one line (CasADi's own
    # "KeyboardInterruptException" warning, when IPOPT was running, is not shown).
    assert err.endswith("\ndracon verify: interrupted\n") or err == "dracon verify: interrupted\n", err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err and out == ""
