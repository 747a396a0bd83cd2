"""First-order Taylor forms of the CasADi operations (the "affine" evaluation).

Part of :mod:`dracon.verify.certify.arb_engine`. A node is a pair ``(v, a)``: ``v``
an arb ball, ``a`` an arb_mat (1, d) of balls or None (no linear part).
With ``delta = x - c`` over the cell (``|delta_i| <= r_i``) it encloses the
node's value as::

    value(x) in { w + alpha . delta : w in v, alpha in a }.

The linear part keeps the correlation between subexpressions (the
dependency problem of plain intervals, fatal for ``M^-1`` computed by
elimination); products and nonlinear functions push their second-order
terms into ``v`` with rigorous remainder bounds::

    (v + a.d)(w + b.d) in v w + (a.R)(b.R) + (v b + w a).d
    g(u) in g(u0) + g'(u0)(v - u0) + g''(U)/2 T^2 + g'(u0) a.d

where ``R = (0 +/- r_i)`` so that ``a.R`` encloses ``a.d``, ``U = v + a.R``
is the range of ``u``, ``u0 = mid(v)`` (exact) and ``T = (v - u0) + a.R``
encloses ``u - u0`` (Taylor with Lagrange remainder, xi between u0 and u,
both in the interval U). Operations without a rule (or outside the rule's
domain) use the plain range ``g(U)`` with no linear part, which is always a
valid enclosure.

``AFFINE_TEMPLATES`` maps op codes to source templates and ``AFFINE_NAMESPACE`` holds the
names the generated affine tape runs in (:mod:`dracon.verify.certify.arb_tape`);
the tape's argument ``K`` counts the kinks met during one evaluation (read
by :mod:`dracon.verify.certify.arb_cell`).
"""

from __future__ import annotations

import casadi as ca
from flint import arb

from dracon.verify.certify.arb_ops import (
    ACOS,
    ACOSH,
    ASIN,
    ASINH,
    ATANH,
    NAMESPACE,
    NAN,
    ONE,
    TWO,
    ZERO,
    atan2,
    fabs,
    fmax,
    fmin,
    if_else_zero,
    ipow,
    sq,
    truth,
)

# The interface used by the tape compiler and the cell evaluator (private
# to dracon.verify.certify.arb_engine*).
__all__ = ["AFFINE_TEMPLATES", "AFFINE_NAMESPACE", "HALF", "node_range"]

HALF = arb(0.5)
_POISON = (NAN, None)


def node_range(u, R):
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
        return (sq(v), None)
    return (sq(v) + sq((a * R)[0, 0]), a * (v * TWO))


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
    vn = g0 + g1 * (v - u0) + g2(U) * sq(T) * HALF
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
    return TWO * t * (ONE + sq(t))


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
    return -TWO * t * (ONE - sq(t))


def _asin01(u0):
    return u0.asin(), ONE / (ONE - u0 * u0).sqrt()


def _acos01(u0):
    return u0.acos(), -ONE / (ONE - u0 * u0).sqrt()


def _asin2(U):
    q = ONE - sq(U)
    return U / (q * q.sqrt())


def _asinh2(U):
    q = ONE + sq(U)
    return -U / (q * q.sqrt())


def _acosh2(U):
    q = sq(U) - ONE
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
    ca.OP_LOG: (lambda u0: (u0.log(), ONE / u0), lambda U: -ONE / sq(U), arb.log, _pos),
    ca.OP_SQRT: (_sqrt01, lambda U: -ONE / (4 * U * U.sqrt()), arb.sqrt, _pos),
    ca.OP_INV: (
        lambda u0: (ONE / u0, -ONE / (u0 * u0)),
        lambda U: TWO / ipow(U, 3),
        lambda U: ONE / U,
        _nonzero,
    ),
    ca.OP_ATAN: (
        lambda u0: (u0.atan(), ONE / (ONE + u0 * u0)),
        lambda U: -TWO * U / sq(ONE + sq(U)),
        arb.atan,
        None,
    ),
    ca.OP_SINH: (lambda u0: u0.sinh_cosh(), arb.sinh, arb.sinh, None),
    ca.OP_COSH: (lambda u0: u0.sinh_cosh()[::-1], arb.cosh, arb.cosh, None),
    ca.OP_TANH: (_tanh01, _tanh2, arb.tanh, None),
    ca.OP_ASIN: (_asin01, _asin2, ASIN, _inside1),
    ca.OP_ACOS: (_acos01, lambda U: -_asin2(U), ACOS, _inside1),
    ca.OP_ASINH: (
        lambda u0: (u0.asinh(), ONE / (ONE + u0 * u0).sqrt()),
        _asinh2,
        ASINH,
        None,
    ),
    ca.OP_ACOSH: (
        lambda u0: (u0.acosh(), ONE / (u0 * u0 - ONE).sqrt()),
        _acosh2,
        ACOSH,
        _gt1,
    ),
    ca.OP_ATANH: (
        lambda u0: (u0.atanh(), ONE / (ONE - u0 * u0)),
        lambda U: TWO * U / sq(ONE - sq(U)),
        ATANH,
        _inside1,
    ),
    ca.OP_ERF: (
        _erf01,
        lambda U: -TWO * _TWO_OVER_SQRT_PI * U * (-sq(U)).exp(),
        arb.erf,
        None,
    ),
    ca.OP_LOG1P: (
        lambda u0: (u0.log1p(), ONE / (ONE + u0)),
        lambda U: -ONE / sq(ONE + U),
        arb.log1p,
        _gtm1,
    ),
    ca.OP_EXPM1: (lambda u0: (u0.expm1(), u0.exp()), arb.exp, arb.expm1, None),
}


def _ipow_rule(k):
    """Taylor rule of u -> u**k for an int k (k not in {0, 1, 2})."""

    def g01(u0):
        p = ipow(u0, k - 1)
        return p * u0, p * k

    def g2(U):
        return ipow(U, k - 2) * (k * (k - 1))

    return (g01, g2, lambda U: ipow(U, k), None if k > 0 else _nonzero)


_IPOW_RULES = {}


def _aipow(u, k, R):
    if k == 0:
        return (ONE if node_range(u, R).is_finite() else NAN, None)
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


# Kinks (fabs / fmin / fmax whose argument straddles the kink) met during one
# affine evaluation are counted in ``K``, a one-element list the caller passes
# to the tape (the monotonicity test needs C^1): an explicit argument, no
# shared state.


def _kink(K):
    K[0] += 1


def _afabs(u, R, K):
    U = node_range(u, R)
    if not U.is_finite():
        return _POISON
    if U >= 0:
        return u
    if U <= 0:
        return _aneg(u)
    _kink(K)
    return (fabs(U), None)


def _afmax(u, w, R, K):
    U, W = node_range(u, R), node_range(w, R)
    if not (U.is_finite() and W.is_finite()):
        return _POISON
    if U >= W:
        return u
    if W >= U:
        return w
    _kink(K)
    return (fmax(U, W), None)


def _afmin(u, w, R, K):
    U, W = node_range(u, R), node_range(w, R)
    if not (U.is_finite() and W.is_finite()):
        return _POISON
    if U <= W:
        return u
    if W <= U:
        return w
    _kink(K)
    return (fmin(U, W), None)


def _ahypot(u, w, R):
    return _aun(_aadd(_asq(u, R), _asq(w, R)), R, _RULES[ca.OP_SQRT])


def _aatan2(y, x, R):
    X = node_range(x, R)
    if X > 0:  # atan2(y, x) = atan(y / x) for x > 0: smooth, keep the linear part
        return _aun(_adiv(y, x, R), R, _RULES[ca.OP_ATAN])
    return (atan2(node_range(y, R), X), None)


def _a0(f, u, R):
    """Range-only evaluation of a piecewise constant unary operation."""
    return (f(node_range(u, R)), None)


def _a02(f, u, w, R):
    return (f(node_range(u, R), node_range(w, R)), None)


def _aifz(c, x, R):
    C = node_range(c, R)
    if not C.is_finite():
        return _POISON
    t = truth(C)
    if t == 0:
        return (ZERO, None)
    if t == 1:
        return x
    return (if_else_zero(C, node_range(x, R)), None)


# op code -> template of the affine evaluation
AFFINE_TEMPLATES = {
    ca.OP_ASSIGN: "{0}",
    ca.OP_ADD: "_aadd({0}, {1})",
    ca.OP_SUB: "_asub({0}, {1})",
    ca.OP_MUL: "_amul({0}, {1}, R)",
    ca.OP_DIV: "_adiv({0}, {1}, R)",
    ca.OP_NEG: "_aneg({0})",
    ca.OP_TWICE: "_atwice({0})",
    ca.OP_INV: "_ainv({0}, R)",
    ca.OP_SQ: "_asq({0}, R)",
    ca.OP_FABS: "_afabs({0}, R, K)",
    ca.OP_POW: "_apow({0}, {1}, R)",
    ca.OP_CONSTPOW: "_apow({0}, {1}, R)",
    ca.OP_FMAX: "_afmax({0}, {1}, R, K)",
    ca.OP_FMIN: "_afmin({0}, {1}, R, K)",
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
    AFFINE_TEMPLATES.setdefault(_op, "_aun({0}, R, RULES[%d])" % _op)


AFFINE_NAMESPACE = dict(NAMESPACE)
for _f in (
    _aadd, _asub, _aneg, _atwice, _amul, _asq, _aun, _aipow, _ainv, _adiv, _apow,
    _afabs, _afmax, _afmin, _ahypot, _aatan2, _a0, _a02, _aifz,
):
    AFFINE_NAMESPACE[_f.__name__] = _f
AFFINE_NAMESPACE["RULES"] = _RULES
AFFINE_NAMESPACE["ZNODE"] = (ZERO, None)
