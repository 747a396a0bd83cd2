"""The notebook API (dracon/api.py): sources that chain, results that print
on one line, JSON through the one encoder, errors that name parameters, and
the load-time range of beta."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from dracon import api
from dracon.design.config import Design, loads_design
from dracon.design.synthesis import DesignResult
from dracon.errors import DesignError
from dracon.results import Result, to_json
from dracon.verify.checks import Bound, Check, VerifyResult
from dracon.verify.propose import Proposal
from dracon.verify.local_search import sup_local

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "yuan-book-1988.toml"

# A one-line repr is short enough to read in a notebook cell.
REPR_MAX = 200


@pytest.fixture(scope="module")
def result(paper_design):
    """The paper's design, ``api.design("yuan-book-1988")``, computed once (tests/conftest.py)."""
    return paper_design


@pytest.fixture(scope="module")
def verified(result, paper_verify):
    """``api.verify(result)`` of the shared design, computed once (tests/conftest.py);
    the paper's case fails its checks by design."""
    return paper_verify


@pytest.fixture
def no_design(monkeypatch):
    """Any design step from here on is an error: a given result must be reused."""
    def forbidden(design):
        raise AssertionError(f"the design step ran again on {design.name}")

    monkeypatch.setattr(api, "compute_design", forbidden)


def _one_line(obj):
    text = repr(obj)
    assert "\n" not in text and len(text) <= REPR_MAX, text
    assert text.startswith(f"<{type(obj).__name__}") and text.endswith(">")
    return text


# --------------------------------------------------------------------------
# Sources


def test_every_source_gives_the_same_design(result):
    # The paper's case by name, by keyword, from its file (str and Path) and
    # from the loaded Design: the same validated numbers (exact: same input).
    designs = [api.load(s) for s in ("yuan-book-1988", EXAMPLE, str(EXAMPLE))]
    designs += [api.load(case="yuan-book-1988"), api.load(file=EXAMPLE), api.load(result)]
    for d in designs:
        assert isinstance(d, Design)
        np.testing.assert_array_equal(d.beta, result.design.beta)
        assert [j.rho for j in d.joints] == [j.rho for j in result.design.joints]
    # A Design runs the design step; its numbers equal the shared result's (same input, rtol 1e-12).
    again = api.design(designs[1])
    assert isinstance(again, DesignResult) and again is not result
    assert again.eigen.min == pytest.approx(result.eigen.min, rel=1e-12)


def test_a_given_result_is_never_redone(result, no_design, monkeypatch):
    assert api.design(result) is result
    assert api.load(result) is result.design
    assert set(api.latex(result)) == {"M", "C", "g"}
    # propose: the helper receives the very result given (its run is covered elsewhere).
    import dracon.verify.propose as propose_module

    seen = []
    monkeypatch.setattr(propose_module, "propose", lambda r, opset, **kw: seen.append(r) or "proposal")
    assert api.propose(result) == "proposal" and seen == [result]


def test_verify_takes_a_result(verified, result, no_design):
    assert isinstance(verified, VerifyResult)
    assert verified.design is result
    # the paper's beta = 0.001 violates matching: sup ||E||_2 = 22.4 (docs/method.md s.7)
    assert not verified.passed
    assert [c.verdict for c in verified.checks if c.name == "matching"] == ["fail"]


def test_simulate_takes_a_result(result, no_design):
    res = api.simulate(result, t_end=0.2, period=None, baselines=False, check=False)
    assert res.to_dict()["case"] == "yuan-book-1988"  # ran on the given result (no_design)


@pytest.mark.parametrize("call", [api.design, api.verify, api.simulate, api.propose, api.latex, api.load])
def test_unknown_source_type_names_the_parameter(call):
    with pytest.raises(DesignError) as info:
        call(42)
    (problem,) = info.value.problems
    assert problem.startswith("source: must be a DesignResult, a Design, a path") and "got int" in problem


def test_bad_sources_name_their_parameter():
    cases = [
        (dict(file=3), "file: must be a path (str or Path), got int"),
        (dict(case=["x"]), "case: must be a built-in design name (str), got list"),
        (dict(case="no-such-case"), "case: unknown built-in design 'no-such-case'"),
        (dict(source="no-such-case"), "source: 'no-such-case' is neither a built-in design"),
        (dict(source="yuan-book-1988", case="yuan-book-1988"), "case: give one source"),
    ]
    for kwargs, start in cases:
        with pytest.raises(DesignError) as info:
            api.design(**kwargs)
        assert info.value.problems[0].startswith(start), (kwargs, info.value.problems)


def test_api_errors_name_parameters_not_flags():
    with pytest.raises(DesignError) as info:
        api.verify(gap=-1.0, work=0, max_seconds=0.0, checks=["nope"], arithmetic="x")
    assert [p.split(":")[0] for p in info.value.problems] == ["gap", "work", "max_seconds", "checks", "arithmetic"]
    with pytest.raises(DesignError, match="margin: must be in"):
        api.propose(margin=2.0)
    four = dataclasses.replace(api.load(), joints=api.load().joints * 2)  # only n matters here
    with pytest.raises(DesignError, match="latex: the sympy face is only built for up to 3 joints"):
        api.latex(four)


# --------------------------------------------------------------------------
# Results: one-line repr, str = summary, to_dict through the one encoder


def test_design_result_presentation(result):
    text = _one_line(result)
    assert "yuan-book-1988" in text and "2 joints" in text and "violated" in text
    assert str(result) == result.summary()
    for part in (result.eigen, result.matching, result.beta_optimal, result.design):
        _one_line(part)
    d = result.to_dict()
    assert d == json.loads(to_json(result))  # plain values already
    assert set(d) == {"case", "source", "robot", "joints", "inertia_eigenvalues", "matching",
                      "beta_optimal", "findings"}
    assert set(d["joints"][0]) == {"name", "beta", "K_x", "K_b", "A_m", "b_m", "poles", "Q", "P",
                                   "lyapunov_residual", "rho", "delta", "alpha", "position", "velocity"}
    for x in (result.eigen.min, result.eigen.max, result.eigen.condition, result.matching.value,
              result.beta_optimal.scalar, result.beta_optimal.scalar_norm, result.beta_optimal.diagonal_norm):
        assert type(x) is float


def test_verify_result_presentation(verified):
    text = _one_line(verified)
    assert "NOT passed" in text and "3 fail" in text  # matching, rho, closure
    assert str(verified) == verified.summary()
    d = json.loads(to_json(verified))
    assert {"case", "beta", "operating_set", "checks", "forms", "quantities", "rho_required", "rho_design",
            "beta_optimal", "boundary_layer", "notes", "passed", "seconds"} <= set(d)
    assert d["passed"] is False
    for b in verified.bounds.values():
        _one_line(b)
        assert type(b.lower) is float and type(b.upper) is float
        assert set(b.to_dict()) >= {"name", "lower", "upper", "gap", "witness", "status", "seconds"}
    for c in verified.checks + verified.forms:
        assert _one_line(c) == f"<Check {c.name}: {c.verdict}>"
        assert c.lower is None or type(c.lower) is float


def test_non_finite_bounds_encode_as_strings():
    b = Bound("q", np.float64(1.0), np.inf, np.array([0.5, np.nan]), "budget", 0.25)
    assert type(b.lower) is float
    assert b.to_dict() == {"name": "q", "lower": 1.0, "upper": "inf", "gap": "inf", "witness": [0.5, "nan"], "witness_coordinates": None,
                           "status": "budget", "seconds": 0.25, "work": 0, "arithmetic": "", "why": ""}
    c = Check("rho", "undecided", np.float64(2.0), None, None, "budget ran out")
    assert c.to_dict()["gap"] is None and type(c.lower) is float
    assert str(c) == "[UNDECIDED] rho: budget ran out"


def test_proposal_to_dict_keeps_the_keys_of_propose_json():
    p = Proposal(True, np.array([0.01, 0.02]), np.array([3.0, 4.0]), np.array([2.5, 3.5]),
                 np.array([10.0, np.inf]), np.array([13.0, np.inf]), 0.05, 12, "ok")
    d = p.to_dict()
    assert d == {"feasible": True, "beta": [0.01, 0.02], "rho": [3.0, 4.0], "rho_least": [2.5, 3.5],
                 "k": [10.0, "inf"], "torque_bound": [13.0, "inf"], "margin": 0.05, "points": 12, "message": "ok"}
    assert str(p) == p.summary() and p.summary().splitlines()[0] == "feasible: True"
    assert _one_line(p) == "<Proposal feasible, beta = [0.01, 0.02], rho = [3, 4], margin 0.05, 12 points>"
    none = Proposal(False, np.array([0.01]), None, None, np.array([1.0]), None, 0.05, 3, "no finite rho")
    assert none.to_dict()["rho"] is None and "infeasible" in repr(none)
    assert isinstance(p, Result)


# --------------------------------------------------------------------------
# Load-time checks and solver noise


def _with_beta(value):
    return EXAMPLE.read_text(encoding="utf-8").replace("beta = 0.001", f"beta = {value}")


@pytest.mark.parametrize("value, path, fragment", [
    ("1e-300", "beta", "must be >= 1e-12, got 1e-300: too small"),
    ("[1e-300, 1e-300]", "beta[1]", "must be >= 1e-12, got 1e-300: too small"),
    ("1e300", "beta", "magnitude must be <= 1e12, got 1e+300: too large"),
    ("[0.001, 1e13]", "beta[1]", "magnitude must be <= 1e12, got 1e+13: too large"),
])
def test_beta_that_would_overflow_is_a_load_error(value, path, fragment):
    with pytest.raises(DesignError) as info:
        loads_design(_with_beta(value))
    hits = [p for p in info.value.problems if p.startswith(f"{path}: ")]
    assert len(hits) == 1 and fragment in hits[0] and "overflow float64" in hits[0], info.value.problems


def test_beta_at_the_ends_of_its_range_loads():
    for value in ("1e-12", "1e12", "[1e-12, 1e12]"):
        assert loads_design(_with_beta(value)).beta.min() > 0


def test_solver_warnings_do_not_reach_the_terminal(capfd):
    # log(x) on [-1, 1] is NaN left of 0: IPOPT's trial steps there made CasADi
    # print "nlp_f failed: NaN detected" on the terminal. sup log x = log 1 = 0.
    X = ca.SX.sym("x", 1)
    found = sup_local(X, ca.log(X) + X, np.array([-1.0]), np.array([1.0]), n_samples=8)
    assert found.value == pytest.approx(1.0, abs=1e-9)  # log 1 + 1, at the upper end (tolerance: IPOPT's)
    out, err = capfd.readouterr()
    assert "failed" not in out + err and "Ipopt" not in out + err, out + err
    assert math.isfinite(found.value)


PENDULUM_FILE = Path(__file__).resolve().parent / "data" / "pendulum-move.toml"


@pytest.fixture(scope="module")
def pendulum():
    return api.design(PENDULUM_FILE)  # one joint, 0.1 s


@pytest.mark.parametrize("stage, kwargs, head", [
    ("verify", {"checks": 5}, "checks: must be a list of check names"),
    ("verify", {"checks": "rho"}, "checks: must be a list of check names"),
    ("verify", {"budget": -1}, "budget: must be a number of seconds in (0, 86400]"),
    ("dynamics", {"q": 0.1}, "q: must be a sequence of 1 joint values, got 0.1"),
    ("propose", {"write": 5}, "write: must be a path (str or Path), got int"),
    ("tune", {"tolerance": 0.5, "write": 5}, "write: must be a path (str or Path), got int"),
    ("tune", {"tolerance": 0.5, "certify_seconds": "x"}, "certify_seconds: must be a number of seconds"),
    ("tune", {"tolerance": 0.5, "torque_ratio": 0}, "torque_ratio: must be a ratio > 0 and <= 1e6"),
    ("tune", {"tolerance": 0.5, "torque_limit": 1e300}, "torque_limit[0]: must be a torque > 0 and <= 1e12"),
    ("robustness", {"runs": 1, "payload": 5}, "payload: must be a range (LO, HI) of two numbers, got 5"),
    ("robustness", {"runs": 1, "drive": "x"}, "drive: must be a DriveModel, got str"),
])
def test_an_api_parameter_of_the_wrong_kind_is_named(stage, kwargs, head, pendulum):
    # Each was a raw TypeError, AttributeError or ValueError (or named another parameter), found by
    # calling every keyword of every stage with junk values.
    with pytest.raises(DesignError) as info:
        getattr(api, stage)(pendulum, **kwargs)
    assert any(p.startswith(head) for p in info.value.problems), info.value.problems
