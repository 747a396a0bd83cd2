"""Certified maximization of CasADi SX functions over boxes (python-flint arb).

What this module proves
-----------------------
For a function ``y(x)`` given as a CasADi SX graph and a box ``[lo, hi]`` of
doubles, :func:`certified_max` returns ``lower <= max_box objective <= upper``
(objective: one output, ``|output|``, or the max over several outputs):

- ``upper`` is rigorous. A branch and bound bisects the box into cells that
  cover it (children share the split coordinate, a double). Every cell gets
  an outward-rounded arb enclosure of the objective (see *Enclosures*). A
  cell is removed only if (a) its certified upper bound is <= a value that
  is certainly attained, or (b) the objective is C^1 there and certainly
  increases (gradient sign certain on the closed cell) towards a face that
  is inside the box, so no maximizer of the box lies in the cell
  (monotonicity test; a cell whose increasing face is on the box boundary
  is replaced by that face). The reported float is arb's upper endpoint
  rounded up (checked exactly against the endpoint, nudged with
  :func:`math.nextafter`). Cells that doubles cannot split any further stay
  in the bound.
- ``lower`` is attained: the lower endpoint of an arb enclosure of the
  objective at a point ``x`` of the box (cell centres, optional hint
  points), so ``objective(x) >= lower`` exactly. ``value_float`` is CasADi's
  own float value at ``x``, re-checked against the arb enclosure there and
  against ``upper`` (an independent evaluator).

Enclosures
----------
``"taylor"`` (default): every node of the graph of ``[y, dy/dx]`` is carried
as a first-order Taylor form ``v + a . (x - c)`` (arb ball ``v``, arb row
``a``; products and nonlinear functions push rigorous Lagrange remainders
into ``v``), so that linear correlations survive (plain intervals blow up on
the elimination CasADi uses for ``M^-1``). The bound of ``y`` is the range of
its form, intersected with a second-order centred bound built from the forms
of the gradient (exact parabola per coordinate, ``|H_ij| r_i r_j`` for the
cross terms). ``"affine"``: the Taylor form of ``y`` only. ``"centred"``:
natural interval extension intersected with the mean-value form
``y(c) + J(X) (X - c)``. ``"natural"``: plain intervals.

Which function is certified
---------------------------
CasADi stores every constant as a double, and folds constant subexpressions
in double arithmetic when the graph is built. Each stored double is entered
into arb exactly (``arb(float)``), so the certificate is for the real-valued
function defined by the SX graph *with its double constants*, evaluated in
exact real arithmetic (the double-valued model). A decimal such as 9.81 or
0.001 in a design file was already rounded to the nearest double before it
reached the model. Parameters that should be exact decimals can be kept out
of the graph and passed as ``fixed`` values (e.g. ``{"beta": ["0.012",
"0.012"]}``); those are entered as arb balls containing the decimal.

Undefined points are never bounded finitely: an enclosure that is not finite
(division by an interval containing zero, log or sqrt of an interval reaching
below zero, ...) makes the cell's bound ``inf``. Operations with a bounded
range (sin, cos, atan, tanh, sign, erf, exp, division, comparisons) return
NaN when an input is not finite ("poison" semantics), so such a cell cannot
become finite further down the graph. Only ``if_else`` with a condition that
is exactly 0 discards its other branch, as the generated C code does.
Consequence: ``sqrt``/``log`` exactly at the edge of their domain (e.g.
``sqrt(x)`` with ``x`` down to 0) give non-finite enclosures (undecided).

Smoothness
----------
The mean-value and second-order forms need the function locally Lipschitz
with the gradient enclosure containing its (Clarke) generalized gradient:
true for graphs of smooth elementary functions on their domains plus
``fabs``, ``fmin``, ``fmax``. They are switched off when the function graph
contains a jump (comparison, ``if_else``, ``sign``, ``atan2`` with its branch
cut): ``IntervalFunction.smooth``. The monotonicity test needs C^1 and is
also off when the graph contains ``fabs``/``fmin``/``fmax`` (use
``absolute=True`` for ``|y|`` of a C^1 ``y`` instead).
"""

from __future__ import annotations

import heapq
import math
import threading
import time
from dataclasses import dataclass, field
from fractions import Fraction

import casadi as ca
import numpy as np
from flint import arb, arb_mat, ctx

__all__ = [
    "METHODS",
    "IntervalFunction",
    "MaxResult",
    "LeResult",
    "UnsupportedOperationError",
    "certified_max",
    "certified_max_abs",
    "certify_le",
    "arb_upper_float",
    "arb_lower_float",
    "to_arb",
]

_INF = math.inf
ZERO = arb(0)
ONE = arb(1)
TWO = arb(2)
NAN = arb.nan()
# Radii of arb balls are stored with a 30-bit mantissa rounded up, so a ball
# is slightly wider than the interval it was made from; nonnegative_part()
# clips the negative side when the value is known to be >= 0.
_UNIT = arb(0.5, 0.5).nonnegative_part()  # contains [0, 1]
_PM1 = arb(0, 1)  # contains [-1, 1]
_NEG01 = -_UNIT  # contains [-1, 0]


class UnsupportedOperationError(ValueError):
    """The SX graph contains an operation the interval evaluator cannot enclose."""


# ---------------------------------------------------------------------------
# Conversions
# ---------------------------------------------------------------------------


def arb_upper_float(b):
    """A double >= every real number in the ball ``b``.

    Parameters
    ----------
    b : flint.arb

    Returns
    -------
    float
        ``inf`` if ``b`` is not finite (NaN or infinite radius). Otherwise
        arb's upper endpoint (an exact arb), converted to a double and nudged
        up with :func:`math.nextafter` until the comparison with the exact
        endpoint proves it is not below.
    """
    if not b.is_finite():
        return _INF
    u = b.upper()
    x = float(u)
    if math.isnan(x):
        return _INF
    while arb(x) < u:  # exact comparison of two exact numbers
        x = math.nextafter(x, _INF)
    return x


def arb_lower_float(b):
    """A double <= every real number in the ball ``b`` (``-inf`` if not finite)."""
    if not b.is_finite():
        return -_INF
    lo = b.lower()
    x = float(lo)
    if math.isnan(x):
        return -_INF
    while arb(x) > lo:
        x = math.nextafter(x, -_INF)
    return x


def to_arb(v):
    """An arb ball that contains the number ``v`` exactly.

    Parameters
    ----------
    v : float, int, str, fractions.Fraction or flint.arb
        A float is taken as the exact binary number it is; a str such as
        ``"0.012"`` as the decimal it spells (arb's decimal parser returns a
        ball containing it); a Fraction as the rational.

    Returns
    -------
    flint.arb
    """
    if isinstance(v, arb):
        return v
    if isinstance(v, bool):
        raise TypeError("bool is not a number here")
    if isinstance(v, (int, np.integer)):
        return arb(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if not math.isfinite(v):
            raise ValueError(f"non-finite value {v!r}")
        return arb(v)
    if isinstance(v, Fraction):
        return arb(v.numerator) / arb(v.denominator)
    if isinstance(v, str):
        b = arb(v)
        if not b.is_finite():
            raise ValueError(f"non-finite value {v!r}")
        return b
    raise TypeError(f"cannot enter {type(v).__name__} exactly as a number")


def _nearest_float(b):
    return float(b.mid())


# ---------------------------------------------------------------------------
# Interval versions of the CasADi operations (arb balls)
# ---------------------------------------------------------------------------


def _sq(x):
    """Tight square: [min|x|^2, max|x|^2] (x * x would be [-r^2, r^2] around 0)."""
    if x.is_exact():
        return x * x
    if not x.is_finite():
        return NAN
    a = x.abs_lower()
    b = x.abs_upper()
    return (a * a).union(b * b).nonnegative_part()


def _fabs(x):
    """Tight |x| (arb's abs of a ball around 0 keeps a negative part)."""
    if not x.is_finite():
        return NAN
    return abs(x).nonnegative_part()


def _pow_exact_int(a, k):
    """a ** k for an exact ball a and int k >= 1, by repeated squaring."""
    r = None
    base = a
    while k:
        if k & 1:
            r = base if r is None else r * base
        k >>= 1
        if k:
            base = base * base
    return r


def _ipow(x, k):
    """x ** k for an int exponent k, tight (arb's own pow is loose on balls)."""
    if not x.is_finite():
        return NAN
    if k == 0:
        return ONE  # CasADi: pow(x, 0) = 1 for every finite x
    if k < 0:
        p = _ipow(x, -k)
        return ONE / p if p.is_finite() else NAN
    if k == 1:
        return x
    if k == 2:
        return _sq(x)
    if k % 2 == 0:
        lo, hi = _pow_exact_int(x.abs_lower(), k), _pow_exact_int(x.abs_upper(), k)
        return lo.union(hi).nonnegative_part()
    return _pow_exact_int(x.lower(), k).union(_pow_exact_int(x.upper(), k))


def _pow(x, y):
    if not (x.is_finite() and y.is_finite()):
        return NAN
    if y.is_exact() and y.is_integer() and abs(y) <= 1024:
        return _ipow(x, int(y.unique_fmpz()))
    return x**y  # real power: NaN when x may be < 0, as in the reals


def _fmax(a, b):
    if not (a.is_finite() and b.is_finite()):
        return NAN
    la, lb, ua, ub = a.lower(), b.lower(), a.upper(), b.upper()
    return (la if la >= lb else lb).union(ua if ua >= ub else ub)


def _fmin(a, b):
    if not (a.is_finite() and b.is_finite()):
        return NAN
    la, lb, ua, ub = a.lower(), b.lower(), a.upper(), b.upper()
    return (la if la <= lb else lb).union(ua if ua <= ub else ub)


def _sign(a):
    if not a.is_finite():
        return NAN
    if a > 0:
        return ONE
    if a < 0:
        return -ONE
    if a == 0:  # exact zero: CasADi sign(0) = 0
        return ZERO
    if a >= 0:
        return _UNIT
    if a <= 0:
        return _NEG01
    return _PM1


def _lt(a, b):
    if not (a.is_finite() and b.is_finite()):
        return NAN
    if a < b:
        return ONE
    if a >= b:
        return ZERO
    return _UNIT


def _le(a, b):
    if not (a.is_finite() and b.is_finite()):
        return NAN
    if a <= b:
        return ONE
    if a > b:
        return ZERO
    return _UNIT


def _eq(a, b):
    if not (a.is_finite() and b.is_finite()):
        return NAN
    if a == b:  # true only when both are exact and equal
        return ONE
    if a != b:  # true only when the balls are disjoint
        return ZERO
    return _UNIT


def _ne(a, b):
    r = _eq(a, b)
    return r if r is NAN else ONE - r


def _truth(a):
    """1 if a is certainly nonzero, 0 if exactly zero, None if undecided."""
    if a != 0:
        return 1
    if a == 0:
        return 0
    return None


def _not(a):
    if not a.is_finite():
        return NAN
    t = _truth(a)
    return _UNIT if t is None else (ZERO if t else ONE)


def _and(a, b):
    if not (a.is_finite() and b.is_finite()):
        return NAN
    ta, tb = _truth(a), _truth(b)
    if ta == 0 or tb == 0:
        return ZERO
    if ta == 1 and tb == 1:
        return ONE
    return _UNIT


def _or(a, b):
    if not (a.is_finite() and b.is_finite()):
        return NAN
    ta, tb = _truth(a), _truth(b)
    if ta == 1 or tb == 1:
        return ONE
    if ta == 0 and tb == 0:
        return ZERO
    return _UNIT


def _if_else_zero(c, x):
    if not c.is_finite():
        return NAN
    t = _truth(c)
    if t == 0:
        return ZERO
    if not x.is_finite():
        return NAN
    if t == 1:
        return x
    return x.union(ZERO)


def _guard1(method):
    def g(a):
        return method(a) if a.is_finite() else NAN

    return g


def _monotone(f, lo_dom, hi_dom):
    """Tight range of a monotone function on [lo_dom, hi_dom] from the two
    endpoints of the ball (arb's own ball evaluation of e.g. acosh is loose or
    NaN on wide balls); NaN if the ball leaves the closed domain."""

    def g(x):
        if not x.is_finite():
            return NAN
        a, b = x.lower(), x.upper()
        if (lo_dom is not None and a < lo_dom) or (hi_dom is not None and b > hi_dom):
            return NAN
        fa, fb = f(a), f(b)
        if not (fa.is_finite() and fb.is_finite()):
            return NAN
        return fa.union(fb)

    return g


_ASIN = _monotone(arb.asin, -ONE, ONE)
_ACOS = _monotone(arb.acos, -ONE, ONE)
_ACOSH = _monotone(arb.acosh, ONE, None)
_ATANH = _monotone(arb.atanh, -ONE, ONE)
_ASINH = _monotone(arb.asinh, None, None)


def _atan2(y, x):
    if not (y.is_finite() and x.is_finite()):
        return NAN
    return arb.atan2(y, x)


def _div(a, b):
    return a / b if b.is_finite() else NAN


def _inv(a):
    return ONE / a if a.is_finite() else NAN


def _hypot(a, b):
    return (_sq(a) + _sq(b)).sqrt()


# op code -> (arity, python source template or None, callable, jump?)
# "jump" marks operations with discontinuities: if the *function* graph
# contains one, the mean-value form is not valid and is switched off.
_G = _guard1
_OPS = {
    ca.OP_ASSIGN: (1, "{0}", lambda a: a, False),
    ca.OP_ADD: (2, "{0} + {1}", lambda a, b: a + b, False),
    ca.OP_SUB: (2, "{0} - {1}", lambda a, b: a - b, False),
    ca.OP_MUL: (2, "{0} * {1}", lambda a, b: a * b, False),
    ca.OP_DIV: (2, "({0} / {1} if {1}.is_finite() else NAN)", _div, False),
    ca.OP_NEG: (1, "-{0}", lambda a: -a, False),
    ca.OP_TWICE: (1, "{0} * TWO", lambda a: a * TWO, False),
    ca.OP_INV: (1, "(ONE / {0} if {0}.is_finite() else NAN)", _inv, False),
    ca.OP_SQ: (1, "_sq({0})", _sq, False),
    ca.OP_SQRT: (1, "{0}.sqrt()", lambda a: a.sqrt(), False),
    ca.OP_FABS: (1, "_fabs({0})", _fabs, False),
    ca.OP_SIN: (1, "({0}.sin() if {0}.is_finite() else NAN)", _G(arb.sin), False),
    ca.OP_COS: (1, "({0}.cos() if {0}.is_finite() else NAN)", _G(arb.cos), False),
    ca.OP_TAN: (1, "_tan({0})", _G(arb.tan), False),
    ca.OP_EXP: (1, "_exp({0})", _G(arb.exp), False),
    ca.OP_LOG: (1, "{0}.log()", lambda a: a.log(), False),
    ca.OP_ASIN: (1, "_asin({0})", _ASIN, False),
    ca.OP_ACOS: (1, "_acos({0})", _ACOS, False),
    ca.OP_ATAN: (1, "_atan({0})", _G(arb.atan), False),
    ca.OP_SINH: (1, "_sinh({0})", _G(arb.sinh), False),
    ca.OP_COSH: (1, "_cosh({0})", _G(arb.cosh), False),
    ca.OP_TANH: (1, "_tanh({0})", _G(arb.tanh), False),
    ca.OP_ASINH: (1, "_asinh({0})", _ASINH, False),
    ca.OP_ACOSH: (1, "_acosh({0})", _ACOSH, False),
    ca.OP_ATANH: (1, "_atanh({0})", _ATANH, False),
    ca.OP_ERF: (1, "_erf({0})", _G(arb.erf), False),
    ca.OP_LOG1P: (1, "_log1p({0})", _G(arb.log1p), False),
    ca.OP_EXPM1: (1, "_expm1({0})", _G(arb.expm1), False),
    ca.OP_POW: (2, "_pow({0}, {1})", _pow, False),
    ca.OP_CONSTPOW: (2, "_pow({0}, {1})", _pow, False),
    ca.OP_FMAX: (2, "_fmax({0}, {1})", _fmax, False),
    ca.OP_FMIN: (2, "_fmin({0}, {1})", _fmin, False),
    ca.OP_HYPOT: (2, "_hypot({0}, {1})", _hypot, False),
    ca.OP_ATAN2: (2, "_atan2({0}, {1})", _atan2, True),  # branch cut
    ca.OP_SIGN: (1, "_sign({0})", _sign, True),
    ca.OP_LT: (2, "_lt({0}, {1})", _lt, True),
    ca.OP_LE: (2, "_le({0}, {1})", _le, True),
    ca.OP_EQ: (2, "_eq({0}, {1})", _eq, True),
    ca.OP_NE: (2, "_ne({0}, {1})", _ne, True),
    ca.OP_NOT: (1, "_not({0})", _not, True),
    ca.OP_AND: (2, "_and({0}, {1})", _and, True),
    ca.OP_OR: (2, "_or({0}, {1})", _or, True),
    ca.OP_IF_ELSE_ZERO: (2, "_if_else_zero({0}, {1})", _if_else_zero, True),
}
_OP_NAMES = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}

_NAMESPACE = {
    "NAN": NAN,
    "ONE": ONE,
    "TWO": TWO,
    "ZERO": ZERO,
    "_sq": _sq,
    "_fabs": _fabs,
    "_ipow": _ipow,
    "_pow": _pow,
    "_fmax": _fmax,
    "_fmin": _fmin,
    "_hypot": _hypot,
    "_atan2": _atan2,
    "_sign": _sign,
    "_lt": _lt,
    "_le": _le,
    "_eq": _eq,
    "_ne": _ne,
    "_not": _not,
    "_and": _and,
    "_or": _or,
    "_if_else_zero": _if_else_zero,
}
for _name in "tan exp atan sinh cosh tanh erf log1p expm1".split():
    _NAMESPACE["_" + _name] = _G(getattr(arb, _name))
_NAMESPACE.update(_asin=_ASIN, _acos=_ACOS, _asinh=_ASINH, _acosh=_ACOSH, _atanh=_ATANH)


# ---------------------------------------------------------------------------
# First-order Taylor forms ("affine" method)
# ---------------------------------------------------------------------------
#
# A node is a pair (v, a): v an arb ball, a an arb_mat (1, d) of balls or None
# (no linear part). With delta = x - c over the cell (|delta_i| <= r_i) it
# encloses the node's value as
#     value(x) in { w + alpha . delta : w in v, alpha in a }.
# The linear part keeps the correlation between subexpressions (the
# dependency problem of plain intervals, fatal for M^-1 computed by
# elimination); products and nonlinear functions push their second-order
# terms into v with rigorous remainder bounds:
#   (v + a.d)(w + b.d) in v w + (a.R)(b.R) + (v b + w a).d
#   g(u) in g(u0) + g'(u0)(v - u0) + g''(U)/2 T^2 + g'(u0) a.d
# where R = (0 +/- r_i) so that a.R encloses a.d, U = v + a.R is the range of
# u, u0 = mid(v) (exact) and T = (v - u0) + a.R encloses u - u0 (Taylor with
# Lagrange remainder, xi between u0 and u, both in the interval U).
# Operations without a rule (or outside the rule's domain) use the plain
# range g(U) with no linear part, which is always a valid enclosure.

_HALF = arb(0.5)
_POISON = (NAN, None)


def _rng(u, R):
    v, a = u
    return v if a is None else v + (a * R)[0, 0]


def _aadd(u, w):
    a, b = u[1], w[1]
    return (u[0] + w[0], b if a is None else (a if b is None else a + b))


def _asub(u, w):
    a, b = u[1], w[1]
    return (u[0] - w[0], (None if b is None else -b) if a is None else (a if b is None else a - b))


def _aneg(u):
    return (-u[0], None if u[1] is None else -u[1])


def _atwice(u):
    return (u[0] * TWO, None if u[1] is None else u[1] * TWO)


def _amul(u, w, R):
    v, a = u
    x, b = w
    if a is None:
        return (v * x, None if b is None else b * v)
    if b is None:
        return (v * x, a * x)
    return (v * x + (a * R)[0, 0] * (b * R)[0, 0], b * v + a * x)


def _asq(u, R):
    v, a = u
    if a is None:
        return (_sq(v), None)
    return (_sq(v) + _sq((a * R)[0, 0]), a * (v * TWO))


def _aun(u, R, rule):
    """g(u) for a unary rule (g01, g2, grange, domain)."""
    g01, g2, grange, domain = rule
    v, a = u
    if a is None:
        return (grange(v) if v.is_finite() else NAN, None)
    La = (a * R)[0, 0]
    U = v + La
    if not U.is_finite():
        return _POISON
    if domain is not None and not domain(U):
        return (grange(U), None)  # NaN if U leaves the real domain
    u0 = v.mid()
    g0, g1 = g01(u0)
    T = (v - u0) + La
    vn = g0 + g1 * (v - u0) + g2(U) * _sq(T) * _HALF
    if vn.rad() > U.rad():  # cheap test first: remainder large?
        nat = grange(U)
        if nat.is_finite() and nat.rad() < vn.rad():
            # the uncertainty alone exceeds the plain range: wide cell,
            # the linear part is useless here
            return (nat, None)
    return (vn, a * g1)


def _sc(u0):
    return u0.sin_cos()


def _cs(u0):
    s, c = u0.sin_cos()
    return c, -s


def _tan01(u0):
    t = u0.tan()
    return t, ONE + t * t


def _tan2(U):
    t = U.tan()
    return TWO * t * (ONE + _sq(t))


def _exp01(u0):
    e = u0.exp()
    return e, e


def _sqrt01(u0):
    s = u0.sqrt()
    return s, ONE / (TWO * s)


def _tanh01(u0):
    t = u0.tanh()
    return t, ONE - t * t


def _tanh2(U):
    t = U.tanh()
    return -TWO * t * (ONE - _sq(t))


def _asin01(u0):
    return u0.asin(), ONE / (ONE - u0 * u0).sqrt()


def _acos01(u0):
    return u0.acos(), -ONE / (ONE - u0 * u0).sqrt()


def _asin2(U):
    q = ONE - _sq(U)
    return U / (q * q.sqrt())


def _asinh2(U):
    q = ONE + _sq(U)
    return -U / (q * q.sqrt())


def _acosh2(U):
    q = _sq(U) - ONE
    return -U / (q * q.sqrt())


_TWO_OVER_SQRT_PI = TWO / arb.pi().sqrt()


def _erf01(u0):
    return u0.erf(), _TWO_OVER_SQRT_PI * (-(u0 * u0)).exp()


def _pos(U):
    return U > 0


def _nonzero(U):
    return U > 0 or U < 0


def _inside1(U):
    return U > -1 and U < 1


def _gt1(U):
    return U > 1


def _gtm1(U):
    return U > -1


_RULES = {
    ca.OP_SIN: (_sc, lambda U: -U.sin(), arb.sin, None),
    ca.OP_COS: (_cs, lambda U: -U.cos(), arb.cos, None),
    ca.OP_TAN: (_tan01, _tan2, arb.tan, None),
    ca.OP_EXP: (_exp01, arb.exp, arb.exp, None),
    ca.OP_LOG: (lambda u0: (u0.log(), ONE / u0), lambda U: -ONE / _sq(U), arb.log, _pos),
    ca.OP_SQRT: (_sqrt01, lambda U: -ONE / (4 * U * U.sqrt()), arb.sqrt, _pos),
    ca.OP_INV: (
        lambda u0: (ONE / u0, -ONE / (u0 * u0)),
        lambda U: TWO / _ipow(U, 3),
        lambda U: ONE / U,
        _nonzero,
    ),
    ca.OP_ATAN: (
        lambda u0: (u0.atan(), ONE / (ONE + u0 * u0)),
        lambda U: -TWO * U / _sq(ONE + _sq(U)),
        arb.atan,
        None,
    ),
    ca.OP_SINH: (lambda u0: u0.sinh_cosh(), arb.sinh, arb.sinh, None),
    ca.OP_COSH: (lambda u0: u0.sinh_cosh()[::-1], arb.cosh, arb.cosh, None),
    ca.OP_TANH: (_tanh01, _tanh2, arb.tanh, None),
    ca.OP_ASIN: (_asin01, _asin2, _ASIN, _inside1),
    ca.OP_ACOS: (_acos01, lambda U: -_asin2(U), _ACOS, _inside1),
    ca.OP_ASINH: (
        lambda u0: (u0.asinh(), ONE / (ONE + u0 * u0).sqrt()),
        _asinh2,
        _ASINH,
        None,
    ),
    ca.OP_ACOSH: (
        lambda u0: (u0.acosh(), ONE / (u0 * u0 - ONE).sqrt()),
        _acosh2,
        _ACOSH,
        _gt1,
    ),
    ca.OP_ATANH: (
        lambda u0: (u0.atanh(), ONE / (ONE - u0 * u0)),
        lambda U: TWO * U / _sq(ONE - _sq(U)),
        _ATANH,
        _inside1,
    ),
    ca.OP_ERF: (
        _erf01,
        lambda U: -TWO * _TWO_OVER_SQRT_PI * U * (-_sq(U)).exp(),
        arb.erf,
        None,
    ),
    ca.OP_LOG1P: (
        lambda u0: (u0.log1p(), ONE / (ONE + u0)),
        lambda U: -ONE / _sq(ONE + U),
        arb.log1p,
        _gtm1,
    ),
    ca.OP_EXPM1: (lambda u0: (u0.expm1(), u0.exp()), arb.exp, arb.expm1, None),
}


def _ipow_rule(k):
    """Taylor rule of u -> u**k for an int k (k not in {0, 1, 2})."""

    def g01(u0):
        p = _ipow(u0, k - 1)
        return p * u0, p * k

    def g2(U):
        return _ipow(U, k - 2) * (k * (k - 1))

    return (g01, g2, lambda U: _ipow(U, k), None if k > 0 else _nonzero)


_IPOW_RULES = {}


def _aipow(u, k, R):
    if k == 0:
        return (ONE if _rng(u, R).is_finite() else NAN, None)
    if k == 1:
        return u
    if k == 2:
        return _asq(u, R)
    rule = _IPOW_RULES.get(k)
    if rule is None:
        rule = _IPOW_RULES[k] = _ipow_rule(k)
    return _aun(u, R, rule)


def _ainv(u, R):
    return _aun(u, R, _RULES[ca.OP_INV])


def _adiv(u, w, R):
    x, b = w
    if b is None:
        if not (x > 0 or x < 0) or not x.is_finite():
            return _POISON
        ix = ONE / x
        return (u[0] * ix, None if u[1] is None else u[1] * ix)
    return _amul(u, _ainv(w, R), R)


def _apow(u, w, R):
    """u ** w for a non-constant exponent: exp(w log u), real for u > 0."""
    return _aun(_amul(w, _aun(u, R, _RULES[ca.OP_LOG]), R), R, _RULES[ca.OP_EXP])


# Per-thread count of kinks (fabs / fmin / fmax whose argument straddles the
# kink) met during one affine evaluation: the monotonicity test needs C^1.
_TLS = threading.local()


def _kink():
    _TLS.kinks = getattr(_TLS, "kinks", 0) + 1


def _afabs(u, R):
    U = _rng(u, R)
    if not U.is_finite():
        return _POISON
    if U >= 0:
        return u
    if U <= 0:
        return _aneg(u)
    _kink()
    return (_fabs(U), None)


def _afmax(u, w, R):
    U, W = _rng(u, R), _rng(w, R)
    if not (U.is_finite() and W.is_finite()):
        return _POISON
    if U >= W:
        return u
    if W >= U:
        return w
    _kink()
    return (_fmax(U, W), None)


def _afmin(u, w, R):
    U, W = _rng(u, R), _rng(w, R)
    if not (U.is_finite() and W.is_finite()):
        return _POISON
    if U <= W:
        return u
    if W <= U:
        return w
    _kink()
    return (_fmin(U, W), None)


def _ahypot(u, w, R):
    return _aun(_aadd(_asq(u, R), _asq(w, R)), R, _RULES[ca.OP_SQRT])


def _aatan2(y, x, R):
    X = _rng(x, R)
    if X > 0:  # atan2(y, x) = atan(y / x) for x > 0: smooth, keep the linear part
        return _aun(_adiv(y, x, R), R, _RULES[ca.OP_ATAN])
    return (_atan2(_rng(y, R), X), None)


def _a0(f, u, R):
    """Range-only evaluation of a piecewise constant unary operation."""
    return (f(_rng(u, R)), None)


def _a02(f, u, w, R):
    return (f(_rng(u, R), _rng(w, R)), None)


def _aifz(c, x, R):
    C = _rng(c, R)
    if not C.is_finite():
        return _POISON
    t = _truth(C)
    if t == 0:
        return (ZERO, None)
    if t == 1:
        return x
    return (_if_else_zero(C, _rng(x, R)), None)


# op code -> template of the affine evaluation
_AFF = {
    ca.OP_ASSIGN: "{0}",
    ca.OP_ADD: "_aadd({0}, {1})",
    ca.OP_SUB: "_asub({0}, {1})",
    ca.OP_MUL: "_amul({0}, {1}, R)",
    ca.OP_DIV: "_adiv({0}, {1}, R)",
    ca.OP_NEG: "_aneg({0})",
    ca.OP_TWICE: "_atwice({0})",
    ca.OP_INV: "_ainv({0}, R)",
    ca.OP_SQ: "_asq({0}, R)",
    ca.OP_FABS: "_afabs({0}, R)",
    ca.OP_POW: "_apow({0}, {1}, R)",
    ca.OP_CONSTPOW: "_apow({0}, {1}, R)",
    ca.OP_FMAX: "_afmax({0}, {1}, R)",
    ca.OP_FMIN: "_afmin({0}, {1}, R)",
    ca.OP_HYPOT: "_ahypot({0}, {1}, R)",
    ca.OP_ATAN2: "_aatan2({0}, {1}, R)",
    ca.OP_SIGN: "_a0(_sign, {0}, R)",
    ca.OP_NOT: "_a0(_not, {0}, R)",
    ca.OP_LT: "_a02(_lt, {0}, {1}, R)",
    ca.OP_LE: "_a02(_le, {0}, {1}, R)",
    ca.OP_EQ: "_a02(_eq, {0}, {1}, R)",
    ca.OP_NE: "_a02(_ne, {0}, {1}, R)",
    ca.OP_AND: "_a02(_and, {0}, {1}, R)",
    ca.OP_OR: "_a02(_or, {0}, {1}, R)",
    ca.OP_IF_ELSE_ZERO: "_aifz({0}, {1}, R)",
}
for _op in _RULES:
    _AFF.setdefault(_op, "_aun({0}, R, RULES[%d])" % _op)


_ANAMESPACE = dict(_NAMESPACE)
for _f in (
    _aadd, _asub, _aneg, _atwice, _amul, _asq, _aun, _aipow, _ainv, _adiv, _apow,
    _afabs, _afmax, _afmin, _ahypot, _aatan2, _a0, _a02, _aifz,
):
    _ANAMESPACE[_f.__name__] = _f
_ANAMESPACE["RULES"] = _RULES
_ANAMESPACE["ZNODE"] = (ZERO, None)

# ---------------------------------------------------------------------------
# Tape: a CasADi SX algorithm as a list of (op, out, in1, in2) tuples
# ---------------------------------------------------------------------------

_IN, _OUT, _CONST, _SQ_MUL, _IPOW = "in", "out", "const", "sqmul", "ipow"


@dataclass
class _Tape:
    """A compiled CasADi SX algorithm.

    ``ops`` holds tuples ``(op, out, a, b)``: ``op`` is a CasADi op code, or
    ``"in"`` (``w[out] = z[a]``), ``"out"`` (``y[out] = w[a]``), ``"const"``
    (``w[out] = consts[a]``), ``"sqmul"`` (``w[out] = w[a]**2`` for a
    product of a work variable with itself), ``"ipow"`` (``w[out] = w[a] **
    b`` for a constant int exponent ``b``).
    """

    ops: list
    consts: list
    n_in: int
    n_out: int
    jumps: bool
    source: str
    fn: object
    asource: str = ""
    afn: object = None
    kinks: bool = False

    def __call__(self, z):
        return self.fn(z)

    def affine(self, X, R):
        """Evaluate on first-order Taylor forms.

        Parameters
        ----------
        X : list of tuple
            (n_in,) input nodes ``(ball, arb_mat (1, d) or None)``.
        R : flint.arb_mat
            (d, 1) balls ``0 +/- r_i``.

        Returns
        -------
        list of tuple
            (n_out,) output nodes.
        """
        return self.afn(X, R)

    def interpret(self, z):
        """Evaluate by walking ``ops`` (slow reference for the generated code)."""
        w = {}
        y = [ZERO] * self.n_out
        for op, o, a, b in self.ops:
            if op == _IN:
                w[o] = z[a]
            elif op == _OUT:
                y[o] = w[a]
            elif op == _CONST:
                w[o] = self.consts[a]
            elif op == _SQ_MUL:
                w[o] = _sq(w[a])
            elif op == _IPOW:
                w[o] = _ipow(w[a], b)
            else:
                arity, _, f, _ = _OPS[op]
                w[o] = f(w[a]) if arity == 1 else f(w[a], w[b])
        return y


def _compile(fun, out_pos, n_out):
    """Compile an SX ``casadi.Function`` with one dense column input.

    Parameters
    ----------
    fun : casadi.Function
        SX function, input 0 dense (n_in, 1).
    out_pos : callable
        ``out_pos(i_out, nz) -> int``: flat position of nonzero ``nz`` of
        output ``i_out``.
    n_out : int
        Length of the flat output vector; structural zeros stay exactly 0.

    Returns
    -------
    _Tape
    """
    if not fun.is_a("SXFunction"):
        raise TypeError("expected an SX casadi.Function (call .expand() on MX functions)")
    if fun.n_in() != 1 or not fun.sparsity_in(0).is_dense() or fun.size2_in(0) != 1:
        raise ValueError("the function must have exactly one dense column-vector input")
    ops, consts, lines, alines = [], [], [], []
    const_of = {}  # work index -> constant value currently stored there
    jumps = False
    for k in range(fun.n_instructions()):
        op = fun.instruction_id(k)
        ins = list(fun.instruction_input(k))
        outs = list(fun.instruction_output(k))
        if op == ca.OP_INPUT:
            if ins[0] != 0:
                raise ValueError("only one input is supported")
            ops.append((_IN, outs[0], ins[1], -1))
            lines.append(f"w{outs[0]} = z[{ins[1]}]")
            alines.append(f"w{outs[0]} = z[{ins[1]}]")
            const_of.pop(outs[0], None)
            continue
        if op == ca.OP_OUTPUT:
            pos = out_pos(outs[0], outs[1])
            if not 0 <= pos < n_out:
                raise AssertionError("output position out of range")
            ops.append((_OUT, pos, ins[0], -1))
            lines.append(f"y[{pos}] = w{ins[0]}")
            alines.append(f"y[{pos}] = w{ins[0]}")
            continue
        o = outs[0]
        if op == ca.OP_CONST:
            v = float(fun.instruction_constant(k))
            consts.append(arb(v))  # the stored double, exactly (inf/nan poison)
            ops.append((_CONST, o, len(consts) - 1, -1))
            lines.append(f"w{o} = C[{len(consts) - 1}]")
            alines.append(f"w{o} = CA[{len(consts) - 1}]")
            const_of[o] = v
            continue
        if op not in _OPS:
            name = _OP_NAMES.get(op, str(op))
            raise UnsupportedOperationError(
                f"CasADi operation {name} (instruction {k} of {fun.name()!r}) has no "
                "interval enclosure here; supported: "
                + ", ".join(sorted(_OP_NAMES[c] for c in _OPS))
            )
        arity, tmpl, _, jump = _OPS[op]
        jumps = jumps or jump
        a = ins[0]
        b = ins[1] if arity == 2 else -1
        if op == ca.OP_MUL and a == b:
            ops.append((_SQ_MUL, o, a, -1))
            lines.append(f"w{o} = _sq(w{a})")
            alines.append(f"w{o} = _asq(w{a}, R)")
        elif (
            op in (ca.OP_POW, ca.OP_CONSTPOW)
            and b in const_of
            and math.isfinite(const_of[b])
            and float(const_of[b]).is_integer()
            and abs(const_of[b]) <= 1024
        ):
            kexp = int(const_of[b])
            ops.append((_IPOW, o, a, kexp))
            lines.append(f"w{o} = _ipow(w{a}, {kexp})")
            alines.append(f"w{o} = _aipow(w{a}, {kexp}, R)")
        else:
            ops.append((op, o, a, b))
            args = [f"w{a}"] + ([f"w{b}"] if arity == 2 else [])
            lines.append(f"w{o} = " + tmpl.format(*args))
            alines.append(f"w{o} = " + _AFF[op].format(*args))
        const_of.pop(o, None)
    # The generated source contains only integer indices and fixed helper
    # names; no string from a model or a user reaches it.
    src = "def _tape(z):\n    y = [ZERO] * %d\n" % n_out
    src += "".join(f"    {ln}\n" for ln in lines)
    src += "    return y\n"
    ns = dict(_NAMESPACE)
    ns["C"] = tuple(consts)
    exec(compile(src, f"<interval tape {fun.name()}>", "exec"), ns)  # noqa: S102
    asrc = "def _atape(z, R):\n    y = [ZNODE] * %d\n" % n_out
    asrc += "".join(f"    {ln}\n" for ln in alines)
    asrc += "    return y\n"
    ans = dict(_ANAMESPACE)
    ans["CA"] = tuple((c, None) for c in consts)
    exec(compile(asrc, f"<affine tape {fun.name()}>", "exec"), ans)  # noqa: S102
    kinks = any(op[0] in (ca.OP_FABS, ca.OP_FMIN, ca.OP_FMAX) for op in ops)
    return _Tape(
        ops, consts, fun.nnz_in(0), n_out, jumps, src, ns["_tape"], asrc, ans["_atape"], kinks
    )


@dataclass
class _Kernel:
    """Tapes for a selection of outputs: values, and values + Jacobian."""

    sel: tuple
    val: _Tape  # z -> y[sel]
    full: _Tape  # z -> [y[sel], J (len(sel) x n, row-major)]
    jrows: list  # jrows[k]: structural nonzero columns of J row k
    smooth: bool  # no jumps: Lipschitz on domains, mean-value forms valid
    c1: bool  # also no kinks (fabs, fmin, fmax): monotonicity test valid
    deps: list  # input dimensions the selected outputs depend on


# ---------------------------------------------------------------------------
# IntervalFunction
# ---------------------------------------------------------------------------


def _flatten_values(vals, size):
    arr = np.asarray(vals, dtype=object)
    if arr.ndim == 2:
        arr = arr.flatten(order="F")  # column-major like CasADi
    arr = arr.reshape(-1)
    if arr.size != size:
        raise ValueError(f"expected {size} values, got {arr.size}")
    return [to_arb(v) for v in arr]


class IntervalFunction:
    """A CasADi SX function prepared for interval (arb) evaluation.

    Parameters
    ----------
    f : casadi.Function
        SX function (MX functions are expanded) with ONE dense column input
        ``x`` of shape (n, 1) and any number of outputs; the outputs are
        flattened column-major and concatenated into one vector ``y`` (m,).

    Attributes
    ----------
    n : int
        Number of varying inputs (box dimensions).
    m : int
        Number of flat outputs.
    labels : list of str
        (m,) name of every flat output, e.g. ``"E[0,1]"``.
    params : list of flint.arb
        Values of the fixed parameters (empty unless built by
        :meth:`from_function` / :meth:`from_expr` with fixed values).
    smooth : bool
        False if the graph contains a jump (comparison, if_else, sign,
        atan2); then no mean-value / second-order form is used.

    Notes
    -----
    Build from an expression with :meth:`from_expr`, or from a function with
    several named inputs (some held fixed) with :meth:`from_function`.
    """

    def __init__(self, f, *, _internal=None):
        if _internal is not None:
            x, p, y, pvals, labels = _internal
        else:
            if not isinstance(f, ca.Function):
                raise TypeError("expected a casadi.Function")
            if not f.is_a("SXFunction"):
                f = f.expand()
            if f.n_in() != 1 or not f.sparsity_in(0).is_dense() or f.size2_in(0) != 1:
                raise ValueError("the function must have exactly one dense column-vector input")
            x = ca.SX.sym("x", f.size1_in(0))
            outs = f.call([x])
            y = ca.vertcat(*[ca.vec(ca.densify(o)) for o in outs])
            p = ca.SX(0, 1)
            pvals = []
            labels = []
            for i, o in enumerate(outs):
                labels += _labels(f.name_out(i), o.shape)
        self._x = x
        self._p = p
        self._y = y
        self.params = list(pvals)
        self.n = int(x.numel())
        self.n_params = int(p.numel())
        self.m = int(y.numel())
        self.labels = labels
        self._pfloat = [_nearest_float(v) for v in self.params]
        self._z = ca.vertcat(x, p)
        self._ffun = ca.Function("ffloat", [x, p], [y])
        self._kernels = {}
        self._smooth = None

    @property
    def smooth(self):
        """bool: False if the graph contains a jump (centred form off)."""
        if self._smooth is None:
            f = ca.Function("val", [self._z], [self._y])
            rows = f.sparsity_out(0).row()
            tape = _compile(f, lambda i, nz: rows[nz], self.m)
            self._smooth = not tape.jumps
        return self._smooth

    # -- constructors ------------------------------------------------------

    @classmethod
    def from_expr(cls, expr, x, p=None, p_values=None, labels=None):
        """Build from an SX expression.

        Parameters
        ----------
        expr : casadi.SX
            Expression (any shape; flattened column-major to (m,)).
        x : casadi.SX
            (n, 1) column of symbols: the box variables.
        p : casadi.SX, optional
            (k, 1) column of symbols held fixed at ``p_values``.
        p_values : sequence, optional
            (k,) values; str (exact decimal), int, Fraction, float (exact
            double) or arb.
        labels : list of str, optional

        Returns
        -------
        IntervalFunction
        """
        expr = ca.SX(expr)
        x = ca.SX(x)
        for sym, what in ((x, "x"), (p, "p")):
            if sym is None:
                continue
            sym = ca.SX(sym)
            if sym.size2() != 1 or not all(sym[i].is_symbolic() for i in range(sym.numel())):
                raise ValueError(f"{what} must be a column of distinct SX symbols")
        p = ca.SX(0, 1) if p is None else ca.SX(p)
        pvals = [] if p.numel() == 0 else _flatten_values(p_values, p.numel())
        y = ca.vec(ca.densify(expr))
        if labels is None:
            labels = _labels("y", expr.shape)
        return cls(None, _internal=(x, p, y, pvals, list(labels)))

    @classmethod
    def from_function(cls, f, vary, fixed=None):
        """Build from a function with several named inputs.

        Parameters
        ----------
        f : casadi.Function
            E.g. ``Dynamics.D`` with inputs ``(q, dq, beta)``.
        vary : sequence of str
            Input names making up the box vector ``x`` in this order (each
            flattened column-major).
        fixed : dict, optional
            ``{name: values}`` for every other input; values as in
            :func:`to_arb` (str for exact decimals).

        Returns
        -------
        IntervalFunction

        Examples
        --------
        >>> F = IntervalFunction.from_function(dyn.D, ["q", "dq"], {"beta": [0.012, 0.012]})
        """
        fixed = dict(fixed or {})
        if not f.is_a("SXFunction"):
            f = f.expand()
        names = [f.name_in(i) for i in range(f.n_in())]
        unknown = [nm for nm in list(vary) + list(fixed) if nm not in names]
        if unknown:
            raise ValueError(f"unknown inputs {unknown}; the function has {names}")
        missing = [nm for nm in names if nm not in vary and nm not in fixed]
        if missing or len(set(vary) | set(fixed)) != len(vary) + len(fixed):
            raise ValueError(f"every input must be in exactly one of vary/fixed: {names}")
        syms = {nm: ca.SX.sym(nm, f.sparsity_in(i).shape) for i, nm in enumerate(names)}
        for nm in names:
            if not f.sparsity_in(names.index(nm)).is_dense():
                raise ValueError(f"input {nm} is not dense")
        outs = f.call([syms[nm] for nm in names])
        y = ca.vertcat(*[ca.vec(ca.densify(o)) for o in outs])
        x = ca.vertcat(*[ca.vec(syms[nm]) for nm in vary])
        p = ca.vertcat(*[ca.vec(syms[nm]) for nm in fixed]) if fixed else ca.SX(0, 1)
        pvals = []
        for nm in fixed:
            pvals += _flatten_values(fixed[nm], syms[nm].numel())
        labels = []
        for i, o in enumerate(outs):
            labels += _labels(f.name_out(i), o.shape)
        return cls(None, _internal=(x, p, y, pvals, labels))

    # -- evaluation --------------------------------------------------------

    def index(self, label):
        """Flat output index of ``label`` (e.g. ``"E[0,1]"``)."""
        return self.labels.index(label)

    def kernel(self, sel):
        """Compiled tapes for the outputs ``sel`` (cached).

        Parameters
        ----------
        sel : tuple of int

        Returns
        -------
        _Kernel
        """
        sel = tuple(int(s) for s in sel)
        if sel in self._kernels:
            return self._kernels[sel]
        for s in sel:
            if not 0 <= s < self.m:
                raise IndexError(f"output index {s} out of range (m = {self.m})")
        ms, n = len(sel), self.n
        # common subexpressions merged (same operations on the same operands,
        # so the same real function), then the gradient by CasADi's AD
        cse = getattr(ca, "cse", lambda e: e)
        ys = cse(ca.vertcat(*[self._y[s] for s in sel]))
        J = ca.jacobian(ys, self._x)  # (ms, n), sparse
        val_f = ca.Function("val", [self._z], [ys])
        full_f = ca.Function("full", [self._z], [cse(ca.vertcat(ys, ca.vec(J.T)))])
        rows_y = val_f.sparsity_out(0).row()
        val = _compile(val_f, lambda i, nz: rows_y[nz], ms)
        # full output: y (ms entries), then J row-major: position ms + k n + i
        rows_f = full_f.sparsity_out(0).row()
        full = _compile(full_f, lambda i, nz: rows_f[nz], ms + ms * n)
        sp_J = J.sparsity()
        jrows = [[] for _ in range(ms)]
        for r, c in zip(sp_J.row(), sp_J.get_col()):
            jrows[r].append(c)
        # dimensions the outputs depend on at all (splitting others is useless)
        deps = [i for i in range(n) if ca.depends_on(ys, self._x[i])]
        kern = _Kernel(
            sel, val, full, [sorted(r) for r in jrows], not val.jumps,
            not (val.jumps or val.kinks), deps,
        )
        self._kernels[sel] = kern
        return kern

    def _zvec(self, xs):
        return list(xs) + self.params

    def eval_float(self, x):
        """CasADi's float value of ``y`` at ``x`` (an evaluator independent of
        the interval tapes).

        Parameters
        ----------
        x : array_like
            (n,) point, or (k, n) points.

        Returns
        -------
        numpy.ndarray
            (m,) values, or (k, m); NaN/inf as CasADi computes them.
        """
        x = np.asarray(x, dtype=float)
        if x.ndim == 2:
            k = x.shape[0]
            if x.shape[1] != self.n:
                raise ValueError(f"points must have {self.n} coordinates")
            p = np.tile(np.reshape(self._pfloat, (-1, 1)), k)
            return np.asarray(self._ffun.map(k)(x.T, p), dtype=float).reshape(self.m, k).T
        x = x.reshape(self.n)
        return np.asarray(self._ffun(x, self._pfloat), dtype=float).reshape(self.m)

    def eval_arb(self, x, output=None):
        """Enclosures of ``y`` at the exact double point ``x``.

        Parameters
        ----------
        x : array_like
            (n,) point (doubles, taken exactly).
        output : int or sequence of int, optional
            Outputs to evaluate (default all).

        Returns
        -------
        list of flint.arb
        """
        sel = _sel(self, output)
        x = np.asarray(x, dtype=float).reshape(self.n)
        return self.kernel(sel).val(self._zvec([arb(float(v)) for v in x]))

    def enclose(self, lo, hi, output=None, method="taylor"):
        """Certified outer bounds of the outputs over the box ``[lo, hi]``.

        Parameters
        ----------
        lo, hi : array_like
            (n,) box corners (doubles), ``lo <= hi``.
        output : int or sequence of int, optional
            Outputs (default all).
        method : {"taylor", "affine", "centred", "natural"}
            ``"taylor"``: first-order Taylor forms of y and of its gradient
            through the graph, intersected with the second-order centred
            bound built from the gradient's forms (the default);
            ``"affine"``: first-order Taylor forms of y only;
            ``"centred"``: natural enclosure intersected with the mean-value
            form ``y(c) + J(X)(X - c)``; ``"natural"``: plain intervals.

        Returns
        -------
        lower, upper : numpy.ndarray
            (k,) doubles with ``lower <= y_k(x) <= upper`` for every x in the
            box (``-inf``/``inf`` where no finite enclosure exists).
        """
        sel = _sel(self, output)
        kern = self.kernel(sel)
        lo, hi = _box(self, lo, hi)
        L, U = _cell_bounds(self, kern, lo, hi, method)[:2]
        return np.array(L), np.array(U)


def _labels(name, shape):
    r, c = shape
    if r * c == 1:
        return [name]
    if c == 1:
        return [f"{name}[{i}]" for i in range(r)]
    return [f"{name}[{i},{j}]" for j in range(c) for i in range(r)]


def _sel(fun, output):
    if output is None:
        return tuple(range(fun.m))
    if isinstance(output, (int, np.integer)):
        return (int(output),)
    if isinstance(output, str):
        return (fun.index(output),)
    return tuple(fun.index(o) if isinstance(o, str) else int(o) for o in output)


def _box(fun, lo, hi):
    lo = np.asarray(lo, dtype=float).reshape(-1)
    hi = np.asarray(hi, dtype=float).reshape(-1)
    if lo.shape != (fun.n,) or hi.shape != (fun.n,):
        raise ValueError(f"lo and hi must have shape ({fun.n},)")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("box corners must be finite")
    if np.any(lo > hi):
        raise ValueError("need lo <= hi")
    return [float(v) for v in lo], [float(v) for v in hi]


# ---------------------------------------------------------------------------
# One cell
# ---------------------------------------------------------------------------


METHODS = ("taylor", "affine", "centred", "natural")


def _qmax(p, A, r):
    """Exact upper bound of max over s in [0, r] of p s + A s^2 / 2.

    ``p``, ``A``, ``r`` are exact arbs (``r >= 0``); returns an exact arb.
    """
    best = (p * r + A * r * r * _HALF).upper()
    if best < 0:
        best = ZERO  # s = 0
    if A < 0:
        s = -p / A
        if not (s < 0 or s > r):
            # concave: the vertex value bounds the parabola on the whole line
            v = (-(p * p) / (A * TWO)).upper()
            if v > best:
                best = v
    return best


def _second_order(fc, rows, active, R):
    """Second-order centred bounds from the affine forms of the gradient.

    With J_i(x) in {w_i + alpha_i . (x - c)} on the cell (w_i in v_i,
    alpha_i in a_i), integrating along the segment c -> c + delta gives
        f(c + delta) - f(c) in sum_i W_i delta_i
                               + 1/2 sum_ij A_ij delta_i delta_j
    with W_i in v_i, A_ij in a_i[j]. Each diagonal term is a parabola in one
    delta_i (bounded exactly); the off-diagonal terms by |A_ij| r_i r_j.

    Parameters
    ----------
    fc : flint.arb
        Enclosure of f(c).
    rows : list of tuple
        (d,) affine nodes (v_i, a_i) of dy/dx_i for the active dimensions.
    active : list of int
    R : list of flint.arb
        (n,) balls 0 +/- r_i (None for zero-width dimensions).

    Returns
    -------
    lower, upper : flint.arb
        Exact arbs bounding f on the cell.
    """
    up = fc.upper()
    lo = fc.lower()
    cross = ZERO
    rs = [R[i].rad() for i in active]
    for p, (v, a) in enumerate(rows):
        r = rs[p]
        wlo, whi = v.lower(), v.upper()
        if a is None:
            alo = ahi = ZERO
        else:
            d = a[0, p]
            alo, ahi = d.lower(), d.upper()
        u1, u2 = _qmax(whi, ahi, r), _qmax(-wlo, ahi, r)
        up = up + (u1 if u1 > u2 else u2)
        l1, l2 = _qmax(-wlo, -alo, r), _qmax(whi, -alo, r)
        lo = lo - (l1 if l1 > l2 else l2)
        if a is not None:
            for q in range(len(rows)):
                if q != p:
                    cross = cross + a[0, q].abs_upper() * (r * rs[q])
    cross = cross * _HALF
    return (lo - cross).lower(), (up + cross).upper()


def _cell_setup(lo, hi):
    """Balls of one cell: box X, centre c, radius balls R (None if width 0)."""
    X, Cb, R, c = [], [], [], []
    for a, b in zip(lo, hi):
        if a == b:
            xb = arb(a)
            X.append(xb)
            Cb.append(xb)
            R.append(None)
            c.append(a)
        else:
            m = 0.5 * (a + b)
            if not a <= m <= b:  # overflow of a + b
                m = min(max(a + 0.5 * (b - a), a), b)
            r = math.nextafter(max(b - m, m - a), _INF)  # >= the exact radius
            X.append(arb(m, r))  # contains [a, b]
            Cb.append(arb(m))
            R.append(arb(0, r))  # contains X - m
            c.append(m)
    return X, Cb, R, c


def _unit_rows(cache, d):
    if cache is None:
        return _units(d)
    if d not in cache:
        cache[d] = _units(d)
    return cache[d]


def _units(d):
    """Unit rows e_p as arb_mat (1, d)."""
    out = []
    for p in range(d):
        e = arb_mat(1, d)
        e[0, p] = ONE
        out.append(e)
    return out


def _inf_score(score, deps, R):
    """No finite enclosure: prefer the dimensions the output depends on."""
    for i in deps:
        if R[i] is not None:
            score[i] = _INF


def _cell_bounds(fun, kern, lo, hi, method="taylor", units=None):
    """Bounds of the selected outputs on one cell.

    Parameters
    ----------
    fun : IntervalFunction
    kern : _Kernel
    lo, hi : list of float
        (n,) cell corners.
    method : {"taylor", "affine", "centred", "natural"}
    units : dict, optional
        Cache ``{d: unit rows}`` kept by the caller.

    Returns
    -------
    L, U : list of float
        (k,) certified lower/upper bounds per selected output.
    yc : list of flint.arb
        (k,) enclosures at the centre ``c``.
    c : list of float
        (n,) centre (a double point inside the cell).
    score : list of float
        (n,) bisection score: width_i * sum_k |dy_k/dx_i| (inf if unknown,
        0 for zero-width dimensions).
    mono : list
        (k,) per output: None, or the list of ``(i, sign)`` for which the
        sign of dy_k/dx_i is certain on the cell (``"taylor"`` only, and
        only where the function is C^1 around the cell: no jump in the
        graph, and every fabs / fmin / fmax argument away from its kink).
    """
    n = fun.n
    X, Cb, R, c = _cell_setup(lo, hi)
    P = fun.params
    ms = len(kern.sel)
    up, down = arb_upper_float, arb_lower_float
    yc = kern.val(Cb + P)
    L, U = [], []
    score = [0.0] * n
    mono = [None] * ms
    if method == "taylor":
        active = [i for i in range(n) if R[i] is not None]
        units = _unit_rows(units, len(active))
        Z = []
        p = 0
        for i in range(n):
            if R[i] is None:
                Z.append((X[i], None))
            else:
                Z.append((Cb[i], units[p]))
                p += 1
        Z += [(b, None) for b in P]
        Rm = arb_mat(len(active), 1, [R[i] for i in active]) if active else None
        _TLS.kinks = 0
        out = kern.full.affine(Z, Rm)
        smooth_here = kern.c1 or (kern.smooth and _TLS.kinks == 0)
        for k in range(ms):
            v, a = out[k]
            rng = v if a is None else v + (a * Rm)[0, 0]
            if not rng.is_finite():
                L.append(-_INF)
                U.append(_INF)
                _inf_score(score, kern.jrows[k], R)
                continue
            lk, uk = down(rng), up(rng)
            base = ms + k * n
            rows, rngs = [], []
            for i in active:
                node = out[base + i]
                rows.append(node)
                rngs.append(_rng(node, Rm))
            if all(g.is_finite() for g in rngs):
                for p, i in enumerate(active):
                    score[i] += float(rngs[p].abs_upper()) * (hi[i] - lo[i])
                if kern.smooth and yc[k].is_finite():
                    l2, u2 = _second_order(yc[k], rows, active, R)
                    lk = max(lk, down(l2))
                    uk = min(uk, up(u2))
                if smooth_here and yc[k].is_finite():
                    mono[k] = [
                        (i, 1 if g > 0 else -1)
                        for i, g in zip(active, rngs)
                        if g > 0 or g < 0
                    ]
            else:
                _inf_score(score, kern.jrows[k], R)
            L.append(lk)
            U.append(uk)
        return L, U, yc, c, score, mono
    if method == "affine":
        active = [i for i in range(n) if R[i] is not None]
        units = _unit_rows(units, len(active))
        Z = []
        p = 0
        for i in range(n):
            if R[i] is None:
                Z.append((X[i], None))
            else:
                Z.append((Cb[i], units[p]))
                p += 1
        Z += [(b, None) for b in P]
        Rm = arb_mat(len(active), 1, [R[i] for i in active]) if active else None
        out = kern.val.affine(Z, Rm)
        for k in range(ms):
            v, a = out[k]
            rng = v if a is None else v + (a * Rm)[0, 0]
            if not rng.is_finite():
                L.append(-_INF)
                U.append(_INF)
                _inf_score(score, kern.jrows[k], R)
                continue
            L.append(down(rng))
            U.append(up(rng))
            if a is not None:
                for p, i in enumerate(active):
                    score[i] += float(a[0, p].abs_upper()) * (hi[i] - lo[i])
        return L, U, yc, c, score, mono
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}")
    centred = method == "centred" and kern.smooth
    out = kern.full(X + P) if centred else kern.val(X + P)
    for k in range(ms):
        nat = out[k]
        if not nat.is_finite():
            L.append(-_INF)
            U.append(_INF)
            _inf_score(score, kern.jrows[k], R)
            continue
        lk, uk = down(nat), up(nat)
        if centred:
            base = ms + k * n
            jr = kern.jrows[k]
            if yc[k].is_finite():
                acc = yc[k]
                for i in jr:
                    ri = R[i]
                    if ri is not None:
                        acc = acc + out[base + i] * ri
                if acc.is_finite():
                    lk = max(lk, down(acc))
                    uk = min(uk, up(acc))
            for i in jr:
                if R[i] is not None:
                    j = out[base + i]
                    if j.is_finite():
                        score[i] += float(j.abs_upper()) * (hi[i] - lo[i])
                    else:
                        score[i] = _INF
        else:
            for i in kern.jrows[k]:  # no derivative information: widest first
                score[i] = max(score[i], hi[i] - lo[i])
        L.append(lk)
        U.append(uk)
    return L, U, yc, c, score, mono


# ---------------------------------------------------------------------------
# Branch and bound
# ---------------------------------------------------------------------------


@dataclass
class MaxResult:
    """Outcome of :func:`certified_max`.

    Attributes
    ----------
    lower : float
        Certainly attained: ``objective(x) >= lower`` exactly (arb).
    upper : float
        Certified: ``objective <= upper`` on the whole box (``inf`` if no
        finite bound was found).
    x : numpy.ndarray
        (n,) witness point in the box attaining ``lower``.
    value_float : float
        CasADi's float value of the objective at ``x`` (re-check).
    gap : float
        ``upper - lower``.
    rel_gap : float
        ``gap / max(|lower|, tiny)``.
    cells : int
        Cells evaluated.
    open_cells : int
        Cells still unresolved at the end.
    elapsed : float
        Seconds.
    status : str
        ``"converged"`` (gap reached) or ``"budget"`` (time ran out, or the
        cells reached the resolution of doubles).
    output : tuple of int
        Selected outputs; the objective is their max (of ``|y_k|`` if
        ``absolute``).
    absolute : bool
    method : str
        Cell enclosure used.
    notes : list of str
    """

    lower: float
    upper: float
    x: np.ndarray
    value_float: float
    gap: float
    rel_gap: float
    cells: int
    open_cells: int
    elapsed: float
    status: str
    output: tuple
    absolute: bool
    method: str
    notes: list = field(default_factory=list)


@dataclass
class LeResult:
    """Outcome of :func:`certify_le`.

    Attributes
    ----------
    verdict : str
        ``"pass"`` (certified max <= threshold), ``"fail"`` (a point ``x`` in
        the box with objective > threshold, certain in arb and confirmed in
        floats) or ``"undecided"``.
    threshold : float
        The threshold (nearest double if given as a string).
    upper : float
        Certified upper bound on the objective over the cells examined
        (for ``"pass"``: over the whole box, <= threshold).
    lower : float
        Best certainly attained value.
    x : numpy.ndarray or None
        (n,) witness for ``"fail"`` (else the best point found).
    value_float : float
        CasADi's float value at ``x``.
    cells, elapsed, output, absolute, method
        As in :class:`MaxResult`.
    reason : str
        Why the verdict was reached.
    """

    verdict: str
    threshold: float
    upper: float
    lower: float
    x: np.ndarray
    value_float: float
    cells: int
    elapsed: float
    output: tuple
    absolute: bool
    method: str
    reason: str


def _objective_float(fun, sel, absolute, x):
    y = fun.eval_float(x)[list(sel)]
    if absolute:
        y = np.abs(y)
    return float(np.max(y)) if np.all(np.isfinite(y)) else math.nan


def _run(fun, lo, hi, sel, absolute, mode, gap, tiny, budget_s, hints, progress, thr, method):
    """Branch and bound shared by :func:`certified_max` (mode "max") and
    :func:`certify_le` (mode "le", ``thr = (T_lo, T_hi, T_float)``)."""
    kern = fun.kernel(sel)
    lo, hi = _box(fun, lo, hi)
    n = fun.n
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}")
    t0 = time.perf_counter()
    down = arb_lower_float
    units = {}
    best = [-_INF, None]  # certainly attained value, its point
    state = dict(fail=None, arb_only=0)

    def point_values(yc, x):
        """Update the best attained value from enclosures at the point x."""
        vals = [abs(v) for v in yc] if absolute else yc
        for v in vals:
            if not v.is_finite():
                continue
            lv = down(v)
            if lv > best[0]:
                best[0], best[1] = lv, list(x)
            if mode == "le" and state["fail"] is None and v > thr[3]:
                # certainly above the threshold in arb; confirm in floats
                vf = _objective_float(fun, sel, absolute, x)
                if vf > thr[2]:
                    state["fail"] = (list(x), vf, lv)
                else:
                    state["arb_only"] += 1

    box_lo, box_hi = lo, hi
    stats = dict(mono_drop=0, mono_face=0)
    use_mono = method == "taylor" and kern.smooth

    def monotone(L, U, mono, clo, chi):
        """Monotonicity test: "keep", "drop" or (i, side) to keep one face.

        If on the (closed) cell the objective certainly increases along
        +/- e_i (gradient sign certain) and the face it increases towards is
        not on the box boundary, no maximizer of the box lies in the cell:
        it can be dropped. If that face is on the box boundary, the cell's
        maximum is on that face.
        """
        face = None
        for k in range(len(L)):
            m = mono[k]
            if m is None:
                return "keep"
            if absolute:
                if L[k] > 0:
                    sk = 1
                elif U[k] < 0:
                    sk = -1
                else:
                    return "keep"
            else:
                sk = 1
            excluded = False
            for i, sg in m:
                if sg * sk > 0:
                    if chi[i] < box_hi[i]:
                        excluded = True
                        break
                    face = face or (i, 1)
                else:
                    if clo[i] > box_lo[i]:
                        excluded = True
                        break
                    face = face or (i, -1)
            if not excluded:
                return face if (len(L) == 1 and face is not None) else "keep"
        return "drop"

    def evaluate(clo, chi):
        L, U, yc, c, score, mono = _cell_bounds(fun, kern, clo, chi, method, units)
        if absolute:
            u = max(max(uk, -lk) for lk, uk in zip(L, U))
        else:
            u = max(U)
        point_values(yc, c)
        act = monotone(L, U, mono, clo, chi) if use_mono else "keep"
        return u, score, act

    if hints is not None:
        H = np.atleast_2d(np.asarray(hints, dtype=float))
        if H.shape[1] != n:
            raise ValueError(f"lower_hint points must have {n} coordinates")
        for h in H:
            if not np.all(np.isfinite(h)):
                continue
            h = np.minimum(np.maximum(h, lo), hi)  # projected into the box
            xs = [float(v) for v in h]
            point_values(kern.val([arb(v) for v in xs] + fun.params), xs)

    seq = 0
    cells = 0
    heap = []

    def add(clo, chi, u_par):
        """Evaluate a cell and queue it (after pruning and the monotonicity test)."""
        nonlocal seq, cells, pruned_u
        while True:
            u, sc, act = evaluate(clo, chi)
            cells += 1
            u = min(u, u_par)  # the parent's bound holds on the child too
            if act == "drop":
                stats["mono_drop"] += 1
                return
            if act == "keep":
                break
            i, side = act  # the cell's maximum is on its face at the box boundary
            stats["mono_face"] += 1
            clo, chi = list(clo), list(chi)
            if side > 0:
                clo[i] = chi[i]
            else:
                chi[i] = clo[i]
            u_par = u
        if mode == "le":
            if u <= thr[0]:
                pruned_u = max(pruned_u, u)
                return
        elif u <= best[0]:
            return
        seq += 1
        # highest bound first; among equal bounds the smallest cell (a dive
        # into saturated regions such as a thin spike finds witnesses fast)
        size = sum(b - a for a, b in zip(clo, chi))
        heapq.heappush(heap, (-u, size, seq, clo, chi, sc))

    stuck_u = -_INF  # max bound of cells that doubles cannot split further
    stuck_n = 0
    pruned_u = -_INF  # (le mode) max bound of cells discarded as <= threshold
    add(lo, hi, _INF)
    status = "budget"
    reason = ""
    last_report = t0

    def current_upper():
        top = -heap[0][0] if heap else -_INF
        return max(top, stuck_u, best[0], pruned_u)

    while True:
        if mode == "max":
            upper = current_upper()
            if math.isfinite(upper) and best[0] > -_INF:
                if upper - best[0] <= gap * max(abs(best[0]), tiny):
                    status = "converged"
                    break
        elif state["fail"] is not None:
            reason = "witness certain in arb and confirmed in floats"
            break
        if not heap:
            break
        now = time.perf_counter()
        if now - t0 > budget_s:
            reason = "time budget"
            break
        if progress is not None and now - last_report > 0.25:
            last_report = now
            progress(dict(lower=best[0], upper=current_upper(), cells=cells, elapsed=now - t0))
        negu, _, _, clo, chi, score = heapq.heappop(heap)
        u_par = -negu
        if mode == "max" and u_par <= best[0]:
            continue  # max over this cell <= an attained value
        if mode == "le" and u_par <= thr[0]:
            pruned_u = max(pruned_u, u_par)
            continue
        # the splittable dimension with the largest score, among those the
        # objective depends on
        order = sorted(kern.deps, key=lambda i: (score[i], chi[i] - clo[i]), reverse=True)
        d = None
        for i in order:
            a, b = clo[i], chi[i]
            mid = 0.5 * (a + b)
            if a < mid < b:
                d = i
                break
        if d is None:
            stuck_u = max(stuck_u, u_par)
            stuck_n += 1
            continue
        for half in (0, 1):
            nlo, nhi = list(clo), list(chi)
            if half == 0:
                nhi[d] = mid
            else:
                nlo[d] = mid
            add(nlo, nhi, u_par)
    return dict(
        kern=kern,
        best=best,
        upper=current_upper(),
        cells=cells,
        open=len(heap) + stuck_n,
        stuck=stuck_n,
        elapsed=time.perf_counter() - t0,
        status=status,
        reason=reason,
        fail=state["fail"],
        heap_empty=not heap,
        arb_only=state["arb_only"],
        **stats,
    )


def _recheck(fun, sel, absolute, x, upper):
    """Independent re-check of the witness with CasADi's float evaluation.

    The float value must agree with the arb enclosure at the point (a
    mismatch means the tape does not compute CasADi's function) and must not
    exceed the certified upper bound.
    """
    if x is None:
        return math.nan
    vf = _objective_float(fun, sel, absolute, x)
    if not math.isfinite(vf):
        return vf
    balls = fun.kernel(sel).val([arb(float(v)) for v in x] + fun.params)
    balls = [abs(b) for b in balls] if absolute else balls
    lo_b = max(arb_lower_float(b) for b in balls)
    up_b = max(arb_upper_float(b) for b in balls)
    tol = 1e-8 * max(1.0, abs(vf)) + 10 * (up_b - lo_b)
    if not (lo_b - tol <= vf <= up_b + tol):
        raise RuntimeError(
            f"inconsistent evaluators at {x}: CasADi float {vf!r}, arb [{lo_b!r}, {up_b!r}]"
        )
    if vf > upper + tol:
        raise RuntimeError(
            f"inconsistent certificate: float value {vf!r} at {x} exceeds the "
            f"certified upper bound {upper!r}"
        )
    return vf


def certified_max(
    fun,
    lo,
    hi,
    *,
    output=None,
    absolute=False,
    gap=1e-2,
    tiny=1e-12,
    budget_s=5.0,
    lower_hint=None,
    progress=None,
    method="taylor",
    prec=53,
):
    """Certified maximum of an output (or the max of several) over a box.

    Parameters
    ----------
    fun : IntervalFunction
    lo, hi : array_like
        (n,) box corners (doubles). A zero-width dimension is a fixed value.
    output : int, str, sequence or None
        Output index / label; a sequence means the objective is the max
        over those outputs; None requires a scalar function.
    absolute : bool
        Maximize ``|y_k|`` instead of ``y_k``.
    gap : float
        Stop when ``upper - lower <= gap * max(|lower|, tiny)``.
    tiny : float
        Floor of the gap scale (absolute tolerance ``gap * tiny`` near 0).
    budget_s : float
        Wall-clock budget in seconds.
    lower_hint : array_like, optional
        (k, n) or (n,) points (e.g. from an optimizer), projected into the
        box, whose values seed the attained lower bound.
    progress : callable, optional
        Called about every 0.25 s with a dict (lower, upper, cells, elapsed).
    method : {"taylor", "affine", "centred", "natural"}
        Cell enclosure (see :meth:`IntervalFunction.enclose`). With
        ``"taylor"`` a monotonicity test also discards cells on which the
        objective certainly increases towards a neighbouring cell.
    prec : int
        arb working precision in bits during the run (python-flint's global
        ``ctx.prec`` is restored afterwards); it affects tightness and speed,
        never soundness.

    Returns
    -------
    MaxResult
    """
    sel = _sel(fun, output)
    if output is None and fun.m != 1:
        raise ValueError(f"the function has {fun.m} outputs: choose output=")
    with ctx.workprec(int(prec)):
        r = _run(
            fun, lo, hi, sel, absolute, "max", gap, tiny, budget_s, lower_hint, progress, None,
            method,
        )
        lower, x = r["best"]
        upper = r["upper"]
        vf = _recheck(fun, sel, absolute, x, upper)
    notes = []
    if r["stuck"]:
        notes.append(f"{r['stuck']} cell(s) reached the resolution of doubles")
    if not math.isfinite(upper):
        notes.append("no finite enclosure on some cell (singularity or domain error?)")
    if method in ("taylor", "centred") and not r["kern"].smooth:
        notes.append("graph has jumps: mean-value / second-order forms off")
    if r["mono_drop"] or r["mono_face"]:
        notes.append(
            f"monotonicity test: {r['mono_drop']} cell(s) dropped, "
            f"{r['mono_face']} reduced to a face of the box"
        )
    g = upper - lower if x is not None else _INF
    return MaxResult(
        lower=lower,
        upper=upper,
        x=None if x is None else np.array(x),
        value_float=vf,
        gap=g,
        rel_gap=g / max(abs(lower), tiny) if x is not None else _INF,
        cells=r["cells"],
        open_cells=r["open"],
        elapsed=r["elapsed"],
        status=r["status"],
        output=sel,
        absolute=absolute,
        method=method,
        notes=notes,
    )


def certified_max_abs(fun, lo, hi, **kw):
    """Certified maximum of ``|y|`` (symmetric bound ``max(U, -L)`` per cell).

    Same parameters and result as :func:`certified_max` with
    ``absolute=True``.
    """
    return certified_max(fun, lo, hi, absolute=True, **kw)


def certify_le(
    fun,
    lo,
    hi,
    threshold,
    *,
    output=None,
    absolute=False,
    budget_s=5.0,
    lower_hint=None,
    progress=None,
    method="taylor",
    prec=53,
):
    """Decide whether the objective is <= ``threshold`` on the whole box.

    Parameters
    ----------
    fun : IntervalFunction
    lo, hi : array_like
        (n,) box corners.
    threshold : float, int, str or Fraction
        Entered exactly (:func:`to_arb`).
    output, absolute, budget_s, lower_hint, progress, method, prec
        As in :func:`certified_max`.

    Returns
    -------
    LeResult
        ``"pass"`` only if every cell of a cover of the box has a certified
        upper bound <= threshold; ``"fail"`` only with a point of the box
        whose value is certainly > threshold in arb and > threshold in
        CasADi floats; otherwise ``"undecided"``.
    """
    sel = _sel(fun, output)
    if output is None and fun.m != 1:
        raise ValueError(f"the function has {fun.m} outputs: choose output=")
    with ctx.workprec(int(prec)):
        T = to_arb(threshold)
        thr = (arb_lower_float(T), arb_upper_float(T), _nearest_float(T), T)
        r = _run(
            fun, lo, hi, sel, absolute, "le", 0.0, 0.0, budget_s, lower_hint, progress, thr,
            method,
        )
        lower, x = r["best"]
        vf = _recheck(fun, sel, absolute, x, r["upper"]) if r["fail"] is None else math.nan
    if r["fail"] is not None:
        xw, vf, lw = r["fail"]
        return LeResult(
            "fail", thr[2], r["upper"], lw, np.array(xw), vf, r["cells"], r["elapsed"],
            sel, absolute, method, r["reason"],
        )
    if r["heap_empty"] and r["stuck"] == 0 and r["upper"] <= thr[0]:
        verdict, reason = "pass", "every cell of the cover is certified <= threshold"
    else:
        verdict = "undecided"
        if r["reason"]:
            reason = r["reason"]
        elif r["stuck"]:
            reason = "cells at the resolution of doubles still exceed the threshold"
        else:
            reason = "undecided"
        if r["arb_only"]:
            reason += "; arb found values above the threshold that floats did not confirm"
    return LeResult(
        verdict, thr[2], r["upper"], lower, None if x is None else np.array(x), vf,
        r["cells"], r["elapsed"], sel, absolute, method, reason,
    )
