"""The shipped robust design and the design helper that proposes it.

The built-in case ``yuan-book-1988-robust`` is claimed (README, case file)
to pass every check of ``dracon verify`` on the bound of the uncertainty;
this test certifies it afresh. Its closure check fails, honestly: with the
paper's delta = 5 the invariant level set leaves the operating box, so the
guarantee does not apply to the closed loop (issue: a pass must mean the
guarantee applies).
"""

import numpy as np
import pytest

from dracon import api
from dracon.cli import main
from dracon.verify.checks import CHECK_NAMES


@pytest.fixture(scope="module")
def robust(robust_verify):
    # api.verify(case="yuan-book-1988-robust", gap=0.01), shared (tests/conftest.py)
    return robust_verify


def test_robust_case_passes_every_check_but_closure(robust):
    assert {c.name for c in robust.checks} == set(CHECK_NAMES)
    for c in robust.checks:
        assert c.verdict == ("fail" if c.name == "closure" else "pass"), (c.name, c.message)
    assert not robust.passed
    # closure fails by thousands (the level set reaches hundreds of rad; the margin is 0.1)
    closure = next(c for c in robust.checks if c.name == "closure")
    assert closure.lower > 1000
    # The pass rests on certified uppers strictly below 1.
    rho = next(c for c in robust.checks if c.name == "rho")
    assert rho.upper <= 1.0 and rho.lower <= rho.upper


def test_robust_case_same_arm_and_references_as_paper(robust):
    # Only beta and rho differ from the paper's design.
    paper = api.load(case="yuan-book-1988")
    d = robust.design.design
    assert d.robot.name == paper.robot.name
    for a, b in zip(d.joints, paper.joints):
        assert a.reference == b.reference
        np.testing.assert_array_equal(a.Q, b.Q)
        assert (a.delta, a.alpha, a.trajectory) == (b.delta, b.alpha, b.trajectory)
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.velocity, b.velocity)


@pytest.fixture(scope="module")
def planar_proposal(stages):
    return stages.propose(case="planar-3-link")


def _recording(result, calls):
    """A stand-in for an api function: records its arguments, returns ``result``."""

    def call(*args, **kwargs):
        calls.append((args, kwargs))
        return result

    return call


def test_cli_exit_status_for_robust_case(robust, capsys, monkeypatch):
    # The CLI prints the verification of the module's fixture and exits 1 (closure fails);
    # --budget (the former name of --max-seconds) and --engine vec (of
    # float) still reach the API as those parameters.
    calls = []
    monkeypatch.setattr(api, "verify", _recording(robust, calls))
    assert main(["verify", "--case", "yuan-book-1988-robust", "--budget", "600", "--engine", "vec"]) == 1
    out = capsys.readouterr()
    assert "NOT all checks pass" in out.out
    # --budget reads as the work budget but is seconds: its use says so, and names both flags
    assert "--budget is deprecated" in out.err and "--max-seconds" in out.err and "--work" in out.err
    (_, kwargs), = calls
    assert kwargs["max_seconds"] == 600.0 and kwargs["arithmetic"] == "float" and kwargs["work"] is None
    calls.clear()
    assert main(["verify", "--case", "yuan-book-1988-robust", "--work", "123", "--max-seconds", "7",
                 "--engine", "arb"]) == 1
    (_, kwargs), = calls
    assert (kwargs["work"], kwargs["max_seconds"], kwargs["arithmetic"]) == (123, 7.0, "arb")


def test_propose_on_paper_case_is_feasible_and_has_margin(paper_propose):
    # The helper's rho must keep every pointwise ratio <= 1/(1 + margin) on its
    # points, and its k must be the exact corner bound of |K_x x + K_b r|.
    # api.propose(case="yuan-book-1988", margin=0.05), the README's line's
    # call, shared (tests/conftest.py).
    prop = paper_propose
    assert prop.feasible, prop.message
    assert np.all(prop.beta > 0) and np.all(prop.rho > 0)
    assert np.all(prop.rho >= prop.rho_least)
    np.testing.assert_allclose(prop.torque_bound, prop.k + prop.rho)


def test_rho_just_below_necessary_never_passes(robust):
    # Planted violation at the check level: rho at 98 % of the least rho the LP
    # finds on operating points (a necessary value: some point of the set then
    # has ratio > 1) must give "fail" with a witness in the set, never "pass".
    from dracon.design.cases import case_text
    from dracon.design.config import loads_design
    from dracon.design.synthesis import compute_design
    from dracon.verify.checks import verify

    need = np.array(robust.rho_required["pointwise_lower"])
    text = case_text("yuan-book-1988-robust")
    for old, new in zip(("rho = 77460.0", "rho = 35120.0"), 0.98 * need):
        assert old in text
        text = text.replace(old, f"rho = {float(new)!r}")
    res = verify(compute_design(loads_design(text)), gap=0.01)
    rho = next(c for c in res.checks if c.name == "rho")
    assert rho.verdict == "fail", rho.message
    w = np.array(rho.witness)
    assert np.all(w >= res.opset.lo) and np.all(w <= res.opset.hi)


def test_propose_says_why_when_infeasible(planar_proposal, monkeypatch, capsys):
    # planar-3-link (its operating box as shipped): the helper finds no beta;
    # it must say so with the numbers (a spectral radius >= the bound, a beta,
    # and a point of the set), and the CLI exits 1 on that proposal.
    prop = planar_proposal
    assert not prop.feasible
    assert "spectral radius" in prop.message and "X = [" in prop.message
    assert prop.rho is None
    monkeypatch.setattr(api, "propose", _recording(prop, []))
    assert main(["propose", "--case", "planar-3-link", "--json"]) == 1
    assert '"feasible": false' in capsys.readouterr().out
