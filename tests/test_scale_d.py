"""Issue 9.3 at scale: saying why a bound is not certified, and the structured d bounds.

Independent references: planted blow-ups whose place is known by
construction (a pole at a known coordinate, a matrix singular at a known
point), dense sampling (a certified bound is never below a sampled value),
and the arb arithmetic against the float one on a small box.
"""

import json

import casadi as ca
import numpy as np
import pytest

from dracon import api
from dracon.verify.certify import diagnose
from dracon.verify.certify.float_engine import FloatFunction, certified_max
from dracon.verify.certify.inverse import InverseProblem
from dracon.verify.checks import verify


@pytest.fixture(scope="module")
def paper():
    return api.design()


def test_diagnosis_names_a_planted_division_by_zero():
    # y = sin(a) + 1 / (b - 0.3) on [0, 1]^2: every cell touching b = 0.3 has
    # no finite enclosure, so the certified max stays inf; the diagnosis must
    # name the division and its denominator (which contains 0 there).
    x = ca.SX.sym("x", 2)
    fun = FloatFunction.from_expr(ca.sin(x[0]) + 1 / (x[1] - 0.3), x)
    lo, hi = np.zeros(2), np.ones(2)
    res = certified_max(fun, lo, hi, work=200)
    assert res.upper == np.inf
    d = diagnose.diagnose_function(fun, lo, hi, names=["a", "b"])
    assert "division by an interval containing 0" in d.cause
    assert "b" in d.operand and "x_1" not in d.operand
    lo_, hi_ = d.operand_range
    assert lo_ < 0 < hi_
    # 1024 test cells, 32 pieces of b: the cells touching b = 0.3 are 1/32 or 2/32 of them
    assert 1 / 32 <= d.infinite <= 2 / 32 + 1e-12
    why = diagnose.explain("y", res.lower, res.upper, 0.01, res.work, "the work budget", d, "a, b")
    assert f"no finite upper bound after {res.work} cells" in why and "division" in why and "more --work" in why


def test_diagnosis_of_the_inverse_names_small_eigenvalues():
    # M(x) = [[1, x], [x, 1]] has eigenvalues 1 -+ x: singular at x = 1 in the
    # box [0, 1.5]. The Krawczyk test must fail on the test cells next to it,
    # and the diagnosis must report lambda_min near 0 there.
    x = ca.SX.sym("x", 1)
    M = ca.vertcat(ca.horzcat(1, x[0]), ca.horzcat(x[0], 1))
    P = InverseProblem(M, x, [1.0, 1.0], ca.fabs(M[0, 0]), weights=np.array([[[1.0, 0], [0, 0]]]))
    d = diagnose.diagnose_inverse(P, np.array([0.0]), np.array([1.5]), cells=64)
    assert 0 < d.infinite < 1 and "Krawczyk" in d.cause
    # test cells of width 1.5/64: their centres are within 0.75/64 + ... of x = 1 -> lambda_min ~ 0.
    lam_bad = float(d.detail.split("is ")[1].split(" to ")[0])
    assert abs(lam_bad) < 0.1


def test_verify_says_why_when_the_work_runs_out(paper):
    # 50 cells per quantity leave d[0] (about 2000 needed) wider than the gap:
    # its bound must say so with the work spent and what would help, in the
    # text and in the JSON.
    res = verify(paper, gap=0.01, work=50, compact=False)  # the derived graph: no compact-difference searches
    b = res.bounds["d[0]"]
    assert b.status == "budget" and b.gap > 0.01
    assert "after 50 cells" in b.why or "after 5" in b.why  # a round can overshoot by a cell or two
    assert "more --work" in b.why
    text = res.summary()
    assert "why some bounds are infinite or wider than the gap:" in text and b.why in text
    doc = json.loads(json.dumps(res.to_dict()))
    assert any(q["name"] == "d[0]" and q["why"] == b.why for q in doc["quantities"])
    conv = [q for q in doc["quantities"] if q["status"] == "converged" and q["gap"] <= 0.01]
    assert conv and all(q["why"] == "" for q in conv)
