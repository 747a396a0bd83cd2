"""Tests of dracon.verify.certify.arb_engine (arb branch and bound; RELIABILITY.md 18-19).

References are independent of the code under test: CasADi's own float
evaluation at densely sampled points, closed-form maxima, and scipy's local
optimizer. Float samples are compared with the certified enclosures with a
tolerance that covers CasADi's double rounding (stated at each assert); the
arb point enclosures are compared exactly. Every RNG is
``np.random.default_rng(seed)``.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from flint import arb
from scipy.optimize import minimize

from dracon.design import dynamics, models
from dracon.verify.certify import arb_engine

BETA = [0.012, 0.012]  # the paper's arm: beta as in the brief
Q_LO, Q_HI = [-0.1, -0.1], [1.6, 1.6]
DQ_LO, DQ_HI = [-0.5, -0.5], [0.5, 0.5]


@pytest.fixture(scope="module")
def arm():
    return dynamics.derive(models.yuan_book_arm())


@pytest.fixture(scope="module")
def chain3():
    return dynamics.derive(models.planar_n_link(3))


def _quantities(dyn, beta):
    """(name, ArbFunction, n_q, n_dq) for M, E and D of a derived model."""
    return [
        ("M", arb_engine.ArbFunction.from_function(dyn.M, ["q"]), dyn.n, 0),
        ("E", arb_engine.ArbFunction.from_function(dyn.E, ["q"], {"beta": beta}), dyn.n, 0),
        ("D", arb_engine.ArbFunction.from_function(dyn.D, ["q", "dq"], {"beta": beta}), dyn.n, dyn.n),
    ]


def _float_values(F, pts):
    """CasADi float values of all outputs at the rows of pts, shape (k, m)."""
    vals = F.eval_float(pts)
    assert vals.shape == (pts.shape[0], F.m)
    np.testing.assert_array_equal(vals[0], F.eval_float(pts[0]))  # map == single call
    return vals


# ---------------------------------------------------------------------------
# Enclosures
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["arm", "chain3"])
def test_enclosures_contain_dense_samples(model, arm, chain3):
    """Every sampled value lies in the certified enclosure of its sub-box.

    40 random sub-boxes x 250 points = 10^4 points per quantity. Tolerance on
    the CasADi float values: 1e-9 (1 + |v|), far above the double rounding of
    these graphs (~1e-13 relative) and far below any enclosure width here;
    the arb enclosure at 25 points per box must intersect the box enclosure
    (exact comparison).
    """
    dyn = arm if model == "arm" else chain3
    beta = BETA if model == "arm" else [0.1] * 3
    rng = np.random.default_rng(18)
    for name, F, nq, ndq in _quantities(dyn, beta):
        lo0 = np.array([-0.1] * nq + [-0.5] * ndq)
        hi0 = np.array([1.6] * nq + [0.5] * ndq)
        n_finite = 0
        for _ in range(40):
            h = rng.uniform(1e-4, 0.02, F.n)
            c = rng.uniform(lo0 + h, hi0 - h)
            lo, hi = c - h, c + h
            L, U = F.enclose(lo, hi)
            assert np.all(L <= U)
            n_finite += int(np.all(np.isfinite(U)) and np.all(np.isfinite(L)))
            pts = rng.uniform(lo, hi, (250, F.n))
            pts[:4] = [lo, hi, np.where(np.arange(F.n) % 2, lo, hi), c]  # corners, centre
            vals = _float_values(F, pts)
            tol = 1e-9 * (1 + np.abs(vals))
            assert np.all(vals >= L - tol), (name, lo, hi)
            assert np.all(vals <= U + tol), (name, lo, hi)
            for p in pts[:25]:
                for b, lk, uk in zip(F.eval_arb(p), L, U):
                    assert b.is_finite()
                    assert not (b < lk) and not (b > uk), (name, p)  # they overlap
        # the test means something only if the enclosures are finite
        assert n_finite == 40, (name, n_finite)


@pytest.mark.parametrize("method", arb_engine.METHODS)
def test_all_methods_enclose_arm_D(method, arm):
    """Each enclosure method contains 2000 samples (tolerance 1e-9 (1 + |v|))."""
    F = arb_engine.ArbFunction.from_function(arm.D, ["q", "dq"], {"beta": BETA})
    rng = np.random.default_rng(7)
    for _ in range(8):
        h = rng.uniform(1e-3, 0.01, 4)
        c = rng.uniform(np.r_[Q_LO, DQ_LO] + h, np.r_[Q_HI, DQ_HI] - h)
        L, U = F.enclose(c - h, c + h, method=method)
        vals = _float_values(F, rng.uniform(c - h, c + h, (250, 4)))
        tol = 1e-9 * (1 + np.abs(vals))
        assert np.all(vals >= L - tol) and np.all(vals <= U + tol)


# expression builders for every supported operation, with a box inside the
# real domain of each (x, y are the two box variables)
OP_CASES = {
    "add sub mul div": (lambda x, y: (x + y) * (x - y) / (1.5 + y), (0.1, 0.9)),
    "neg twice inv": (lambda x, y: -(2 * x) + 1 / (x + 2), (-0.5, 0.5)),
    "sq sqrt": (lambda x, y: ca.sqrt(x**2 + y**2 + 0.1) + x**2, (-0.5, 0.5)),
    "int powers": (lambda x, y: x**3 - x**5 + (x + 2) ** -2 + y**4, (-0.9, 0.9)),
    "real power": (lambda x, y: (x + 1.5) ** (y + 0.5) + (x + 2) ** 0.3, (-0.5, 0.5)),
    "sin cos tan": (lambda x, y: ca.sin(3 * x) * ca.cos(y) + ca.tan(x), (-1.0, 1.0)),
    "exp log": (lambda x, y: ca.exp(x) - ca.log(y + 1.2), (-0.9, 0.9)),
    "asin acos atan": (lambda x, y: ca.asin(0.9 * x) + ca.acos(0.8 * y) + ca.atan(4 * x), (-1, 1)),
    "hyperbolic": (lambda x, y: ca.sinh(x) + ca.cosh(y) + ca.tanh(3 * x), (-1.0, 1.0)),
    "inverse hyperbolic": (
        lambda x, y: ca.asinh(x) + ca.acosh(y + 2) + ca.atanh(0.9 * x), (-1.0, 1.0)),
    "erf log1p expm1": (lambda x, y: ca.erf(2 * x) + ca.log1p(y) + ca.expm1(x), (-0.5, 0.5)),
    "fabs fmin fmax": (
        lambda x, y: ca.fabs(x - 0.2) + ca.fmin(x, y) - ca.fmax(x, 0.3 * y), (-1.0, 1.0)),
    "hypot atan2": (lambda x, y: ca.hypot(x, y + 2) + ca.atan2(y, x + 2), (-1.0, 1.0)),
    "sign comparisons": (
        lambda x, y: ca.sign(x) + (x < y) + (x <= 0.1) + (x == y) + ca.if_else(x > y, x, y),
        (-1.0, 1.0)),
    "logic": (lambda x, y: ca.logic_and(x > 0, y > 0) + ca.logic_or(x > 0.5, ca.logic_not(y > 0)),
              (-1.0, 1.0)),
}


@pytest.mark.parametrize("case", list(OP_CASES))
@pytest.mark.parametrize("method", arb_engine.METHODS)
def test_every_operation_encloses_samples(case, method):
    """Each supported operation: 30 random sub-boxes x 200 samples inside the
    enclosure (tolerance 1e-12 (1 + |v|) for the float rounding of these
    small graphs), with finite enclosures on boxes inside the domain."""
    fn, (a, b) = OP_CASES[case]
    X = ca.SX.sym("x", 2)
    F = arb_engine.ArbFunction.from_expr(fn(X[0], X[1]), X)
    rng = np.random.default_rng(sorted(OP_CASES).index(case))
    for _ in range(30):
        h = rng.uniform(0, 0.3 * (b - a), 2) * rng.choice([1e-4, 1e-2, 1.0], 2)
        c = rng.uniform(a + h, b - h)
        L, U = F.enclose(c - h, c + h, method=method)
        assert np.isfinite(L[0]) and np.isfinite(U[0]), (case, c, h)
        pts = np.vstack([rng.uniform(c - h, c + h, (200, 2)), c - h, c + h, c])
        vals = _float_values(F, pts)[:, 0]
        tol = 1e-12 * (1 + np.abs(vals))
        assert np.all(vals >= L[0] - tol) and np.all(vals <= U[0] + tol), (case, c, h)


def test_generated_code_matches_tape_interpreter(arm):
    """The generated evaluator and the op-by-op interpreter give identical balls."""
    F = arb_engine.ArbFunction.from_function(arm.D, ["q", "dq"], {"beta": BETA})
    k = F.kernel((0, 1))
    rng = np.random.default_rng(3)
    for _ in range(20):
        c, h = rng.uniform(-0.1, 1.0, 4), rng.uniform(0, 0.05, 4)
        z = [arb(float(m), float(r)) for m, r in zip(c, h)] + F.params
        for tape in (k.val, k.full):
            a, b = tape(z), tape.interpret(z)
            assert all(x.mid() == y.mid() and x.rad() == y.rad() for x, y in zip(a, b))


def test_exact_decimal_parameters(arm):
    """beta given as decimal strings is entered exactly; bounds agree with the
    double beta to the relative size of the double rounding (1e-12)."""
    Fd = arb_engine.ArbFunction.from_function(arm.E, ["q"], {"beta": BETA})
    Fs = arb_engine.ArbFunction.from_function(arm.E, ["q"], {"beta": ["0.012", "0.012"]})
    assert not Fs.params[0].is_exact() and Fs.params[0].contains(arb("0.012"))
    Ld, Ud = Fd.enclose([0.3, 0.4], [0.31, 0.41])
    Ls, Us = Fs.enclose([0.3, 0.4], [0.31, 0.41])
    np.testing.assert_allclose(Ls, Ld, rtol=1e-12)
    np.testing.assert_allclose(Us, Ud, rtol=1e-12)


def test_conversion_rounds_outward():
    """arb_upper_float / arb_lower_float bracket the ball exactly."""
    for b in [arb(1) / 3, -arb(2) / 7, arb(10) ** 300 / 3, arb(1) / 10**300, arb(0.5, 1e-20)]:
        u, lo = arb_engine.arb_upper_float(b), arb_engine.arb_lower_float(b)
        assert arb(u) >= b.upper() and arb(lo) <= b.lower()
        assert math.nextafter(u, -math.inf) < float(b.upper()) + abs(float(b.upper())) * 1e-15
    assert arb_engine.arb_upper_float(arb.nan()) == math.inf
    assert arb_engine.arb_lower_float(arb(0, math.inf)) == -math.inf


def test_unsupported_operation_raises():
    x = ca.SX.sym("x", 2)
    for expr in (ca.floor(x[0]), ca.fmod(x[0], x[1])):
        F = arb_engine.ArbFunction.from_expr(expr, x)
        with pytest.raises(arb_engine.UnsupportedOperationError, match="OP_"):
            F.kernel((0,))


# ---------------------------------------------------------------------------
# Known maxima
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["taylor", "affine", "centred"])
def test_known_maximum_sin_cos(method):
    """sin(x0) cos(x1) on [0, 3] x [-1, 1.5]: max 1 at (pi/2, 0).

    lower <= 1 <= upper exactly (the max of the double-valued model is 1 up
    to ~1e-33, below every tolerance used); converged to the 1e-2 gap."""
    x = ca.SX.sym("x", 2)
    F = arb_engine.ArbFunction.from_expr(ca.sin(x[0]) * ca.cos(x[1]), x)
    r = arb_engine.certified_max(F, [0, -1], [3, 1.5], gap=1e-2, method=method)
    assert r.status == "converged"
    assert r.lower <= 1.0 <= r.upper
    assert r.upper - r.lower <= 1e-2 * abs(r.lower)
    assert np.all(r.witness >= [0, -1]) and np.all(r.witness <= [3, 1.5])
    r6 = arb_engine.certified_max(F, [0, -1], [3, 1.5], gap=1e-9, method=method)
    assert r6.lower <= 1.0 <= r6.upper and r6.upper - r6.lower <= 1e-9


def test_known_maximum_on_box_face():
    """x0 + sin(x1) on [0, 1] x [0, 3]: max 2 on the face x0 = 1 (monotone in
    x0); lower <= 2 <= upper, converged to 1e-6."""
    x = ca.SX.sym("x", 2)
    F = arb_engine.ArbFunction.from_expr(x[0] + ca.sin(x[1]), x)
    r = arb_engine.certified_max(F, [0, 0], [1, 3], gap=1e-6)
    assert r.status == "converged" and r.lower <= 2.0 <= r.upper


def test_max_over_several_outputs():
    """max(sin x, cos x, x / 2) on [0, 2]: max 1 (sin at pi/2), lower <= 1 <= upper."""
    x = ca.SX.sym("x")
    F = arb_engine.ArbFunction.from_expr(ca.vertcat(ca.sin(x), ca.cos(x), x / 2), x)
    r = arb_engine.certified_max(F, [0], [2], output=[0, 1, 2], gap=1e-8)
    assert r.status == "converged" and r.lower <= 1.0 <= r.upper
    with pytest.raises(ValueError):
        arb_engine.certified_max(F, [0], [2])  # vector output needs output=


def test_nonsmooth_and_jump_graphs():
    """|sin x0 - 0.5| + x1 on [0, 3] x [0, 1] (max 1.5 at x0 = 0 and 3pi/2 is
    outside: max is max(0.5, 0.5) + 1 = 1.5) and if_else (max 2 at x0 = 0)."""
    x = ca.SX.sym("x", 2)
    F = arb_engine.ArbFunction.from_expr(ca.fabs(ca.sin(x[0]) - 0.5) + x[1], x)
    r = arb_engine.certified_max(F, [0, 0], [3, 1], gap=1e-6)
    assert r.status == "converged" and r.lower <= 1.5 <= r.upper
    G = arb_engine.ArbFunction.from_expr(ca.if_else(x[0] > 0.5, x[0], 2 - x[0]) * (1 + 0 * x[1]), x)
    assert not G.smooth
    r = arb_engine.certified_max(G, [0, 0], [1, 1], gap=1e-6)
    assert r.status == "converged" and r.lower <= 2.0 <= r.upper


@pytest.mark.parametrize("quantity", ["E[0,0]", "E[1,0]", "E[1,1]", "D[0]", "D[1]"])
def test_arm_quantities_to_one_percent(quantity, arm):
    """The paper's arm: |E_ij(q)|, |D_i(q, dq)| over q in [-0.1, 1.6]^2,
    dq in [-0.5, 0.5]^2, beta = 0.012: certified to a 1e-2 gap within the default work,
    and the local optimizer's value (scipy, 8 starts) never exceeds the
    certified upper bound (tolerance 1e-9 relative for its float rounding)."""
    if quantity.startswith("E"):
        F = arb_engine.ArbFunction.from_function(arm.E, ["q"], {"beta": BETA})
        lo, hi = Q_LO, Q_HI
    else:
        F = arb_engine.ArbFunction.from_function(arm.D, ["q", "dq"], {"beta": BETA})
        lo, hi = Q_LO + DQ_LO, Q_HI + DQ_HI
    k = F.index(quantity)
    r = arb_engine.certified_max_abs(F, lo, hi, output=k, gap=1e-2)
    assert r.status == "converged", r
    assert r.upper - r.lower <= 1e-2 * r.lower
    rng = np.random.default_rng(5)
    best, xbest = 0.0, None
    for x0 in rng.uniform(lo, hi, (8, len(lo))):
        res = minimize(lambda z: -abs(F.eval_float(z)[k]), x0, bounds=list(zip(lo, hi)))
        if -res.fun > best:
            best, xbest = -res.fun, res.x
    assert r.lower <= best * (1 + 1e-9) and best <= r.upper * (1 + 1e-9)
    # the optimizer's point as a hint: the attained lower bound reaches its
    # value (up to arb's enclosure of it, 1e-9 relative)
    rh = arb_engine.certified_max_abs(F, lo, hi, output=k, gap=1e-2, lower_hint=xbest)
    assert rh.status == "converged" and rh.lower >= best * (1 - 1e-9)


# ---------------------------------------------------------------------------
# Planted violations, singularities, boundary cases
# ---------------------------------------------------------------------------


def _spike(x, c, w):
    return 1 + 50 * ca.exp(-(((x[0] - c[0]) / w) ** 2 + ((x[1] - c[1]) / w) ** 2))


PLANTED = {
    "interior spike": lambda x: _spike(x, (0.37, 0.61), 1e-3),
    "edge spike": lambda x: _spike(x, (1.0, 0.4321), 1e-3),
    "corner spike": lambda x: _spike(x, (1.0, 1.0), 1e-3),
    "thin sliver": lambda x: 1 + 50 * ca.exp(-(((x[0] + 0.5 * x[1] - 0.9) / 1e-4) ** 2)),
    "rational bump": lambda x: 1
    + 2 / (1 + 1e6 * ((x[0] - 0.123) ** 2 + (x[1] - 0.789) ** 2)),
}


@pytest.mark.parametrize("case", list(PLANTED))
def test_planted_violation_fails_with_witness(case):
    """A violation planted in the box gives "fail" with a witness inside the
    box whose value exceeds the threshold (arb lower endpoint > threshold,
    exact; CasADi float > threshold); never "pass"."""
    x = ca.SX.sym("x", 2)
    F = arb_engine.ArbFunction.from_expr(PLANTED[case](x), x)
    threshold = 2.5
    r = arb_engine.certify_le(F, [0, 0], [1, 1], threshold)
    assert r.verdict == "fail", r
    assert np.all(r.witness >= 0) and np.all(r.witness <= 1)
    assert F.eval_float(r.witness)[0] > threshold and r.value_float > threshold
    assert F.eval_arb(r.witness)[0] > arb(threshold)
    # the maximum itself: the certified upper bound is above the witness value
    assert arb_engine.certified_max(F, [0, 0], [1, 1], gap=1e-3, work=2000).upper >= r.value_float


def test_threshold_above_planted_peak_passes():
    """Same interior spike, threshold 52 > peak 51: certified "pass"."""
    x = ca.SX.sym("x", 2)
    F = arb_engine.ArbFunction.from_expr(PLANTED["interior spike"](x), x)
    r = arb_engine.certify_le(F, [0, 0], [1, 1], 52)
    assert r.verdict == "pass" and r.upper <= 52


@pytest.mark.parametrize("method", arb_engine.METHODS)
def test_division_by_interval_containing_zero(method):
    """1/x0 on [-1, 1] is unbounded: the certified max is never finite, and
    certify_le never passes (a fail must carry a true witness)."""
    # 300 cells: the two cells at the pole are bisected about 150 times each (width 2^-150,
    # where 2000 cells reach 2^-1000: the same normal doubles, the same cells containing 0);
    # the search spends all its work on them (two open cells at the end either way).
    x = ca.SX.sym("x")
    for expr in (1 / x, ca.atan(1 / x) * 0 + 1 / x, ca.sin(1 / x) + 1 / (x * x)):
        F = arb_engine.ArbFunction.from_expr(expr, x)
        r = arb_engine.certified_max(F, [-1], [1], work=300, method=method)
        assert r.status == "budget" and r.upper == math.inf
        le = arb_engine.certify_le(F, [-1], [1], 100.0, work=300, method=method)
        assert le.verdict in ("fail", "undecided")
        if le.verdict == "fail":
            assert -1 <= le.witness[0] <= 1 and F.eval_float(le.witness)[0] > 100


def test_bounded_range_ops_do_not_hide_a_pole():
    """atan(1/x) and sin(1/x) over a box containing 0: undefined at 0, so no
    finite enclosure (NaN is never laundered into a bounded range)."""
    x = ca.SX.sym("x")
    for expr in (ca.atan(1 / x), ca.sin(1 / x), ca.exp(-1 / x), ca.tanh(1 / x)):
        F = arb_engine.ArbFunction.from_expr(expr, x)
        for method in arb_engine.METHODS:
            L, U = F.enclose([-0.5], [0.25], method=method)
            assert U[0] == math.inf and L[0] == -math.inf, (expr, method)


@pytest.mark.parametrize(
    "expr_fn, hi, thr",
    [
        (lambda x: x[0] + x[1], [1.0, 1.0], 2.0),
        (lambda x: x[0] * x[1], [1.0, 1.0], 1.0),
        (lambda x: ca.sin(x[0]) + 0 * x[1], [math.pi / 2, 1.0], 1.0),
    ],
)
def test_threshold_exactly_at_corner_maximum(expr_fn, hi, thr):
    """Max attained at a corner and equal to the threshold: "pass" or
    "undecided", never "fail" (no point has a value above the threshold)."""
    x = ca.SX.sym("x", 2)
    F = arb_engine.ArbFunction.from_expr(expr_fn(x), x)
    r = arb_engine.certify_le(F, [0.0, 0.0], hi, thr)
    assert r.verdict in ("pass", "undecided"), r
    # just below the maximum it is a true failure, witnessed near the corner
    r2 = arb_engine.certify_le(F, [0.0, 0.0], hi, thr - 1e-6)
    assert r2.verdict == "fail" and F.eval_float(r2.witness)[0] > thr - 1e-6


def test_input_validation():
    x = ca.SX.sym("x", 2)
    F = arb_engine.ArbFunction.from_expr(x[0] * x[1], x)
    with pytest.raises(ValueError):
        arb_engine.certified_max(F, [1, 0], [0, 1])  # lo > hi
    with pytest.raises(ValueError):
        arb_engine.certified_max(F, [0, 0], [1, math.inf])
    with pytest.raises(ValueError):
        arb_engine.to_arb(math.nan)
    with pytest.raises(ValueError):
        arb_engine.certified_max(F, [0, 0], [1, 1], method="bogus")
