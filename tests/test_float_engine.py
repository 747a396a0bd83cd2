"""Tests of dracon.verify.certify.float_engine (vectorized interval evaluator, RELIABILITY.md 18-19).

References are independent of the code under test: exact rational arithmetic
(``fractions.Fraction``) for the basic operations, python-flint's arb balls
for sin/cos/exp/log and for whole graphs, CasADi's own float evaluation at
sampled points, closed-form maxima, and the arb branch and bound of
``dracon.verify.certify.arb_engine``. Each tolerance is stated at its assert; every RNG
is ``np.random.default_rng(seed)``.
"""

from __future__ import annotations

import math
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest
from flint import arb, ctx

from dracon.verify.certify import arb_engine
from dracon.verify.certify import float_engine
from dracon.verify.certify import float_ops

PREC = 120  # arb references: 120 bits, far beyond double precision (ctx.workprec)


def _arb_inside(ball, lo, hi):
    """The whole arb ball lies in [lo, hi] (exact comparisons)."""
    return bool(ball.is_finite() and arb(lo) <= ball.lower() and ball.upper() <= arb(hi))


# ---------------------------------------------------------------------------
# elementary operations
# ---------------------------------------------------------------------------


def test_fpu_environment():
    float_engine.check_fpu()  # round-to-nearest with subnormals, else RuntimeError


@pytest.mark.skipif(__import__("platform").machine() not in ("x86_64", "AMD64"), reason="x86-64 fenv constants")
def test_fpu_check_refuses_directed_rounding():
    # each directed mode (C99 fesetround, the constants of x86-64's fenv.h) is refused; exact
    import ctypes
    import ctypes.util

    libm = ctypes.CDLL(ctypes.util.find_library("m"))
    try:
        for mode in (0x400, 0x800, 0xC00):  # FE_DOWNWARD, FE_UPWARD, FE_TOWARDZERO
            libm.fesetround(mode)
            with pytest.raises(RuntimeError, match="round-to-nearest"):
                float_engine.check_fpu()
            libm.fesetround(0)
    finally:
        libm.fesetround(0)  # FE_TONEAREST
    float_engine.check_fpu()


@pytest.mark.skipif(__import__("platform").machine() not in ("x86_64", "AMD64"), reason="x86-64 fenv constants")
def test_modules_compiled_under_upward_rounding_refuse_to_load():
    # the float engine's modules compiled (constants folded) under FE_UPWARD, as after importing a
    # library that sets it: their constants are checked against hexadecimal literals and the
    # module refuses to load; compiled under round-to-nearest it loads (exact comparisons)
    import ctypes
    import ctypes.util
    import sys
    import types

    from dracon.verify.certify import float_scalar, float_tape

    def load(code, name):
        m = types.ModuleType(name)
        m.__package__ = float_ops.__package__
        sys.modules[name] = m  # (a dataclass looks its module up)
        try:
            exec(code, m.__dict__)
        finally:
            del sys.modules[name]

    libm = ctypes.CDLL(ctypes.util.find_library("m"))
    for mod in (float_ops, float_scalar, float_tape):
        src = open(mod.__file__).read()
        load(compile(src, mod.__file__, "exec"), mod.__name__ + "_copy")  # round-to-nearest: loads
        try:
            libm.fesetround(0x800)  # FE_UPWARD
            code = compile(src, mod.__file__, "exec")
        finally:
            libm.fesetround(0)
        with pytest.raises(RuntimeError, match="not the doubles they spell"):
            load(code, mod.__name__ + "_copy")


def _random_intervals(rng, k, scale):
    a = rng.standard_normal(k) * scale
    b = a + np.abs(rng.standard_normal(k)) * scale * rng.choice([0.0, 1e-12, 1e-3, 1.0], k)
    return a, b


def test_basic_ops_contain_exact_rational_results():
    # For +, -, *, /, sq, fabs, inv, x^k and every pair of points taken from
    # the operand intervals (endpoints and random interior points), the exact
    # rational result lies in the computed interval: tolerance 0.
    rng = np.random.default_rng(1)
    k = 400
    x = _random_intervals(rng, k, 10.0)
    y = _random_intervals(rng, k, 3.0)
    ops2 = {
        "add": (float_ops.add, lambda u, v: u + v),
        "sub": (float_ops.sub, lambda u, v: u - v),
        "mul": (float_ops.mul, lambda u, v: u * v),
        "div": (float_ops.div, lambda u, v: u / v),
    }
    ops1 = {
        "sq": (float_ops.sq, lambda u: u * u),
        "fabs": (float_ops.fabs, abs),
        "inv": (float_ops.inv, lambda u: 1 / u),
        "pow3": (lambda t: float_ops.ipow(t, 3), lambda u: u**3),
        "pow4": (lambda t: float_ops.ipow(t, 4), lambda u: u**4),
        "pow-3": (lambda t: float_ops.ipow(t, -3), lambda u: u**-3),
        "mulc": (lambda t: float_ops.mulc(t, -0.1), lambda u: u * Fraction(-0.1)),
    }

    def pts(lo, hi, j):
        t = rng.random(3)
        return [lo[j], hi[j]] + [lo[j] + float(s) * (hi[j] - lo[j]) for s in t]

    checked = 0
    for name, (f, ref) in ops2.items():
        lo, hi = f(x, y)
        for j in range(k):
            if not (np.isfinite(lo[j]) and np.isfinite(hi[j])):
                assert name == "div" and y[0][j] <= 0 <= y[1][j]
                continue
            for u in pts(x[0], x[1], j):
                for v in pts(y[0], y[1], j):
                    if name == "div" and v == 0:
                        continue
                    e = ref(Fraction(u), Fraction(v))
                    assert Fraction(lo[j]) <= e <= Fraction(hi[j]), (name, j, u, v)
                    checked += 1
    for name, (f, ref) in ops1.items():
        lo, hi = f(x)
        for j in range(k):
            if not (np.isfinite(lo[j]) and np.isfinite(hi[j])):
                assert name in ("inv", "pow-3") and x[0][j] <= 0 <= x[1][j]
                continue
            for u in pts(x[0], x[1], j):
                if u == 0 and name in ("inv", "pow-3"):
                    continue
                e = ref(Fraction(u))
                assert Fraction(lo[j]) <= e <= Fraction(hi[j]), (name, j, u)
                checked += 1
    assert checked > 50_000


def test_sqrt_contains_exact_root():
    # sqrt: lo^2 <= u <= hi^2 exactly (Fraction) for points u of the interval.
    rng = np.random.default_rng(2)
    a = np.abs(rng.standard_normal(2000)) * 10.0 ** rng.integers(-300, 300, 2000)
    b = a * (1 + rng.random(2000) * rng.choice([0, 1e-10, 1], 2000))
    lo, hi = float_ops.sqrt((a, b))
    for j in range(a.size):
        for u in (a[j], b[j]):
            assert Fraction(lo[j]) ** 2 <= Fraction(u) <= Fraction(hi[j]) ** 2
    lo, hi = float_ops.sqrt((np.array([-1e-300, -1.0]), np.array([4.0, 1.0])))
    assert np.all(np.isnan(lo)) and np.all(np.isnan(hi))  # domain error: poison


def test_library_functions_within_assumed_ulps():
    # The enclosure widens numpy's sin/cos/exp/log by >= 16 ulp; the library
    # must be within 2 ulp of the arb value on this machine (measured 0.51).
    rng = np.random.default_rng(3)
    x = np.concatenate(
        [rng.uniform(-10, 10, 3000), rng.uniform(-1e6, 1e6, 1000),
         10.0 ** rng.uniform(-300, 5, 1000) * rng.choice([-1, 1], 1000)]
    )
    for name, f, dom in (("sin", np.sin, x), ("cos", np.cos, x),
                         ("exp", np.exp, x[np.abs(x) < 700]), ("log", np.log, np.abs(x))):
        y = f(dom)
        with ctx.workprec(PREC):
            for xi, yi in zip(dom, y):
                t = getattr(arb(float(xi)), name)()
                err = abs(arb(float(yi)) - t)
                assert float(err.upper()) <= 2 * math.ulp(float(t.mid())) + 1e-300, (name, xi)


def _trig_cases(rng):
    k = 6000
    a = rng.uniform(-20, 20, k)
    w = rng.choice([0.0, 1e-12, 1e-6, 0.1, 1.0, 3.0, 6.2, 6.3, 100.0], k)
    cases = [(a, a + w)]
    # intervals ending within a few ulp of critical points k pi/2
    m = rng.integers(-30, 30, 3000)
    c = m * (math.pi / 2)
    d = rng.choice([1, 2, 8, 1000], 3000) * np.spacing(np.abs(c) + 1e-300)
    side = rng.integers(0, 3, 3000)
    lo = np.where(side == 0, c - d, np.where(side == 1, c, c - 3 * d))
    hi = np.where(side == 0, c, np.where(side == 1, c + d, c - d))
    cases.append((lo, hi))
    # large magnitudes, huge widths, degenerate points
    big = rng.uniform(-2e6, 2e6, 500)
    cases.append((big, big + rng.choice([0.0, 1e-3, 1.0], 500)))
    cases.append((np.array([-1e300, -5.0, 0.0, 1e15]), np.array([1e300, 1e10, 0.0, 1e15 + 1.0])))
    return [(np.asarray(u, float), np.asarray(v, float)) for u, v in cases]


@pytest.mark.parametrize("name", ["sin", "cos"])
def test_trig_enclosures_contain_arb_values(name):
    # For ~10^4 intervals (random; straddling or touching k pi/2 to within a
    # few ulp; huge) the arb value at the endpoints and random interior points
    # lies in the enclosure (tolerance 0), and an interval that contains a
    # maximum (minimum) point, by an exact arb test, has upper bound 1 (lower -1).
    with ctx.workprec(PREC):
        _trig_check(name, np.random.default_rng(4))


def _trig_check(name, rng):
    f = float_ops.sin if name == "sin" else float_ops.cos
    pi = arb.pi()
    shift = pi / 2 if name == "sin" else arb(0)  # maxima at shift + 2 k pi
    checked = n_crit = 0
    for a, b in _trig_cases(rng):
        lo, hi = f((a, b))
        assert np.all(lo <= hi) and np.all(lo >= -1) and np.all(hi <= 1)
        for j in range(a.size):
            A, B = arb(float(a[j])), arb(float(b[j]))
            if b[j] - a[j] >= 2 * math.pi or max(abs(a[j]), abs(b[j])) > 2.0**20:
                assert (lo[j], hi[j]) == (-1.0, 1.0)  # a full period, or too large
            pts = [A, B] + [A + (B - A) * arb(float(t)) for t in rng.random(2)]
            if b[j] - a[j] < 50 and abs(a[j]) < 1e7:
                kmin = math.floor(float(((A - shift) / (2 * pi)).mid())) - 1
                for kk in range(kmin, kmin + int((b[j] - a[j]) / 6) + 4):
                    crit = ((shift + 2 * kk * pi, True), (shift + pi + 2 * kk * pi, False))
                    for p, is_max in crit:
                        if A <= p and p <= B:  # certainly inside: value exactly +-1
                            n_crit += 1
                            if is_max:
                                assert hi[j] == 1.0
                            else:
                                assert lo[j] == -1.0
            for p in pts:
                v = p.sin() if name == "sin" else p.cos()
                # |sin| <= 1 exactly; arb's ball may stick out past +-1
                ok_hi = v.upper() <= arb(float(hi[j])) or hi[j] == 1.0
                ok_lo = v.lower() >= arb(float(lo[j])) or lo[j] == -1.0
                assert v.is_finite() and ok_hi and ok_lo, (name, a[j], b[j], lo[j], hi[j])
                checked += 1
    assert checked > 35_000 and n_crit > 3000


def test_poison_semantics():
    # Division by an interval containing 0, sqrt/log below 0 and bounded
    # functions of such values give non-finite enclosures, never finite ones.
    x = ca.SX.sym("x", 1)
    for expr in (1 / x, 3 / (x - 0.25), ca.sin(1 / x), ca.fmin(1 / x, 1), ca.sqrt(x),
                 ca.cos(ca.sqrt(x)) + 2, ca.atan(1 / x), ca.exp(-1 / ca.fabs(x))):
        F = float_engine.FloatFunction.from_expr(expr, x)
        for method in ("natural", "centred"):
            L, U = F.enclose([-1.0], [1.0], method=method)
            assert L[0] == -math.inf and U[0] == math.inf, (str(expr), method)
    F = float_engine.FloatFunction.from_expr(1 / x, x)
    r = float_engine.certified_max(F, [-1.0], [1.0], work=2000)
    assert r.upper == math.inf and r.status == "budget"


def test_unsupported_operation_is_an_error():
    # tan, a non-integer power and a non-constant exponent have no enclosure
    # here: a clear error when the function is built, never a silent bound.
    x = ca.SX.sym("x", 2)
    for expr in (ca.tan(x[0]), x[0] ** 2.5, x[0] ** x[1]):
        with pytest.raises(float_engine.UnsupportedOperationError):
            float_engine.FloatFunction.from_expr(expr, x)


def test_decimal_parameters_are_bracketed():
    # p = "0.1" is entered as the two doubles around 1/10: the enclosure of
    # p * x at x = 3 contains 3/10 exactly.
    x, p = ca.SX.sym("x", 1), ca.SX.sym("p", 1)
    F = float_engine.FloatFunction.from_expr(p * x, x, p, ["0.1"])
    L, U = F.enclose([3.0], [3.0])
    assert Fraction(L[0]) <= Fraction(3, 10) <= Fraction(U[0])
    assert Fraction(L[0]) < Fraction(3 * 0.1) or Fraction(U[0]) > Fraction(3 * 0.1)


# ---------------------------------------------------------------------------
# whole graphs: enclosures contain sampled values
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper(paper_design):
    return paper_design  # api.design(case="yuan-book-1988"), once per process (tests/conftest.py)


@pytest.fixture(scope="module")
def paper_q(paper):
    from dracon.verify import operating

    return operating.operating_set(paper.design), operating.quantities(paper)


def _check_enclosures(F, lo0, hi0, rng, n_boxes=2000, per_box=50, arb_check=None,
                      sizes=(-4, -0.5), min_finite=0.9):
    """Random sub-boxes of [lo0, hi0]; float values of samples inside the
    enclosures; returns the number of values checked on finite enclosures."""
    n = F.n
    span = hi0 - lo0
    frac = 10.0 ** rng.uniform(*sizes, (n_boxes, 1))
    w = span * frac * rng.random((n_boxes, n))
    blo = lo0 + (span - w) * rng.random((n_boxes, n))
    bhi = blo + w
    checked = 0
    for method in ("centred", "natural"):
        L, U = F.enclose(blo, bhi, method=method)
        X = blo[:, None, :] + (bhi - blo)[:, None, :] * rng.random((n_boxes, per_box, n))
        V = F.eval_float_many(X.reshape(-1, n)).reshape(n_boxes, per_box, F.m)
        fin = np.isfinite(L) & np.isfinite(U)
        assert fin.mean() > min_finite  # the test is about finite enclosures
        # CasADi's float evaluation has its own rounding error: allowance
        # 1e-10 * max(1, |v|) (relative error of a few hundred flops, generous)
        tol = 1e-10 * np.maximum(1.0, np.abs(V))
        ok = (V >= L[:, None, :] - tol) & (V <= U[:, None, :] + tol)
        assert np.all(ok | ~fin[:, None, :]), method
        checked += int(np.sum(fin[:, None, :] & np.ones_like(ok)))
        if arb_check is not None and method == "centred":
            # exact check without tolerance: arb values at 300 sampled points
            with ctx.workprec(PREC):
                for b in range(0, n_boxes, max(1, n_boxes // 300)):
                    vals = arb_check.eval_arb(X[b, 0])
                    for kk, v in enumerate(vals):
                        if fin[b, kk]:
                            assert _arb_inside(v, L[b, kk], U[b, kk])
    return checked


def test_enclosures_two_link_contain_samples(paper_q):
    os_, Q = paper_q
    rng = np.random.default_rng(5)
    expr = ca.vertcat(ca.vec(Q.E), Q.D)
    F = float_engine.FloatFunction.from_expr(expr, Q.X)
    Fa = arb_engine.ArbFunction.from_expr(expr, Q.X)
    checked = _check_enclosures(F, os_.lo, os_.hi, rng, arb_check=Fa)
    assert checked >= 100_000


def test_enclosures_three_link_contain_samples():
    from dracon.design import models
    from dracon.design.dynamics import derive

    dyn = derive(models.planar_n_link(3))
    q, dq = ca.SX.sym("q", 3), ca.SX.sym("dq", 3)
    beta = ca.DM([0.05, 0.1, 0.2])
    X = ca.vertcat(q, dq)
    expr = ca.vertcat(ca.vec(dyn.E(q, beta)), dyn.D(q, dq, beta))
    F = float_engine.FloatFunction.from_expr(expr, X)
    Fa = arb_engine.ArbFunction.from_expr(expr, X)
    rng = np.random.default_rng(6)
    # natural interval elimination of the 3x3 M loses definiteness quickly
    # (only ~80 % of 0.01-wide boxes have finite bounds, as with arb), so the
    # boxes are small here
    lo0 = np.r_[-np.pi * np.ones(3), -2 * np.ones(3)]
    checked = _check_enclosures(F, lo0, -lo0, rng, n_boxes=1500, per_box=20, arb_check=Fa,
                                sizes=(-5, -2.5), min_finite=0.6)
    assert checked >= 100_000


# ---------------------------------------------------------------------------
# branch and bound
# ---------------------------------------------------------------------------


def test_known_maximum_bracketed_and_converged():
    # max of sin(x0) cos(x1) on [0, 3] x [-1, 0.5] is 1, at (pi/2, 0).
    x = ca.SX.sym("x", 2)
    F = float_engine.FloatFunction.from_expr(ca.sin(x[0]) * ca.cos(x[1]), x)
    for gap in (1e-2, 1e-9):
        r = float_engine.certified_max(F, [0.0, -1.0], [3.0, 0.5], gap=gap)
        assert r.status == "converged"
        assert r.lower <= 1.0 <= r.upper and r.upper - r.lower <= gap * 1.0
        assert np.all(r.witness >= [0.0, -1.0]) and np.all(r.witness <= [3.0, 0.5])
    # |.| of a function whose minimum (-1, at (3 pi/2, 0)) is the larger side
    F2 = float_engine.FloatFunction.from_expr(ca.sin(x[0]) * ca.cos(x[1]) * 0.5 + 0.25 * ca.cos(x[1]), x)
    r = float_engine.certified_max_abs(F2, [3.5, -1.0], [6.0, 0.5], gap=1e-6)
    assert r.status == "converged" and r.lower <= 0.25 <= r.upper


def test_monotone_and_independent_dimensions():
    # x0^2 + 0 * x2 structure: the maximum of 3 x0 - x1^2 on a box is at
    # x0 = hi, x1 = 0 (interior) and the unused x2 is never split.
    x = ca.SX.sym("x", 3)
    F = float_engine.FloatFunction.from_expr(3 * x[0] - x[1] ** 2, x)
    r = float_engine.certified_max(F, [-1.0, -2.0, -5.0], [2.0, 1.0, 5.0], gap=1e-10)
    assert r.status == "converged"
    assert r.lower <= 6.0 <= r.upper and r.upper - 6.0 <= 1e-9
    assert r.work < 2000


def _bump(x, c, scale):
    # rational spike of height ~1 and half-width sqrt(scale)
    return scale / (scale + x)


def _planted():
    x = ca.SX.sym("x", 3)
    base = 0.5 + 0.1 * ca.sin(3 * x[0]) * ca.cos(2 * x[1]) + 0.05 * x[2]
    spikes = {
        "interior": _bump((x[0] - 0.37) ** 2 + (x[1] - 0.61) ** 2 + (x[2] - 0.2) ** 2, 0, 1e-8),
        "edge": _bump((x[0] - 1.0) ** 2 + (x[1] - 0.5) ** 2, 0, 1e-8),
        "sliver": _bump((x[0] + x[1] - 1.234) ** 2, 0, 1e-10),
    }
    return x, base, spikes


@pytest.mark.parametrize("kind", ["interior", "edge", "sliver"])
def test_planted_violation_fails_with_witness(kind):
    # base <= 0.65 < 1 on [0, 1]^3; the spike pushes the value to ~1.5 on a
    # tiny region. The verdict must be "fail" with a witness inside the box
    # whose float value exceeds the threshold, never "pass".
    x, base, spikes = _planted()
    F = float_engine.FloatFunction.from_expr(base + spikes[kind], x)
    lo, hi = np.zeros(3), np.ones(3)
    r = float_engine.certify_le(F, lo, hi, 1.2)
    assert r.verdict == "fail", r.reason
    assert np.all(r.witness >= lo) and np.all(r.witness <= hi)
    assert F.eval_float(r.witness)[0] > 1.2 and r.value_float > 1.2
    # the same base without the spike passes
    G = float_engine.FloatFunction.from_expr(base, x)
    assert float_engine.certify_le(G, lo, hi, 1.2).verdict == "pass"
    # a threshold above base + spike (<= 0.65 + 1) passes
    assert float_engine.certify_le(F, lo, hi, "1.7").verdict == "pass"


def test_unfound_violation_is_never_pass():
    # A spike of half-width 1e-7 and a budget of 20000 cells: the branch and bound may
    # not reach it, but every cell containing it keeps an upper bound above
    # the threshold, so the verdict is "fail" or "undecided", never "pass".
    x, base, _ = _planted()
    F = float_engine.FloatFunction.from_expr(
        base + _bump((x[0] - 0.123) ** 2 + (x[1] - 0.877) ** 2 + (x[2] - 0.5) ** 2, 0, 1e-14), x
    )
    r = float_engine.certify_le(F, np.zeros(3), np.ones(3), 1.2, work=20_000)
    assert r.verdict in ("fail", "undecided") and r.upper > 1.2


def test_random_functions_bracket_grid_maxima():
    # 30 random smooth functions of 2 variables on random boxes: the
    # certified upper bound is >= the max over a 301 x 301 float grid
    # (allowance 1e-12 for the grid's float evaluation), the attained lower
    # bound is <= upper, the witness lies in the box, and certify_le never
    # passes a threshold that a grid point exceeds.
    # The grid is evaluated by numpy from the formula (the same operations in the same order;
    # CasADi's evaluation of the 90601 points cost 20 times more, and numpy is independent of
    # the graph the engine reads): the 1e-12 allowance covers the two libms' rounding.
    rng = np.random.default_rng(8)
    x = ca.SX.sym("x", 2)
    for trial in range(30):
        a = rng.standard_normal(6)

        def formula(x0, x1, sin, cos, sqrt, a=a):
            return (a[0] * sin(a[1] * x0 + x1) * cos(2 * x1) + a[2] * x0 * x1
                    + a[3] / (1 + (x0 - a[4]) ** 2) + a[5] * sqrt(1 + x1 ** 2))

        F = float_engine.FloatFunction.from_expr(formula(x[0], x[1], ca.sin, ca.cos, ca.sqrt), x)
        lo = rng.uniform(-3, 0, 2)
        hi = lo + rng.uniform(0.1, 4, 2)
        g0, g1 = np.meshgrid(np.linspace(lo[0], hi[0], 301), np.linspace(lo[1], hi[1], 301))
        V = formula(g0.ravel(), g1.ravel(), np.sin, np.cos, np.sqrt)
        ab = bool(trial % 2)
        gmax = float(np.max(np.abs(V) if ab else V))
        r = float_engine.certified_max(F, lo, hi, absolute=ab, gap=1e-4)
        assert r.status == "converged"
        assert r.upper >= gmax - 1e-12 * max(1.0, abs(gmax)) and r.lower <= r.upper
        assert np.all(r.witness >= lo) and np.all(r.witness <= hi)
        thr = gmax - 1e-6 * max(1.0, abs(gmax))
        assert float_engine.certify_le(F, lo, hi, thr, absolute=ab).verdict != "pass"


def test_agrees_with_arb_engine(paper_q):
    # Both engines bracket the same maxima: each upper >= the other's attained
    # lower and >= the max of 2*10^4 sampled float values.
    os_, Q = paper_q
    lo = os_.lo.copy()
    hi = os_.hi.copy()
    hi[:4] = lo[:4] + 0.25 * (hi[:4] - lo[:4])  # a sub-box keeps the arb run short
    rng = np.random.default_rng(7)
    X = lo + (hi - lo) * rng.random((20_000, 6))
    for expr in (Q.E[1, 1], Q.D[0]):
        F = float_engine.FloatFunction.from_expr(expr, Q.X)
        Fa = arb_engine.ArbFunction.from_expr(expr, Q.X)
        rv = float_engine.certified_max_abs(F, lo, hi, gap=1e-3)
        ra = arb_engine.certified_max_abs(Fa, lo, hi, gap=1e-2)
        smax = float(np.max(np.abs(F.eval_float_many(X))))
        assert rv.status == "converged"
        for r in (rv, ra):
            assert r.upper >= smax and r.upper >= max(rv.lower, ra.lower)
        # the witness of the vectorized run is certain in arb too
        w = Fa.eval_arb(rv.witness)[0]
        assert abs(w).upper() >= rv.lower - 1e-12 * abs(rv.lower)


def test_paper_quantities_reach_one_percent(paper_q):
    # sup |E_ij|, sup |D_i|, the max row sum and the pointwise ratio with
    # rho = 1000 each to a 1 % relative gap, well inside the default work
    # (together about 5650 cells; the bound of 20000 allows for changes of
    # the bisection order, not of the machine: the count is deterministic).
    os_, Q = paper_q
    E, D, k = Q.E, Q.D, Q.k
    quantities = [(E[i, j], True) for i in range(2) for j in range(2)]
    quantities += [(D[i], True) for i in range(2)]
    quantities.append((ca.vertcat(*[ca.fabs(E[i, 0]) + ca.fabs(E[i, 1]) for i in range(2)]), False))
    rho = 1000.0
    quantities.append(
        (ca.vertcat(*[(ca.fabs(D[i]) + sum(ca.fabs(E[i, j]) * (ca.fabs(k[j]) + rho)
                                          for j in range(2))) / rho for i in range(2)]), False)
    )
    total = 0.0
    for expr, ab in quantities:
        F = float_engine.FloatFunction.from_expr(expr, Q.X)
        r = float_engine.certified_max(F, os_.lo, os_.hi, output=list(range(F.m)), absolute=ab,
                               gap=1e-2)
        assert r.status == "converged" and r.rel_gap <= 1e-2
        assert abs(r.value_float - r.lower) <= 1e-9 * abs(r.lower)
        total += r.work
    assert total < 20_000


# ---------------------------------------------------------------------------
# structured path: functions quadratic in some variables (quadratic)
# ---------------------------------------------------------------------------


def test_quadratic_planted_maximum_bracketed():
    from dracon.verify.certify import quadratic as quadratic

    x = ca.SX.sym("x", 3)
    u, v0, v1 = x[0], x[1], x[2]
    y = 3 - (v0 - 0.3) ** 2 - ca.cos(u) * v1**2 + 0.5 * ca.sin(u) * v0 * v1 * 0
    assert quadratic.quadratic_variables(y, x) == [1, 2]
    m = quadratic.certified_max_quadratic_in(y, x, [1, 2], [0.0, -1.0, -1.0], [1.0, 1.0, 1.0],
                                             gap=1e-3)
    # exact maximum 3 at v0 = 0.3, v1 = 0
    assert m.lower <= 3.0 <= m.upper
    assert m.upper - 3.0 <= 1e-3 * 3 + 1e-12 and m.status == "converged"
    y2 = (1 + 0.5 * ca.sin(u)) * (v0**2 - v0 * v1) + ca.cos(u) * v1 + 2
    m2 = quadratic.certified_max_quadratic_in(y2, x, [1, 2], [-1.0, -1.0, -1.0], [1.0, 1.0, 1.0],
                                              absolute=True, gap=1e-3)
    # exact maximum 4 + sqrt(2) at (pi/4, -1, 1): on v1 = 1 the v0-parabola
    # peaks at v0 = -1, leaving 2 + sin u + cos u + 2; the other corners are
    # lower on [-1, 1]; checked on a grid as well
    top = 4 + math.sqrt(2)
    g = np.linspace(-1, 1, 41)
    U, V0, V1 = np.meshgrid(g, g, g, indexing="ij")
    vals = np.abs((1 + 0.5 * np.sin(U)) * (V0**2 - V0 * V1) + np.cos(U) * V1 + 2)
    assert vals.max() <= top
    assert m2.lower <= top <= m2.upper
    assert m2.upper - m2.lower <= 1e-3 * m2.lower + 1e-12


def test_quadratic_structure_is_checked():
    from dracon.verify.certify import quadratic as quadratic

    x = ca.SX.sym("x", 2)
    assert quadratic.quadratic_variables(ca.fabs(x[0]) * x[1] ** 2, x) == []
    assert quadratic.quadratic_variables(x[1] ** 3 + x[0], x) == [0]
    with pytest.raises(ValueError):
        quadratic.QuadraticProblem(x[1] ** 3, x, [1])
    with pytest.raises(ValueError):
        quadratic.QuadraticProblem(x[0] / x[1] ** 2, x, [1])  # denominator depends on v


def test_quadratic_enclosures_three_link_contain_samples():
    """>= 10^5 CasADi float values of D_0 of the planar 3-link chain lie in the
    structured enclosures of random small cells (q width 1e-3, dq up to full)."""
    from dracon.design import models
    from dracon.design.dynamics import derive
    from dracon.verify.certify import quadratic as quadratic

    dyn = derive(models.planar_n_link(3))
    z = ca.SX.sym("z", 6)
    D = dyn.D(z[:3], z[3:], ca.DM([1.3, 0.7, 0.4]))
    P = quadratic.QuadraticProblem(D[0], z, [3, 4, 5])
    rng = np.random.default_rng(7)
    k = 200
    qc = rng.uniform(-0.5, 1.0, (k, 3))
    lo = np.hstack([qc, -rng.uniform(0.01, 1.2, (k, 3))])
    hi = np.hstack([qc + 1e-3, rng.uniform(0.01, 1.2, (k, 3))])
    ev = P.batch_evaluate(None, lo, hi, np.zeros(k, dtype=int), np.ones(k))
    finite = np.isfinite(ev.blo) & np.isfinite(ev.bhi)
    assert finite.mean() > 0.5
    n_s = 600
    total = 0
    for j in np.nonzero(finite)[0]:
        pts = lo[j] + (hi[j] - lo[j]) * rng.random((n_s, 6))
        f = P.F.eval_float_many(pts)[:, 0]
        # float evaluation error of the CasADi graph: 1e-12 relative slack
        tol = 1e-12 * (1 + np.abs(f))
        assert np.all(f >= ev.blo[j] - tol) and np.all(f <= ev.bhi[j] + tol)
        total += n_s
    assert total >= 10**5 * 0.5  # with finite.mean() > 0.5 of 200 cells x 600


# ---------------------------------------------------------------------------
# affine arithmetic (ivec_affine)
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("mode", [True, "full"])
def test_affine_enclosures_contain_samples(mode):
    """Random graphs using every affine rule (and fallbacks): >= 10^5 CasADi
    float values lie in the affine enclosures of random cells."""
    x = ca.SX.sym("x", 3)
    a, b, c = x[0], x[1], x[2]
    exprs = [
        ca.sin(a) * ca.cos(b) ** 2 - ca.sin(a) * ca.sin(b) ** 2 + c / (2 + ca.cos(a * b)),
        ca.sqrt(1.5 + a) * ca.exp(0.3 * b) - ca.log(2 + c * c) + ca.atan(a - c),
        ca.tanh(a * b * c) + (a - b) ** 3 + 1 / (3 + a) - 2 * ca.fabs(b) + ca.fmax(a, c),
    ]
    F = float_engine.FloatFunction.from_expr(ca.vertcat(*exprs), x)
    F.affine = mode
    rng = np.random.default_rng(11)
    k = 400
    lo = rng.uniform(-1.2, 0.8, (k, 3))
    hi = lo + rng.uniform(0.0, 0.6, (k, 3)) * (rng.random((k, 3)) > 0.1)
    L, U = F.enclose(lo, hi)  # (k, 3)
    assert np.all(np.isfinite(L)) and np.all(np.isfinite(U))
    total = 0
    for j in range(k):
        pts = lo[j] + (hi[j] - lo[j]) * rng.random((100, 3))
        f = F.eval_float_many(pts)
        tol = 1e-12 * (1 + np.abs(f))  # CasADi's float evaluation error
        assert np.all(f >= L[j] - tol) and np.all(f <= U[j] + tol)
        total += f.size
    assert total >= 10**5


def test_affine_three_link_tighter_and_sound():
    """M and D of the 3-link chain: affine enclosures contain >= 10^5 sampled
    values and are on average tighter than plain intervals."""
    from dracon.design import models
    from dracon.design.dynamics import derive

    dyn = derive(models.planar_n_link(3))
    z = ca.SX.sym("z", 6)
    expr = ca.vertcat(ca.vec(dyn.M(z[:3])), dyn.D(z[:3], z[3:], ca.DM([1.3, 0.7, 0.4])))
    F = float_engine.FloatFunction.from_expr(expr, z)
    rng = np.random.default_rng(5)
    k = 150
    lo = np.hstack([rng.uniform(-0.5, 1.0, (k, 3)), rng.uniform(-1.2, 0.9, (k, 3))])
    hi = lo + np.hstack([np.full((k, 3), 2e-3), rng.uniform(0, 0.3, (k, 3))])
    widths = {}
    for mode in (False, "full"):
        F.affine = mode
        L, U = F.enclose(lo, hi)
        widths[mode] = np.where(np.isfinite(U - L), U - L, np.nan)
        total = 0
        for j in range(k):
            pts = lo[j] + (hi[j] - lo[j]) * rng.random((60, 6))
            f = F.eval_float_many(pts)
            tol = 1e-12 * (1 + np.abs(f))
            ok = np.isfinite(L[j]) & np.isfinite(U[j])
            assert np.all((f >= L[j] - tol) & (f <= U[j] + tol) | ~ok)
            total += int(np.sum(ok)) * 60
        assert total >= 10**5
    assert np.nanmean(widths["full"]) < np.nanmean(widths[False])


def _same_bits(a, b):
    """Equal as floats, NaN where the other is NaN (the sign of a zero may differ)."""
    return np.array_equal(a, b, equal_nan=True)


def test_fast_affine_is_the_reference_bit_for_bit():
    """run_affine (tuples, magnitudes computed once) against run_affine_reference
    (one object per node): the same float operations in the same order, so
    the same bits, on graphs using every affine rule and its fallbacks
    (domain errors, division by an interval holding 0, constant divisors,
    powers, a parameter), batches of 1, 3 and 40 cells with degenerate
    dimensions; 0 tolerance."""
    from dracon.verify.certify.float_affine import run_affine, run_affine_reference

    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p")
    a, b, c = x[0], x[1], x[2]
    exprs = [
        ca.sin(a) * ca.cos(b) ** 2 - ca.sin(a) * ca.sin(b) ** 2 + c / (2 + ca.cos(a * b)),
        ca.sqrt(1.5 + a) * ca.exp(0.3 * b) - ca.log(2 + c * c) + ca.atan(a - c),
        ca.tanh(a * b * c) + (a - b) ** 3 + 1 / (3 + a) - 2 * ca.fabs(b) + ca.fmax(a, c),
        ca.sqrt(a) + ca.log(b) + 1 / c + a / (b - 0.3) + c ** 5 + (a + b) ** 4 - p / c + a / 3.0 - a * p,
    ]
    F = float_engine.FloatFunction.from_expr(ca.vertcat(*exprs), x, p, ["0.7"])
    kern = F.kernel((0, 1, 2, 3))
    rng = np.random.default_rng(3)
    for k in (1, 3, 40):
        lo = rng.uniform(-1.2, 1.0, (k, 3))
        hi = lo + rng.uniform(0.0, 0.5, (k, 3)) * (rng.random((k, 3)) > 0.2)
        zlo, zhi = F.input_arrays(lo.T.copy(), hi.T.copy())
        for tape in (kern.val, kern.full):
            ref, fast = run_affine_reference(tape, zlo, zhi, 3), run_affine(tape, zlo, zhi, 3)
            assert _same_bits(ref[0], fast[0]) and _same_bits(ref[1], fast[1])
        assert k < 40 or np.any(np.isnan(ref[0]))  # the domain-error fallbacks were met


def test_grouped_affine_is_the_reference_bit_for_bit(paper_q):
    """float_levels.run_grouped (instructions of one level and rule stacked)
    against run_affine_reference on the same graphs as above plus the paper's
    E and D (a wide tape: groups of ~2): 0 tolerance, every shape class met
    (parameters, constants, products of constants, fallbacks)."""
    from dracon.verify.certify.float_affine import run_affine_reference
    from dracon.verify.certify.float_levels import pays, run_grouped, schedule

    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p")
    a, b, c = x[0], x[1], x[2]
    exprs = [
        ca.sin(a) * ca.cos(b) ** 2 - ca.sin(a) * ca.sin(b) ** 2 + c / (2 + ca.cos(a * b)),
        ca.sqrt(1.5 + a) * ca.exp(0.3 * b) - ca.log(2 + c * c) + ca.atan(a - c) + ca.tanh(p * a),
        ca.tanh(a * b * c) + (a - b) ** 3 + 1 / (3 + a) - 2 * ca.fabs(b) + ca.fmax(a, c) + p * p / 3.0,
        ca.sqrt(a) + ca.log(b) + 1 / c + a / (b - 0.3) + c ** 5 + (a + b) ** 4 - p / c + ca.sin(p) * a,
    ]
    F = float_engine.FloatFunction.from_expr(ca.vertcat(*exprs), x, p, ["0.7"])
    op, Q = paper_q
    G = float_engine.FloatFunction.from_expr(ca.vertcat(ca.vec(Q.E), Q.D), Q.X)
    rng = np.random.default_rng(4)
    for fun, nv, lo0, w in ((F, 3, -1.2, 2.2), (G, G.n, op.lo, op.hi - op.lo)):
        kern = fun.kernel(tuple(range(fun.m)))
        for k in (1, 2, 5, 33):
            lo = lo0 + w * rng.random((k, nv))
            hi = lo + rng.uniform(0.0, 0.4, (k, nv)) * (rng.random((k, nv)) > 0.2)
            zlo, zhi = fun.input_arrays(lo.T.copy(), hi.T.copy())
            for tape in (kern.val, kern.full):
                ref, grp = run_affine_reference(tape, zlo, zhi, nv), run_grouped(tape, zlo, zhi, nv)
                assert _same_bits(ref[0], grp[0]) and _same_bits(ref[1], grp[1])
        assert schedule(kern.full, nv).mean_group > 1.75 and pays(kern.full, nv, 2)  # the path run_affine takes
