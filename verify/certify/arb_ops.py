"""Arb-ball kernels of the CasADi operations, and exact float conversions.

Part of :mod:`dracon.verify.certify.arb_engine` (see there for what is certified and
for the semantics of undefined points). This module is the plain interval
layer every other part builds on:

- conversions between numbers and arb balls: :func:`to_arb` enters a
  number exactly; :func:`arb_upper_float` / :func:`arb_lower_float` round a
  ball outward to doubles;
- tight, poison-propagating interval versions of the supported CasADi
  operations (``sq``, ``ipow``, ``fmax``, comparisons, ``if_else``, ...);
- ``OPS`` (op code -> arity, source template, callable, jump?) and
  ``NAMESPACE``, the helper names the generated tape code runs in
  (:mod:`dracon.verify.certify.arb_tape`).
"""

from __future__ import annotations

import math
from fractions import Fraction

import casadi as ca
import numpy as np
from flint import arb

from dracon.verify.certify.results import UnsupportedOperationError

__all__ = [
    "NAN",
    "ONE",
    "TWO",
    "ZERO",
    "arb_lower_float",
    "arb_upper_float",
    "to_arb",
]

INF = math.inf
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
        return INF
    u = b.upper()
    x = float(u)
    if math.isnan(x):
        return INF
    while arb(x) < u:  # exact comparison of two exact numbers
        x = math.nextafter(x, INF)
    return x


def arb_lower_float(b):
    """A double <= every real number in the ball ``b`` (``-inf`` if not finite)."""
    if not b.is_finite():
        return -INF
    lo = b.lower()
    x = float(lo)
    if math.isnan(x):
        return -INF
    while arb(x) > lo:
        x = math.nextafter(x, -INF)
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


def nearest_float(b):
    return float(b.mid())


# ---------------------------------------------------------------------------
# Interval versions of the CasADi operations (arb balls)
# ---------------------------------------------------------------------------


def sq(x):
    """Tight square: [min|x|^2, max|x|^2] (x * x would be [-r^2, r^2] around 0)."""
    if x.is_exact():
        return x * x
    if not x.is_finite():
        return NAN
    a = x.abs_lower()
    b = x.abs_upper()
    return (a * a).union(b * b).nonnegative_part()


def fabs(x):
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


def ipow(x, k):
    """x ** k for an int exponent k, tight (arb's own pow is loose on balls)."""
    if not x.is_finite():
        return NAN
    if k == 0:
        return ONE  # CasADi: pow(x, 0) = 1 for every finite x
    if k < 0:
        p = ipow(x, -k)
        return ONE / p if p.is_finite() else NAN
    if k == 1:
        return x
    if k == 2:
        return sq(x)
    if k % 2 == 0:
        lo, hi = _pow_exact_int(x.abs_lower(), k), _pow_exact_int(x.abs_upper(), k)
        return lo.union(hi).nonnegative_part()
    return _pow_exact_int(x.lower(), k).union(_pow_exact_int(x.upper(), k))


def _pow(x, y):
    if not (x.is_finite() and y.is_finite()):
        return NAN
    if y.is_exact() and y.is_integer() and abs(y) <= 1024:
        return ipow(x, int(y.unique_fmpz()))
    return x**y  # real power: NaN when x may be < 0, as in the reals


def fmax(a, b):
    if not (a.is_finite() and b.is_finite()):
        return NAN
    la, lb, ua, ub = a.lower(), b.lower(), a.upper(), b.upper()
    return (la if la >= lb else lb).union(ua if ua >= ub else ub)


def fmin(a, b):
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


def truth(a):
    """1 if a is certainly nonzero, 0 if exactly zero, None if undecided."""
    if a != 0:
        return 1
    if a == 0:
        return 0
    return None


def _not(a):
    if not a.is_finite():
        return NAN
    t = truth(a)
    return _UNIT if t is None else (ZERO if t else ONE)


def _and(a, b):
    if not (a.is_finite() and b.is_finite()):
        return NAN
    ta, tb = truth(a), truth(b)
    if ta == 0 or tb == 0:
        return ZERO
    if ta == 1 and tb == 1:
        return ONE
    return _UNIT


def _or(a, b):
    if not (a.is_finite() and b.is_finite()):
        return NAN
    ta, tb = truth(a), truth(b)
    if ta == 1 or tb == 1:
        return ONE
    if ta == 0 and tb == 0:
        return ZERO
    return _UNIT


def if_else_zero(c, x):
    if not c.is_finite():
        return NAN
    t = truth(c)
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


ASIN = _monotone(arb.asin, -ONE, ONE)
ACOS = _monotone(arb.acos, -ONE, ONE)
ACOSH = _monotone(arb.acosh, ONE, None)
ATANH = _monotone(arb.atanh, -ONE, ONE)
ASINH = _monotone(arb.asinh, None, None)


def atan2(y, x):
    if not (y.is_finite() and x.is_finite()):
        return NAN
    return arb.atan2(y, x)


def _div(a, b):
    return a / b if b.is_finite() else NAN


def _inv(a):
    return ONE / a if a.is_finite() else NAN


def _hypot(a, b):
    return (sq(a) + sq(b)).sqrt()


# op code -> (arity, python source template or None, callable, jump?)
# "jump" marks operations with discontinuities: if the *function* graph
# contains one, the mean-value form is not valid and is switched off.
_G = _guard1
OPS = {
    ca.OP_ASSIGN: (1, "{0}", lambda a: a, False),
    ca.OP_ADD: (2, "{0} + {1}", lambda a, b: a + b, False),
    ca.OP_SUB: (2, "{0} - {1}", lambda a, b: a - b, False),
    ca.OP_MUL: (2, "{0} * {1}", lambda a, b: a * b, False),
    ca.OP_DIV: (2, "({0} / {1} if {1}.is_finite() else NAN)", _div, False),
    ca.OP_NEG: (1, "-{0}", lambda a: -a, False),
    ca.OP_TWICE: (1, "{0} * TWO", lambda a: a * TWO, False),
    ca.OP_INV: (1, "(ONE / {0} if {0}.is_finite() else NAN)", _inv, False),
    ca.OP_SQ: (1, "sq({0})", sq, False),
    ca.OP_SQRT: (1, "{0}.sqrt()", lambda a: a.sqrt(), False),
    ca.OP_FABS: (1, "fabs({0})", fabs, False),
    ca.OP_SIN: (1, "({0}.sin() if {0}.is_finite() else NAN)", _G(arb.sin), False),
    ca.OP_COS: (1, "({0}.cos() if {0}.is_finite() else NAN)", _G(arb.cos), False),
    ca.OP_TAN: (1, "_tan({0})", _G(arb.tan), False),
    ca.OP_EXP: (1, "_exp({0})", _G(arb.exp), False),
    ca.OP_LOG: (1, "{0}.log()", lambda a: a.log(), False),
    ca.OP_ASIN: (1, "_asin({0})", ASIN, False),
    ca.OP_ACOS: (1, "_acos({0})", ACOS, False),
    ca.OP_ATAN: (1, "_atan({0})", _G(arb.atan), False),
    ca.OP_SINH: (1, "_sinh({0})", _G(arb.sinh), False),
    ca.OP_COSH: (1, "_cosh({0})", _G(arb.cosh), False),
    ca.OP_TANH: (1, "_tanh({0})", _G(arb.tanh), False),
    ca.OP_ASINH: (1, "_asinh({0})", ASINH, False),
    ca.OP_ACOSH: (1, "_acosh({0})", ACOSH, False),
    ca.OP_ATANH: (1, "_atanh({0})", ATANH, False),
    ca.OP_ERF: (1, "_erf({0})", _G(arb.erf), False),
    ca.OP_LOG1P: (1, "_log1p({0})", _G(arb.log1p), False),
    ca.OP_EXPM1: (1, "_expm1({0})", _G(arb.expm1), False),
    ca.OP_POW: (2, "_pow({0}, {1})", _pow, False),
    ca.OP_CONSTPOW: (2, "_pow({0}, {1})", _pow, False),
    ca.OP_FMAX: (2, "fmax({0}, {1})", fmax, False),
    ca.OP_FMIN: (2, "fmin({0}, {1})", fmin, False),
    ca.OP_HYPOT: (2, "_hypot({0}, {1})", _hypot, False),
    ca.OP_ATAN2: (2, "atan2({0}, {1})", atan2, True),  # branch cut
    ca.OP_SIGN: (1, "_sign({0})", _sign, True),
    ca.OP_LT: (2, "_lt({0}, {1})", _lt, True),
    ca.OP_LE: (2, "_le({0}, {1})", _le, True),
    ca.OP_EQ: (2, "_eq({0}, {1})", _eq, True),
    ca.OP_NE: (2, "_ne({0}, {1})", _ne, True),
    ca.OP_NOT: (1, "_not({0})", _not, True),
    ca.OP_AND: (2, "_and({0}, {1})", _and, True),
    ca.OP_OR: (2, "_or({0}, {1})", _or, True),
    ca.OP_IF_ELSE_ZERO: (2, "if_else_zero({0}, {1})", if_else_zero, True),
}
OP_NAMES = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}

NAMESPACE = {
    "NAN": NAN,
    "ONE": ONE,
    "TWO": TWO,
    "ZERO": ZERO,
    "sq": sq,
    "fabs": fabs,
    "ipow": ipow,
    "_pow": _pow,
    "fmax": fmax,
    "fmin": fmin,
    "_hypot": _hypot,
    "atan2": atan2,
    "_sign": _sign,
    "_lt": _lt,
    "_le": _le,
    "_eq": _eq,
    "_ne": _ne,
    "_not": _not,
    "_and": _and,
    "_or": _or,
    "if_else_zero": if_else_zero,
}
for _name in "tan exp atan sinh cosh tanh erf log1p expm1".split():
    NAMESPACE["_" + _name] = _G(getattr(arb, _name))
NAMESPACE.update(_asin=ASIN, _acos=ACOS, _asinh=ASINH, _acosh=ACOSH, _atanh=ATANH)
