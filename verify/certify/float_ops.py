"""Interval kernels of :mod:`dracon.verify.certify.float_engine`: rounding, one rule per operation.

Outward-rounding helpers (``round_down``/``round_up`` for correctly rounded operations,
``_dnl``/``_upl`` for library functions), the interval rule of every
supported CasADi operation on ``(lo, hi)`` pairs of numpy arrays, the tables
mapping CasADi operation codes to them (:data:`SUPPORTED`), the instruction
kinds of a compiled tape, and :func:`check_fpu`. The soundness argument for
all of them is the docstring of :mod:`dracon.verify.certify.float_engine`.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

__all__ = ["check_fpu", "check_constants", "SUPPORTED"]

INF = math.inf
_NAN = math.nan
_C = 2.0**-51
_T = 2.0**-969
_CL = 2.0**-48  # library functions: >= 16 ulp
_GL = 1e-300
_PI = math.pi
_PIO2 = math.pi / 2
_TWOPI = 2 * math.pi
_TRIG_MAX = 2.0**20
_ENL = 1e-9
# The same constants as 0-d float64 arrays for the hot paths: numpy multiplies
# an array by a 0-d array faster than by a Python float (no scalar conversion
# per call), and with the same bits.
_C0, _T0, _CL0, _GL0 = np.array(_C), np.array(_T), np.array(_CL), np.array(_GL)
#: the constants of :func:`round_down` / :func:`round_up` (0-d arrays), for
#: evaluators that inline them
ROUND_T0, ROUND_C0 = _T0, _C0
_ENL0, _ONE0, _TWOPI0, _TRIG_MAX0 = np.array(_ENL), np.array(1.0), np.array(_TWOPI), np.array(_TRIG_MAX)


# check_fpu's operands and expected sums (read only; the sum is done at each call), written as
# hexadecimal literals: exact whatever the rounding mode at import (a library imported first may
# have set another one, under which pow(2, -1022) need not be exact)
_H = float.fromhex
_FPU_A = np.array([1.0, -1.0, _H("0x1p-1022"), _H("0x1p-1023")])
_FPU_B = np.array([_H("0x1.8p-53"), _H("-0x1.8p-53"), _H("-0x1p-1023"), _H("0x1p-1023")])
for _a in (_FPU_A, _FPU_B):
    _a.setflags(write=False)
_FPU_OK = [_H("0x1.0000000000001p0"), _H("-0x1.0000000000001p0"), _H("0x1p-1023"), _H("0x1p-1022")]


def check_fpu():
    """Raise RuntimeError unless numpy float64 rounds to nearest with subnormals.

    ``1 + 3*2^-54`` rounds up to ``1 + 2^-52`` only under round-to-nearest or
    upward; ``-(1 + 3*2^-54)`` rounds to ``-(1 + 2^-52)`` only under
    round-to-nearest or downward; ``2^-1022 - 2^-1023`` is a subnormal (0 under
    flush-to-zero, ``2^-1022`` under denormals-are-zero) and ``2^-1023 + 2^-1023``
    is ``2^-1022`` (0 under denormals-are-zero). One numpy addition of two
    arrays computes the four.
    """
    # numpy does the operations; their results are compared as Python floats (exactly)
    if (_FPU_A + _FPU_B).tolist() != _FPU_OK:
        raise RuntimeError(
            "floating-point environment is not IEEE round-to-nearest with subnormals "
            "(rounding mode changed, or flush-to-zero set by a library); "
            "interval bounds would not be sound"
        )


# ---------------------------------------------------------------------------
# Interval operations on (lo, hi) pairs of float arrays (or Python floats)
# ---------------------------------------------------------------------------


def round_down(x):
    return x - (np.abs(x) + _T0) * _C0


def round_up(x):
    return x + (np.abs(x) + _T0) * _C0


def _dnl(x):
    return x - (np.abs(x) * _CL0 + _GL0)


def _upl(x):
    return x + (np.abs(x) * _CL0 + _GL0)


def _pz(*xs):
    """0 where every endpoint given is finite, NaN otherwise (poison term)."""
    acc = 0.0
    for x in xs:
        acc = acc + (x - x)
    return acc


def _finite(lo, hi):
    return np.isfinite(lo) & np.isfinite(hi)


def add(x, y):
    return round_down(x[0] + y[0]), round_up(x[1] + y[1])


def sub(x, y):
    return round_down(x[0] - y[1]), round_up(x[1] - y[0])


def neg(x):
    return -x[1], -x[0]


def twice(x):
    return 2.0 * x[0], 2.0 * x[1]  # exact (overflow gives inf: poison)


def mul(x, y):
    a, b = x
    c, d = y
    p1, p2, p3, p4 = a * c, a * d, b * c, b * d
    lo = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
    hi = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
    return round_down(lo), round_up(hi)


def mulc(x, c):
    """x times the exact double c."""
    if c >= 0:
        return round_down(x[0] * c), round_up(x[1] * c)
    return round_down(x[1] * c), round_up(x[0] * c)


def _mag_lo(lo, hi):
    """min |t| over [lo, hi] (0 if it straddles 0). May be finite for a NaN
    input; the matching upper magnitude ``max(-lo, hi)`` then carries the NaN."""
    return np.where(lo >= 0, lo, np.where(hi <= 0, -hi, 0.0))


def sq(x):
    lo, hi = x
    m0 = _mag_lo(lo, hi)
    m1 = np.maximum(-lo, hi)
    return np.maximum(round_down(m0 * m0), 0.0), round_up(m1 * m1)


def fabs(x):
    lo, hi = x
    return _mag_lo(lo, hi), np.maximum(-lo, hi)


def _nonzero_ok(lo, hi):
    # NaN compares false; an infinite endpoint is rejected (1/inf = 0 would
    # turn a poison into a finite value)
    return ((lo > 0) | (hi < 0)) & (np.abs(lo) < INF) & (np.abs(hi) < INF)


def div(x, y):
    a, b = x
    c, d = y
    ok = _nonzero_ok(c, d)
    with np.errstate(all="ignore"):
        q1, q2, q3, q4 = a / c, a / d, b / c, b / d
    lo = np.minimum(np.minimum(q1, q2), np.minimum(q3, q4))
    hi = np.maximum(np.maximum(q1, q2), np.maximum(q3, q4))
    return np.where(ok, round_down(lo), _NAN), np.where(ok, round_up(hi), _NAN)


def divc(x, c):
    """x divided by the exact double c (constant)."""
    if not (c != 0 and math.isfinite(c)):
        return x[0] + _NAN, x[1] + _NAN
    if c > 0:
        return round_down(x[0] / c), round_up(x[1] / c)
    return round_down(x[1] / c), round_up(x[0] / c)


def inv(y):
    c, d = y
    ok = _nonzero_ok(c, d)
    with np.errstate(all="ignore"):
        lo, hi = 1.0 / d, 1.0 / c
    return np.where(ok, round_down(lo), _NAN), np.where(ok, round_up(hi), _NAN)


def sqrt(x):
    lo, hi = x
    ok = lo >= 0
    with np.errstate(all="ignore"):
        slo, shi = np.sqrt(np.where(ok, lo, 0.0)), np.sqrt(hi)
    return np.where(ok, np.maximum(round_down(slo), 0.0), _NAN), np.where(ok, round_up(shi), _NAN)


def _trig(x, fn, pmax, pmin):
    """Range of sin (fn = np.sin, critical points pmax = pi/2, pmin = -pi/2
    modulo 2 pi) or cos (0, pi)."""
    a, b = x
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    with np.errstate(all="ignore"):
        fa, fb = fn(a), fn(b)
        lo = _dnl(np.minimum(fa, fb))
        hi = _upl(np.maximum(fa, fb))
        aa, ab = np.abs(a), np.abs(b)
        ea = a - _ENL0 * (_ONE0 + aa)
        eb = b + _ENL0 * (_ONE0 + ab)
        has_max = np.ceil((ea - pmax) / _TWOPI0) <= np.floor((eb - pmax) / _TWOPI0)
        has_min = np.ceil((ea - pmin) / _TWOPI0) <= np.floor((eb - pmin) / _TWOPI0)
        # ~p | ~q | ~r as ~(p & q & r) (the same booleans, fewer calls)
        full = ~(((b - a) < _TWOPI0) & (aa <= _TRIG_MAX0) & (ab <= _TRIG_MAX0))
    hi = np.where(has_max | full, 1.0, np.minimum(hi, 1.0))
    lo = np.where(has_min | full, -1.0, np.maximum(lo, -1.0))
    p = _pz(a, b)  # infinite or NaN argument: poison
    return lo + p, hi + p


_PIO2_0, _MPIO2_0, _ZERO0, _PI0 = np.array(_PIO2), np.array(-_PIO2), np.array(0.0), np.array(_PI)


def sin(x):
    return _trig(x, np.sin, _PIO2_0, _MPIO2_0)


def cos(x):
    return _trig(x, np.cos, _ZERO0, _PI0)


def exp(x):
    lo, hi = x
    with np.errstate(all="ignore"):
        p = _pz(lo, hi)
        return np.maximum(_dnl(np.exp(lo)), 0.0) + p, _upl(np.exp(hi)) + p


def log(x):
    lo, hi = x
    ok = lo > 0
    with np.errstate(all="ignore"):
        llo, lhi = np.log(np.where(ok, lo, 1.0)), np.log(hi)
    return np.where(ok, _dnl(llo), _NAN), np.where(ok, _upl(lhi), _NAN)


def _monotone_bounded(fn, bound):
    def op(x):
        lo, hi = x
        with np.errstate(all="ignore"):
            p = _pz(lo, hi)
            return np.maximum(_dnl(fn(lo)), -bound) + p, np.minimum(_upl(fn(hi)), bound) + p

    return op


atan = _monotone_bounded(np.arctan, _PIO2 + 1e-15)
tanh = _monotone_bounded(np.tanh, 1.0)


def _fmax(x, y):
    p = _pz(x[0], x[1], y[0], y[1])
    return np.maximum(x[0], y[0]) + p, np.maximum(x[1], y[1]) + p


def _fmin(x, y):
    p = _pz(x[0], x[1], y[0], y[1])
    return np.minimum(x[0], y[0]) + p, np.minimum(x[1], y[1]) + p


def _boolean(one, zero, p):
    """{0,1}-valued interval: [1,1] where ``one``, [0,0] where ``zero``, else [0,1]."""
    return np.where(one, 1.0, 0.0) + p, np.where(zero, 0.0, 1.0) + p


def _lt(x, y):
    return _boolean(x[1] < y[0], x[0] >= y[1], _pz(x[0], x[1], y[0], y[1]))


def _le(x, y):
    return _boolean(x[1] <= y[0], x[0] > y[1], _pz(x[0], x[1], y[0], y[1]))


def _eq(x, y):
    one = (x[0] == x[1]) & (y[0] == y[1]) & (x[0] == y[0])
    zero = (x[1] < y[0]) | (y[1] < x[0])
    return _boolean(one, zero, _pz(x[0], x[1], y[0], y[1]))


def _ne(x, y):
    lo, hi = _eq(x, y)
    return 1.0 - hi, 1.0 - lo


def _is_zero(x):
    return (x[0] == 0) & (x[1] == 0)


def _not_zero(x):
    return (x[0] > 0) | (x[1] < 0)


def _not(x):
    return _boolean(_is_zero(x), _not_zero(x), _pz(x[0], x[1]))


def _and(x, y):
    return _boolean(
        _not_zero(x) & _not_zero(y), _is_zero(x) | _is_zero(y), _pz(x[0], x[1], y[0], y[1])
    )


def _or(x, y):
    return _boolean(
        _not_zero(x) | _not_zero(y), _is_zero(x) & _is_zero(y), _pz(x[0], x[1], y[0], y[1])
    )


def _sign(x):
    p = _pz(x[0], x[1])
    return np.sign(x[0]) + p, np.sign(x[1]) + p  # sign is nondecreasing


def _if_else_zero(c, x):
    # CasADi: c == 0 ? 0 : x (x is not looked at when c is exactly 0)
    pc = _pz(c[0], c[1])
    z = _is_zero(c)
    t = _not_zero(c)
    px = np.where(z, 0.0, _pz(x[0], x[1]))
    lo = np.where(z, 0.0, np.where(t, x[0], np.minimum(x[0], 0.0)))
    hi = np.where(z, 0.0, np.where(t, x[1], np.maximum(x[1], 0.0)))
    return lo + pc + px, hi + pc + px


def _pow_mag(m, k, down):
    """m**k for m >= 0 (array) and int k >= 1 with directed rounding per step."""
    r = None
    base = m
    rnd = round_down if down else round_up
    while k:
        if k & 1:
            r = base if r is None else rnd(r * base)
        k >>= 1
        if k:
            base = rnd(base * base)
    return np.maximum(r, 0.0) if down else r


def ipow(x, k):
    lo, hi = x
    if k == 0:
        p = _pz(lo, hi)
        return 1.0 + p, 1.0 + p  # CasADi: pow(x, 0) = 1
    if k < 0:
        return inv(ipow(x, -k))
    if k == 1:
        return x
    if k == 2:
        return sq(x)
    if k % 2 == 0:
        m0 = _mag_lo(lo, hi)
        m1 = np.maximum(-lo, hi)
        return _pow_mag(m0, k, True), _pow_mag(m1, k, False)
    # odd k: x^k is increasing; sign(t) |t|^k with the magnitude rounded
    # away from the bound's side
    alo, ahi = np.abs(lo), np.abs(hi)
    lo_k = np.where(lo >= 0, _pow_mag(alo, k, True), -_pow_mag(alo, k, False))
    hi_k = np.where(hi >= 0, _pow_mag(ahi, k, False), -_pow_mag(ahi, k, True))
    return lo_k, hi_k


# ---------------------------------------------------------------------------
# Derivative enclosures of the functions with a linearized affine rule
# (float_affine, float_levels): d_f(x) encloses f' over x; d_f_of_range(nat)
# gives the same from nat = f(x) where f' is built on f(x).
# ---------------------------------------------------------------------------


def d_inv(x):
    return neg(sq(inv(x)))


def d_sqrt(x):
    return mulc(inv(sqrt(x)), 0.5)


def d_atan(x):
    return inv(add(sq(x), (1.0, 1.0)))


def d_tanh(x):
    return sub((1.0, 1.0), sq(tanh(x)))


def d_cos(x):
    return neg(sin(x))


def d_inv_of_range(nat):
    return neg(sq(nat))  # _d_inv: -(1/x)^2, 1/x = nat


def d_sqrt_of_range(nat):
    return mulc(inv(nat), 0.5)  # _d_sqrt: 0.5 / sqrt(x), sqrt(x) = nat


def d_exp_of_range(nat):
    return nat


def d_tanh_of_range(nat):
    return sub((1.0, 1.0), sq(nat))  # _d_tanh: 1 - tanh(x)^2


#: f -> (d_f, d_f_of_range or None) for the linearized functions
DERIVATIVES = {
    inv: (d_inv, d_inv_of_range),
    sqrt: (d_sqrt, d_sqrt_of_range),
    sin: (cos, None),
    cos: (d_cos, None),
    exp: (exp, d_exp_of_range),
    log: (inv, None),
    atan: (d_atan, None),
    tanh: (d_tanh, d_tanh_of_range),
}

#: constants of the affine rules (float_affine's soundness argument): the
#: rounding allowance E, the absolute guard TINY, the factor S on sums of
#: error terms; and (S, TINY, E, 0.5, 2.0) as 0-d arrays for the fast paths
AFFINE_E, AFFINE_TINY, AFFINE_S = 2.0**-50, 2.0**-1000, 1.0 + 2.0**-40
AFFINE_CONSTANTS0 = (np.array(AFFINE_S), np.array(AFFINE_TINY), np.array(AFFINE_E), np.array(0.5), np.array(2.0))


def check_constants(where, pairs):
    """Raise RuntimeError unless each ``(value, hexadecimal literal)`` pair is equal.

    A module's float constants (``2.0**-51``, ``1e-300``) are computed when it is
    compiled, by ``pow`` and the decimal parser under the rounding mode of that
    moment: compiled after a library that sets another mode was imported (codac's
    IBEX sets upward rounding on import), ``2.0**-51`` is not 2^-51. A
    hexadecimal literal is read exactly in any mode.
    """
    bad = [h for v, h in pairs if float(v) != float.fromhex(h)]
    if bad:
        raise RuntimeError(f"{where}: the constants {bad} are not the doubles they spell (the module was compiled "
                           "under a non-default rounding mode, after a library that sets one was imported): "
                           "delete its __pycache__ and import dracon first")


check_constants(__name__, [(_C, "0x1p-51"), (_T, "0x1p-969"), (_CL, "0x1p-48"), (_GL, "0x1.56e1fc2f8f359p-997"),
                           (_TRIG_MAX, "0x1p20"), (_ENL, "0x1.12e0be826d695p-30"), (AFFINE_E, "0x1p-50"),
                           (AFFINE_TINY, "0x1p-1000"), (AFFINE_S, "0x1.0000000001p0")])


def affine_rounding(*terms):
    """The rounding allowance of an affine rule: sum_t |t| E, scaled by S, plus TINY twice.

    ``terms`` are magnitudes already reduced (|c| or the sum of |v|), arrays
    or floats; the 0-d constants keep numpy's scalar fast path.
    """
    S0, TINY0, E0 = AFFINE_CONSTANTS0[:3]
    s = terms[0] * E0
    for t in terms[1:]:
        s = s + t * E0
    return (s * S0 + TINY0) + TINY0


def affine_linearization(F0, F1, P, xc, a, b, m):
    """The slope and the terms of the error of a linearized unary rule (the fast affine paths).

    ``fn`` is replaced on ``[a, b]`` by ``fm + s (x - m)`` around the point
    ``m`` (the centre ``xc`` clamped to ``[a, b]``): ``(F0, F1) = fn((m, m))``,
    ``P = (P0, P1)`` encloses ``fn'`` on ``[a, b]`` (float_affine's soundness
    argument). Elementwise, so one code for any shape of the operands
    (float_affine's one node, float_levels' group of nodes).

    Returns
    -------
    fm, er0, s, dev, dist, sd, c
        ``fm`` the midpoint of ``fn(m)`` and ``er0`` its radius, ``s`` the
        slope and ``dev`` its radius, ``dist >= |x - m|``, ``sd = s (xc - m)``
        and the new centre ``c = fm + sd``.
    """
    H0 = AFFINE_CONSTANTS0[3]
    P0, P1 = P
    fm = H0 * F0 + H0 * F1
    er0 = round_up(np.maximum(F1 - fm, fm - F0))
    s = H0 * P0 + H0 * P1
    dev = round_up(np.maximum(P1 - s, s - P0))
    dist = round_up(np.maximum(b - m, m - a))
    sd = s * (xc - m)
    return fm, er0, s, dev, dist, sd, fm + sd


def affine_linearization_error(s, xe, xc, m, er0, dev, dist, fm, sd, c, A):
    """The error term of a linearized unary rule from :func:`affine_linearization`'s terms.

    ``xe`` is the operand's error term and ``A`` the sum of ``|v|`` of the
    result's noise coefficients ``v = s xv`` (their layout is the caller's).
    """
    S0, TINY0, E0 = AFFINE_CONSTANTS0[:3]
    sa = np.abs(s)
    return (((((sa * xe) * S0 + TINY0) + er0 + ((dev * dist) * S0 + TINY0)
              + affine_rounding(np.abs(fm), np.abs(sd), np.abs(c), A)) + ((sa * np.abs(xc - m)) * S0 + TINY0) * E0)
            * S0 + TINY0)


UNARY_RULES = {
    ca.OP_NEG: neg,
    ca.OP_TWICE: twice,
    ca.OP_SQ: sq,
    ca.OP_INV: inv,
    ca.OP_SQRT: sqrt,
    ca.OP_SIN: sin,
    ca.OP_COS: cos,
    ca.OP_FABS: fabs,
    ca.OP_EXP: exp,
    ca.OP_LOG: log,
    ca.OP_ATAN: atan,
    ca.OP_TANH: tanh,
    ca.OP_SIGN: _sign,
    ca.OP_NOT: _not,
}
BINARY_RULES = {
    ca.OP_ADD: add,
    ca.OP_SUB: sub,
    ca.OP_MUL: mul,
    ca.OP_DIV: div,
    ca.OP_FMAX: _fmax,
    ca.OP_FMIN: _fmin,
    ca.OP_LT: _lt,
    ca.OP_LE: _le,
    ca.OP_EQ: _eq,
    ca.OP_NE: _ne,
    ca.OP_AND: _and,
    ca.OP_OR: _or,
    ca.OP_IF_ELSE_ZERO: _if_else_zero,
}
# operations with discontinuities: mean-value form and monotonicity rule off
JUMP_OPS = {
    ca.OP_SIGN, ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE, ca.OP_NOT, ca.OP_AND,
    ca.OP_OR, ca.OP_IF_ELSE_ZERO,
}
OP_NAMES = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}
#: names of the supported CasADi operations
SUPPORTED = tuple(
    sorted(
        [OP_NAMES[o] for o in list(UNARY_RULES) + list(BINARY_RULES)]
        + ["OP_CONST", "OP_INPUT", "OP_OUTPUT", "OP_ASSIGN",
           "OP_POW (constant integer exponent)", "OP_CONSTPOW (constant integer exponent)"]
    )
)


# instruction kinds of a compiled tape (float_tape.Tape; also read by float_affine)
K_IN, K_OUT, K_CONST, K_ASSIGN, K_UNARY, K_BINARY, K_MULC, K_DIVC, K_IPOW = range(9)
