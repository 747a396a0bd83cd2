"""Compact (trigsimp-ed) model expressions: equivalence, converter, tightness."""

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from dracon.errors import DraconError
from dracon.verify.trig_model import check_equivalence, compact_model, to_casadi
from dracon.verify.certify.float_engine import FloatFunction
from dracon.verify.operating import operating_set

CASES = [None, "yuan-book-1988-robust", "planar-3-link"]


@pytest.fixture(scope="module", params=CASES, ids=["yuan-book-1988", "robust", "planar-3-link"])
def result(request, stages):
    # api.design of the case, one per test process (tests/conftest.py): the
    # compact model caches on it, so the files that verify or propose the
    # same case reuse this module's trigsimp.
    return stages.design(case=request.param)


def _vecs(out, n, m):
    """(n, n*m) horizontal stack of m (n, n) blocks -> (m, n*n) column-major vecs."""
    out = np.array(out)
    return np.stack([out[:, k * n:(k + 1) * n].T.ravel() for k in range(m)])


@pytest.mark.parametrize("solve", ["adjugate", "ldl"])
def test_compact_matches_model(result, solve):
    cm = compact_model(result, solve=solve)
    assert cm is not None
    dyn = result.dynamics
    n = dyn.n
    m = 10_000
    op = operating_set(result.design)
    rng = np.random.default_rng(1)
    Q = rng.uniform(*op.part("q"), (m, n))
    DQ = rng.uniform(*op.part("dq"), (m, n))
    B = np.tile(np.asarray(result.beta, float), (m, 1))
    f = ca.Function("f", [cm.q, cm.dq], [cm.E, cm.D, cm.M]).map(m)
    E1, D1, M1 = f(Q.T, DQ.T)
    pairs = [
        (_vecs(E1, n, m), _vecs(dyn.E.map(m)(Q.T, B.T), n, m)),
        (np.array(D1).T, np.array(dyn.D.map(m)(Q.T, DQ.T, B.T)).T),
        (_vecs(M1, n, m), _vecs(dyn.M.map(m)(Q.T), n, m)),
    ]
    for a, b in pairs:
        err = np.max(np.abs(a - b), axis=1) / np.max(np.abs(b), axis=1)
        assert err.max() < 1e-9


def test_symbolic_beta(result):
    cm = compact_model(result, symbolic_beta=True)
    assert cm.beta is not None
    assert check_equivalence(result, cm, points=500, seed=3) < 1e-9
    # another beta than the design's
    dyn = result.dynamics
    n = dyn.n
    op = operating_set(result.design)
    rng = np.random.default_rng(2)
    b = np.asarray(result.beta, float) * rng.uniform(0.5, 2.0, n)
    for _ in range(50):
        q = rng.uniform(*op.part("q"))
        dq = rng.uniform(*op.part("dq"))
        E1 = np.array(ca.Function("e", [cm.q, cm.beta], [cm.E])(q, b))
        D1 = np.array(ca.Function("d", [cm.q, cm.dq, cm.beta], [cm.D])(q, dq, b))
        E0 = np.array(dyn.E(q, b))
        D0 = np.array(dyn.D(q, dq, b))
        assert np.max(np.abs(E1 - E0)) <= 1e-9 * np.max(np.abs(E0))
        assert np.max(np.abs(D1 - D0)) <= 1e-9 * np.max(np.abs(D0))


def test_max_joints(planar3_design):
    r = planar3_design  # api.design(case="planar-3-link"), shared (tests/conftest.py)
    assert compact_model(r, max_joints=2) is None


def test_equivalence_check_catches_a_wrong_model(paper_design):
    r = paper_design  # api.design(), shared (tests/conftest.py)
    cm = compact_model(r)
    bad = type(cm)(cm.q, cm.dq, None, cm.M, cm.g, cm.c, cm.E * (1 + 1e-7), cm.D, cm.solve)
    with pytest.raises(DraconError, match="differs"):
        check_equivalence(r, bad)


@pytest.mark.parametrize("node", [lambda x: sp.tan(x), lambda x: sp.exp(x), lambda x: x ** sp.Rational(1, 2),
                                  lambda x: sp.sin(x) + sp.pi, lambda x: sp.Abs(x)])
def test_converter_rejects_unsupported(node):
    q1 = sp.Symbol("q1", real=True)
    x = ca.SX.sym("x")
    with pytest.raises(DraconError, match="unsupported|unknown"):
        to_casadi(node(q1), {q1: x})


def test_converter_rejects_unknown_symbol():
    q1, q2 = sp.symbols("q1 q2", real=True)
    with pytest.raises(DraconError, match="unknown symbol"):
        to_casadi(sp.cos(q1 + q2), {q1: ca.SX.sym("x")})


def test_converter_values():
    q1, q2 = sp.symbols("q1 q2", real=True)
    x = ca.SX.sym("x", 2)
    e = 3.0 * sp.cos(q2) + sp.Rational(1, 3) * sp.sin(q1 + 2 * q2) ** 2 - q1 ** -2 + sp.Integer(4) * q1 ** 3
    f = ca.Function("f", [x], [to_casadi(e, {q1: x[0], q2: x[1]})])
    a, b = 0.7, -1.3
    ref = 3 * np.cos(b) + np.sin(a + 2 * b) ** 2 / 3 - a ** -2 + 4 * a ** 3
    assert float(f([a, b])) == pytest.approx(ref, rel=1e-14)


@pytest.fixture(scope="module")
def planar(stages):
    return stages.design(case="planar-3-link")


def test_compact_M_encloses_tighter_3link(planar):
    r = planar
    cm = compact_model(r)
    dyn = r.dynamics
    op = operating_set(r.design)
    n = dyn.n
    lo, hi = op.lo[:2 * n], op.hi[:2 * n]
    L0, U0 = FloatFunction.from_expr(dyn.M_expr[0, 0], ca.vertcat(dyn.q, dyn.dq)).enclose(lo, hi)
    L1, U1 = FloatFunction.from_expr(cm.M[0, 0], ca.vertcat(cm.q, cm.dq)).enclose(lo, hi)
    assert L1[0] >= L0[0] - 1e-12 and U1[0] <= U0[0] + 1e-12
    assert (U1[0] - L1[0]) * 3 <= U0[0] - L0[0]
    # and D gets a finite enclosure over the whole box (the derived one does not)
    L, U = FloatFunction.from_expr(cm.D, ca.vertcat(cm.q, cm.dq)).enclose(lo, hi)
    assert np.all(np.isfinite(L)) and np.all(np.isfinite(U))


def test_quantities_use_compact(planar):
    from dracon.verify.operating import quantities

    r = planar
    Qc = quantities(r)
    Qo = quantities(r, compact=False)
    f = ca.Function("f", [Qc.X], [Qc.E, Qc.D, Qc.M])
    g = ca.Function("g", [Qo.X], [Qo.E, Qo.D, Qo.M])
    op = operating_set(r.design)
    x = np.random.default_rng(5).uniform(op.lo, op.hi)
    for a, b in zip(f(x), g(x)):
        a, b = np.array(a), np.array(b)
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(b))
