"""Vectorized interval evaluation of CasADi SX graphs and certified maxima.

A faster companion of :mod:`dracon.verify.interval` (arb balls, one cell at a
time): here every SX node holds two numpy arrays ``lo``, ``hi`` of shape
(k,), one entry per cell, so a whole batch of cells is bounded by one pass
over the graph. :func:`certified_max`, :func:`certify_le` and
:func:`certified_max_abs` return the result types of ``interval``
(:class:`MaxResult`, :class:`LeResult`).

Soundness argument (why every enclosure contains the exact value)
-----------------------------------------------------------------
*Which function.* The certificate is for the real function defined by the SX
graph with its double constants, in exact real arithmetic. CasADi stores
every constant as a double and every double is used as the exact binary
number it is (a decimal such as 0.001 was rounded when the graph was
built). Fixed parameters given as decimal strings or Fractions are entered
as the interval of the two doubles around them.

*Floating-point environment.* The arithmetic below is numpy float64 (SSE2 /
AVX on x86_64), which is IEEE 754 binary64 with round-to-nearest as long as
nobody changed the rounding mode or switched on flush-to-zero /
denormals-are-zero (some ``-ffast-math`` shared libraries do that when
loaded). :func:`check_fpu` tests both (a sum that rounds differently in each
directed mode, subnormal products and operands) before every evaluation
batch and raises if the environment is not the default one.

*Basic operations (+, -, *, /, sqrt).* IEEE 754 rounds them correctly: for a
finite computed result ``r`` of an exact real ``v``, ``|v - r| <= 2^-53 |r|``
when ``r`` is normal and ``<= 2^-1075`` otherwise. A lower endpoint is then
replaced by ``RN(r - d)``, an upper one by ``RN(r + d)``, with ``d = RN(|r| +
T) C``, ``C = 2^-51``, ``T = 2^-969`` (the product by the power of two ``C`` is
exact, ``d >= max(2^-51 |r|, 2^-1020)``, ``d <= 2^-50 |r| + 2^-1019``). If
``|r| >= 2^-1000``: ``RN(r - d) <= r - d + 2^-53 |r - d| + 2^-1075 <= r -
(3 * 2^-53 - 2^-103) |r| + 2^-1071 < r - 2^-53 |r| <= v``. If ``|r| <
2^-1000``: ``RN(r - d) <= r - 2^-1020 + 2^-1052 < r - 2^-1053 <= v``.
Symmetrically for upper endpoints. This costs four cheap numpy calls where
one ``np.nextafter`` costs as much as six adds, and widens by 2-4 ulp instead
of 1: immaterial at the 1e-2 gaps asked for. Negation, ``fabs``, ``fmin``,
``fmax``, the comparisons and the constants are exact and are not widened.
Interval rules: the product takes min/max of the four endpoint products
(each rounded, then the min and max widened); ``sq`` and ``fabs``
use the tight one-variable rules (``[min|x|^2, max|x|^2]``); a quotient or
reciprocal needs a denominator interval that excludes 0; ``sqrt`` needs
``lo >= 0``; integer powers (``pow``/``constpow`` whose exponent is a
constant integer) multiply magnitudes with the same rounding per step, using
monotonicity of ``x^k`` for odd ``k`` and ``|x|^k`` for even ``k``.

*Library functions (sin, cos, exp, log, atan, tanh).* numpy calls either
glibc (its manual's table of known errors lists 1 ulp for ``sin``/``cos`` in
double on x86_64) or, on AVX-512 CPUs, SVML kernels documented with a maximum
error of 4 ulp. Each value ``f`` is widened by ``d = |f| 2^-48 + 1e-300`` (at
least 16 ulp; the rounding of ``f - d`` costs at most one more; the absolute
guard covers subnormal results), then clamped to the function's range
(``[-1, 1]`` for sin/cos). The accuracy of the library on the machine is
checked against arb in ``tests/test_ivec.py`` (measured here: 0.51 ulp).
Arguments of sin/cos beyond ``2^20`` in magnitude give
``[-1, 1]``. For ``[a, b]`` with ``b - a < 2 pi`` the range of sin is the
hull of ``sin a``, ``sin b`` plus +1 if the interval contains a point ``pi/2
+ 2 k pi`` and -1 if it contains ``-pi/2 + 2 k pi`` (cos: ``2 k pi`` and ``pi
+ 2 k pi``); between such points sin is monotone. The test uses ``a' = a -
1e-9 (1 + |a|)``, ``b' = b + 1e-9 (1 + |b|)`` and ``ceil((a' - p)/(2 pi)) <=
floor((b' - p)/(2 pi))`` in floats: for ``|a|, |b| <= 2^20`` the rounding
error of that float expression, including the errors of the double
constants ``pi/2`` and ``2 pi``, is below ``1e-14 (2 + |a|)`` in units of
``x``, five orders of magnitude less than the enlargement, so a critical point
inside ``[a, b]`` is never missed; the enlargement can only add an extremum
that lies within ``1e-9 (1 + |x|)`` of an endpoint, where the overestimate is
at most ``(1e-9 (1 + |x|))^2 / 2``. ``exp``, ``log``, ``atan`` and ``tanh`` are
monotone: endpoint values, widened as above.

*Undefined points and overflow ("poison").* Every operation keeps the rule:
if an endpoint of an operand is NaN or infinite, an endpoint of the result
is NaN or infinite. Arithmetic does so by itself (``inf - inf``, ``0 * inf``
give NaN); the operations that could turn a non-finite operand into a finite
result (division, reciprocal, sin, cos, exp, atan, tanh, sign, fmin, fmax,
comparisons, ``pow(x, 0)``) return NaN explicitly, and so do a denominator
interval containing 0, ``sqrt`` of an interval reaching below 0 and ``log`` of
one reaching 0. So an output is finite on a cell only if every intermediate
of its graph is finite there (the semantics of ``interval.py``), and a
non-finite output makes the cell's bound infinite: an undefined point or an
overflow can leave a cell unresolved but never produce a finite wrong bound.
Since overflow is poison, the widening formulas above only need to hold for
finite results.

*Mean-value form.* For a cell ``X`` with centre ``c`` (a double inside the
cell) ``f(X) ⊂ f([c, c]) + sum_i J_i(X) (X_i - c_i)``, where ``J(X)`` is the
interval evaluation of CasADi's Jacobian graph over the cell and
``f([c, c])`` the interval evaluation at the degenerate box (not a float).
This is the mean-value theorem along the segment from ``c`` to ``x``: for
graphs built from operations smooth on their domains plus ``fabs``, ``fmin``,
``fmax`` the function is Lipschitz on the cell when its natural enclosure and
``J(X)`` are finite (every factor of the chain rule is then bounded on the
cell), so along the segment it is absolutely continuous, its derivative
exists almost everywhere and equals the AD formula with ``sign``/comparison
values in their interval hulls (where an argument of ``fabs`` vanishes on a
set of positive length its derivative vanishes almost everywhere there), so
the increment lies in ``J(X) . (x - c)``. The result is intersected with the natural enclosure.
If the value graph itself contains a jump (comparisons, ``if_else``,
``sign``) the mean-value form and the monotonicity rule are switched off
(:attr:`VecFunction.smooth`); a non-finite ``J(X)`` falls back to the natural
enclosure on that cell.

*Affine arithmetic.* With :attr:`VecFunction.affine` = ``"full"`` (the
default) the value+Jacobian tape of the centred form is evaluated by
:func:`dracon.verify.ivec_affine.run_affine` instead of plain intervals:
every node carries an affine form in the normalised box variables plus an
error term, intersected node by node with the interval rule above (see that
module's docstring for its soundness argument). It encloses the same node
values at every point of the cell, so the natural enclosure, ``J(X)`` and
everything built on them above stay valid; ``True`` only intersects the
output values with the affine enclosure, ``False`` is plain intervals.

*Branch and bound.* The cells of the pool together with the discarded ones
cover the box: a bisection shares the split coordinate (a double strictly
between the ends); a cell is discarded only when its certified upper bound is
<= a value that is certainly attained (the lower endpoint of an interval
evaluation at a point of the box, so the function there is >= it). The
monotonicity rule (under the conditions of the mean-value form) replaces a
cell by a face: if ``s J_ki(X) > 0`` on the cell
(``s`` = -1 for the ``-y_k`` part of ``|y_k|``) the objective part ``s y_k`` is
increasing in ``x_i`` on the cell, so its maximum over the cell is attained on
the face ``x_i = hi_i``; ``J_ki(X) = [0, 0]`` means ``y_k`` does not vary with
``x_i`` there. Bounds of a cell stay valid for its faces and children. The
reported ``upper`` is the maximum over the remaining cells (and the attained
value), so ``max f <= upper``; ``lower`` is attained at the returned point
``x``, which is re-evaluated in CasADi floats as an independent check.

Unsupported: CasADi operations other than those in :data:`SUPPORTED` (e.g.
``tan``, ``asin``, ``atan2``, ``erf``, non-integer or non-constant powers)
raise :class:`UnsupportedOperationError` when the function is compiled.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from fractions import Fraction

import casadi as ca
import numpy as np

# result types and the error class are shared with the arb engine
from dracon.verify.interval import LeResult, MaxResult, UnsupportedOperationError

__all__ = [
    "VecFunction",
    "certified_max",
    "certified_max_abs",
    "certify_le",
    "check_fpu",
    "SUPPORTED",
    "MaxResult",
    "LeResult",
    "UnsupportedOperationError",
]

_INF = math.inf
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


def check_fpu():
    """Raise RuntimeError unless numpy float64 rounds to nearest with subnormals.

    ``1 + 3*2^-54`` rounds up to ``1 + 2^-52`` only under round-to-nearest or
    upward; ``-(1 + 3*2^-54)`` rounds to ``-(1 + 2^-52)`` only under
    round-to-nearest or downward; ``2^-1022 * 0.5`` is a subnormal (0 under
    flush-to-zero) and ``2^-1023 * 2`` is ``2^-1022`` (0 under
    denormals-are-zero).
    """
    a = np.array([1.0, -1.0, 2.0**-1022, 2.0**-1023])
    b = np.array([3 * 2.0**-54, -3 * 2.0**-54, 0.0, 0.0])
    s = a + b
    t = a[2:] * np.array([0.5, 2.0])
    ok = (s[0] == 1 + 2.0**-52 and s[1] == -(1 + 2.0**-52) and t[0] == 2.0**-1023
          and t[1] == 2.0**-1022)
    if not ok:
        raise RuntimeError(
            "floating-point environment is not IEEE round-to-nearest with subnormals "
            "(rounding mode changed, or flush-to-zero set by a library); "
            "interval bounds would not be sound"
        )


# ---------------------------------------------------------------------------
# Interval operations on (lo, hi) pairs of float arrays (or Python floats)
# ---------------------------------------------------------------------------


def _dn(x):
    return x - (np.abs(x) + _T) * _C


def _up(x):
    return x + (np.abs(x) + _T) * _C


def _dnl(x):
    return x - (np.abs(x) * _CL + _GL)


def _upl(x):
    return x + (np.abs(x) * _CL + _GL)


def _pz(*xs):
    """0 where every endpoint given is finite, NaN otherwise (poison term)."""
    acc = 0.0
    for x in xs:
        acc = acc + (x - x)
    return acc


def _finite(lo, hi):
    return np.isfinite(lo) & np.isfinite(hi)


def _add(x, y):
    return _dn(x[0] + y[0]), _up(x[1] + y[1])


def _sub(x, y):
    return _dn(x[0] - y[1]), _up(x[1] - y[0])


def _neg(x):
    return -x[1], -x[0]


def _twice(x):
    return 2.0 * x[0], 2.0 * x[1]  # exact (overflow gives inf: poison)


def _mul(x, y):
    a, b = x
    c, d = y
    p1, p2, p3, p4 = a * c, a * d, b * c, b * d
    lo = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
    hi = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
    return _dn(lo), _up(hi)


def _mulc(x, c):
    """x times the exact double c."""
    if c >= 0:
        return _dn(x[0] * c), _up(x[1] * c)
    return _dn(x[1] * c), _up(x[0] * c)


def _mag_lo(lo, hi):
    """min |t| over [lo, hi] (0 if it straddles 0). May be finite for a NaN
    input; the matching upper magnitude ``max(-lo, hi)`` then carries the NaN."""
    return np.where(lo >= 0, lo, np.where(hi <= 0, -hi, 0.0))


def _sq(x):
    lo, hi = x
    m0 = _mag_lo(lo, hi)
    m1 = np.maximum(-lo, hi)
    return np.maximum(_dn(m0 * m0), 0.0), _up(m1 * m1)


def _fabs(x):
    lo, hi = x
    return _mag_lo(lo, hi), np.maximum(-lo, hi)


def _nonzero_ok(lo, hi):
    # NaN compares false; an infinite endpoint is rejected (1/inf = 0 would
    # turn a poison into a finite value)
    return ((lo > 0) | (hi < 0)) & (np.abs(lo) < _INF) & (np.abs(hi) < _INF)


def _div(x, y):
    a, b = x
    c, d = y
    ok = _nonzero_ok(c, d)
    with np.errstate(all="ignore"):
        q1, q2, q3, q4 = a / c, a / d, b / c, b / d
    lo = np.minimum(np.minimum(q1, q2), np.minimum(q3, q4))
    hi = np.maximum(np.maximum(q1, q2), np.maximum(q3, q4))
    return np.where(ok, _dn(lo), _NAN), np.where(ok, _up(hi), _NAN)


def _divc(x, c):
    """x divided by the exact double c (constant)."""
    if not (c != 0 and math.isfinite(c)):
        return x[0] + _NAN, x[1] + _NAN
    if c > 0:
        return _dn(x[0] / c), _up(x[1] / c)
    return _dn(x[1] / c), _up(x[0] / c)


def _inv(y):
    c, d = y
    ok = _nonzero_ok(c, d)
    with np.errstate(all="ignore"):
        lo, hi = 1.0 / d, 1.0 / c
    return np.where(ok, _dn(lo), _NAN), np.where(ok, _up(hi), _NAN)


def _sqrt(x):
    lo, hi = x
    ok = lo >= 0
    with np.errstate(all="ignore"):
        slo, shi = np.sqrt(np.where(ok, lo, 0.0)), np.sqrt(hi)
    return np.where(ok, np.maximum(_dn(slo), 0.0), _NAN), np.where(ok, _up(shi), _NAN)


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
        ea = a - _ENL * (1.0 + np.abs(a))
        eb = b + _ENL * (1.0 + np.abs(b))
        has_max = np.ceil((ea - pmax) / _TWOPI) <= np.floor((eb - pmax) / _TWOPI)
        has_min = np.ceil((ea - pmin) / _TWOPI) <= np.floor((eb - pmin) / _TWOPI)
        full = ~((b - a) < _TWOPI) | ~(np.abs(a) <= _TRIG_MAX) | ~(np.abs(b) <= _TRIG_MAX)
    hi = np.where(has_max | full, 1.0, np.minimum(hi, 1.0))
    lo = np.where(has_min | full, -1.0, np.maximum(lo, -1.0))
    p = _pz(a, b)  # infinite or NaN argument: poison
    return lo + p, hi + p


def _sin(x):
    return _trig(x, np.sin, _PIO2, -_PIO2)


def _cos(x):
    return _trig(x, np.cos, 0.0, _PI)


def _exp(x):
    lo, hi = x
    with np.errstate(all="ignore"):
        p = _pz(lo, hi)
        return np.maximum(_dnl(np.exp(lo)), 0.0) + p, _upl(np.exp(hi)) + p


def _log(x):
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


_atan = _monotone_bounded(np.arctan, _PIO2 + 1e-15)
_tanh = _monotone_bounded(np.tanh, 1.0)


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
    rnd = _dn if down else _up
    while k:
        if k & 1:
            r = base if r is None else rnd(r * base)
        k >>= 1
        if k:
            base = rnd(base * base)
    return np.maximum(r, 0.0) if down else r


def _ipow(x, k):
    lo, hi = x
    if k == 0:
        p = _pz(lo, hi)
        return 1.0 + p, 1.0 + p  # CasADi: pow(x, 0) = 1
    if k < 0:
        return _inv(_ipow(x, -k))
    if k == 1:
        return x
    if k == 2:
        return _sq(x)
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


_UNARY = {
    ca.OP_NEG: _neg,
    ca.OP_TWICE: _twice,
    ca.OP_SQ: _sq,
    ca.OP_INV: _inv,
    ca.OP_SQRT: _sqrt,
    ca.OP_SIN: _sin,
    ca.OP_COS: _cos,
    ca.OP_FABS: _fabs,
    ca.OP_EXP: _exp,
    ca.OP_LOG: _log,
    ca.OP_ATAN: _atan,
    ca.OP_TANH: _tanh,
    ca.OP_SIGN: _sign,
    ca.OP_NOT: _not,
}
_BINARY = {
    ca.OP_ADD: _add,
    ca.OP_SUB: _sub,
    ca.OP_MUL: _mul,
    ca.OP_DIV: _div,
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
_JUMPS = {
    ca.OP_SIGN, ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE, ca.OP_NOT, ca.OP_AND,
    ca.OP_OR, ca.OP_IF_ELSE_ZERO,
}
_OP_NAMES = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}
#: names of the supported CasADi operations
SUPPORTED = tuple(
    sorted(
        [_OP_NAMES[o] for o in list(_UNARY) + list(_BINARY)]
        + ["OP_CONST", "OP_INPUT", "OP_OUTPUT", "OP_ASSIGN",
           "OP_POW (constant integer exponent)", "OP_CONSTPOW (constant integer exponent)"]
    )
)


# ---------------------------------------------------------------------------
# Tape
# ---------------------------------------------------------------------------

_IN, _OUT, _CONST, _ASSIGN, _U, _B, _MULC, _DIVC, _IPOW = range(9)


class _Tape:
    """A compiled SX algorithm: list of (kind, out, a, b) instructions.

    ``run(zlo, zhi)`` takes (n_in, k) arrays and returns (n_out, k) arrays
    ``lo``, ``hi``; structural zeros of the outputs are exactly 0.
    """

    def __init__(self, fun, out_pos, n_out):
        if not fun.is_a("SXFunction"):
            raise TypeError("expected an SX casadi.Function (call .expand() on MX functions)")
        if fun.n_in() != 1 or not fun.sparsity_in(0).is_dense() or fun.size2_in(0) != 1:
            raise ValueError("the function must have exactly one dense column-vector input")
        self.n_in = fun.nnz_in(0)
        self.n_out = n_out
        self.nw = int(fun.sz_w())
        ops = []
        const_of = {}  # work slot -> constant value currently stored there
        jumps = False
        # bit masks over the inputs: dep[w] = inputs slot w depends on;
        # pdep[w] = inputs of the operands of domain-restricted operations
        # (denominators, sqrt/log arguments) upstream of w: the dimensions to
        # split when an enclosure is not finite
        dep, pdep = {}, {}
        self.out_pdep = [0] * n_out
        for k in range(fun.n_instructions()):
            op = fun.instruction_id(k)
            ins = list(fun.instruction_input(k))
            outs = list(fun.instruction_output(k))
            if op == ca.OP_INPUT:
                if ins[0] != 0:
                    raise ValueError("only one input is supported")
                ops.append((_IN, outs[0], ins[1], None))
                const_of.pop(outs[0], None)
                dep[outs[0]], pdep[outs[0]] = 1 << ins[1], 0
                continue
            if op == ca.OP_OUTPUT:
                pos = out_pos(outs[0], outs[1])
                if not 0 <= pos < n_out:
                    raise ValueError("output position out of range")
                ops.append((_OUT, pos, ins[0], None))
                self.out_pdep[pos] = pdep.get(ins[0], 0)
                continue
            o = outs[0]
            if op == ca.OP_CONST:
                v = float(fun.instruction_constant(k))
                ops.append((_CONST, o, v, None))
                const_of[o] = v
                dep[o], pdep[o] = 0, 0
                continue
            if op == ca.OP_ASSIGN:
                ops.append((_ASSIGN, o, ins[0], None))
                dep[o], pdep[o] = dep.get(ins[0], 0), pdep.get(ins[0], 0)
                if ins[0] in const_of:
                    const_of[o] = const_of[ins[0]]
                else:
                    const_of.pop(o, None)
                continue
            a = ins[0]
            b = ins[1] if len(ins) > 1 else -1
            da, db = dep.get(a, 0), dep.get(b, 0)
            pd = pdep.get(a, 0) | pdep.get(b, 0)
            if op == ca.OP_DIV:
                pd |= db
            elif op in (ca.OP_POW, ca.OP_CONSTPOW):
                pd |= da
            elif op in (ca.OP_INV, ca.OP_SQRT, ca.OP_LOG):
                pd |= da
            dep[o], pdep[o] = da | db, pd
            if op in (ca.OP_POW, ca.OP_CONSTPOW):
                e = const_of.get(b)
                if e is None or not math.isfinite(e) or not e.is_integer() or abs(e) > 1024:
                    raise UnsupportedOperationError(
                        f"{_OP_NAMES[op]} with a non-constant or non-integer exponent "
                        f"(instruction {k} of {fun.name()!r}) is not supported"
                    )
                ops.append((_IPOW, o, a, int(e)))
            elif op == ca.OP_MUL and (a in const_of or b in const_of):
                if a in const_of and b in const_of:
                    ops.append((_B, o, (a, b), _mul))
                elif a in const_of:
                    ops.append((_MULC, o, b, const_of[a]))
                else:
                    ops.append((_MULC, o, a, const_of[b]))
            elif op == ca.OP_DIV and b in const_of and a not in const_of:
                ops.append((_DIVC, o, a, const_of[b]))
            elif op in _UNARY:
                ops.append((_U, o, a, _UNARY[op]))
            elif op in _BINARY:
                ops.append((_B, o, (a, b), _BINARY[op]))
            else:
                raise UnsupportedOperationError(
                    f"CasADi operation {_OP_NAMES.get(op, op)} (instruction {k} of "
                    f"{fun.name()!r}) has no vectorized interval enclosure; supported: "
                    + ", ".join(SUPPORTED)
                )
            jumps = jumps or op in _JUMPS
            const_of.pop(o, None)
        self.ops = ops
        self.jumps = jumps

    def run(self, zlo, zhi):
        k = zlo.shape[1]
        w = [None] * self.nw
        ylo = np.zeros((self.n_out, k))
        yhi = np.zeros((self.n_out, k))
        with np.errstate(all="ignore"):
            for kind, o, a, b in self.ops:
                if kind == _B:
                    w[o] = b(w[a[0]], w[a[1]])
                elif kind == _U:
                    w[o] = b(w[a])
                elif kind == _MULC:
                    w[o] = _mulc(w[a], b)
                elif kind == _IN:
                    w[o] = (zlo[a], zhi[a])
                elif kind == _CONST:
                    w[o] = (a, a)
                elif kind == _OUT:
                    ylo[o], yhi[o] = w[a]
                elif kind == _DIVC:
                    w[o] = _divc(w[a], b)
                elif kind == _IPOW:
                    w[o] = _ipow(w[a], b)
                else:  # _ASSIGN
                    w[o] = w[a]
        return ylo, yhi


@dataclass
class _Kernel:
    """Tapes for a selection of outputs."""

    sel: tuple
    val: _Tape  # z -> y[sel]
    full: _Tape  # z -> [y[sel], J (len(sel) x n, row-major)]
    jmask: np.ndarray  # (len(sel), n) bool: structurally nonzero J entries
    pmask: np.ndarray  # (len(sel), n) bool: inputs of domain-restricted operands (values)
    pmask_full: np.ndarray  # (len(sel), n) same for the value + Jacobian row
    smooth: bool


# ---------------------------------------------------------------------------
# VecFunction
# ---------------------------------------------------------------------------


def _float_bounds(v):
    """Doubles (lo, hi) with lo <= v <= hi for an exactly given number.

    float, int: exact when representable; str (a decimal) and Fraction: the
    two neighbouring doubles (equal when the number is a double).
    """
    if isinstance(v, bool):
        raise TypeError("bool is not a number here")
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if not math.isfinite(v):
            raise ValueError(f"non-finite value {v!r}")
        return v, v
    if isinstance(v, (int, np.integer)):
        v = Fraction(int(v))
    elif isinstance(v, str):
        try:
            v = Fraction(v.strip())
        except (ValueError, ZeroDivisionError) as exc:
            raise ValueError(f"not a decimal number: {v!r}") from exc
    elif not isinstance(v, Fraction):
        raise TypeError(f"cannot enter {type(v).__name__} exactly as a number")
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"value {v} out of the double range")
    lo = hi = f
    if Fraction(f) > v:
        lo = math.nextafter(f, -_INF)
    elif Fraction(f) < v:
        hi = math.nextafter(f, _INF)
    return lo, hi


def _nearest(v):
    """Nearest double of an exactly given number (see :func:`_float_bounds`)."""
    if isinstance(v, str):
        return float(Fraction(v.strip()))
    return float(v)


def _labels(name, shape):
    r, c = shape
    if r * c == 1:
        return [name]
    if c == 1:
        return [f"{name}[{i}]" for i in range(r)]
    return [f"{name}[{i},{j}]" for j in range(c) for i in range(r)]


def _flat_values(vals, size):
    """[(value as given, (lo, hi))] for ``size`` values (2-D: column-major)."""
    arr = np.asarray(vals, dtype=object)
    if arr.ndim == 2:
        arr = arr.flatten(order="F")
    arr = arr.reshape(-1)
    if arr.size != size:
        raise ValueError(f"expected {size} values, got {arr.size}")
    return [(v, _float_bounds(v)) for v in arr]


class VecFunction:
    """A CasADi SX function prepared for vectorized interval evaluation.

    Parameters
    ----------
    f : casadi.Function
        Function (MX functions are expanded) with ONE dense column input
        ``x`` (n, 1); its outputs are flattened column-major and
        concatenated into ``y`` (m,).

    Attributes
    ----------
    n, m : int
        Box dimension and number of flat outputs.
    labels : list of str
        (m,) output names, e.g. ``"E[0,1]"``.
    params : list of (float, float)
        Intervals of the fixed parameters (empty unless built with fixed
        values).
    smooth : bool
        False if the value graph contains a jump (comparison, if_else,
        sign): mean-value form and monotonicity rule are then off.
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
            p, pvals, labels = ca.SX(0, 1), [], []
            for i, o in enumerate(outs):
                labels += _labels(f.name_out(i), o.shape)
        self._x, self._p, self._y = x, p, y
        self.n = int(x.numel())
        self.n_params = int(p.numel())
        self.m = int(y.numel())
        self.labels = list(labels)
        self._pexact = [v for v, _ in pvals]  # as given (str, Fraction, float, int)
        self.params = [b for _, b in pvals]
        self._plo = np.array([a for a, _ in self.params], dtype=float).reshape(-1, 1)
        self._phi = np.array([b for _, b in self.params], dtype=float).reshape(-1, 1)
        self._pfloat = [_nearest(v) for v in self._pexact]
        self._z = ca.vertcat(x, p)
        self._ffun = ca.Function("ffloat", [x, p], [y])
        self._kernels = {}
        self._maps = {}
        #: affine arithmetic (ivec_affine) in the centred form: "full" runs the
        #: value+Jacobian tape in it, True only intersects the values with
        #: it, False is plain interval arithmetic
        self.affine = "full"
        f0 = ca.Function("val", [self._z], [self._y])
        self.smooth = not _Tape(f0, lambda i, nz: f0.sparsity_out(0).row()[nz], self.m).jumps

    @classmethod
    def from_expr(cls, expr, x, p=None, p_values=None, labels=None):
        """Build from an SX expression (as ``IntervalFunction.from_expr``).

        Parameters
        ----------
        expr : casadi.SX
            Any shape; flattened column-major to (m,).
        x : casadi.SX
            (n, 1) column of distinct symbols: the box variables.
        p : casadi.SX, optional
            (k, 1) symbols held fixed at ``p_values``.
        p_values : sequence, optional
            (k,) values: float (exact double), int, str (exact decimal) or
            Fraction; non-doubles are entered as the enclosing double interval.
        labels : list of str, optional

        Returns
        -------
        VecFunction
        """
        expr, x = ca.SX(expr), ca.SX(x)
        for sym, what in ((x, "x"), (p, "p")):
            if sym is None:
                continue
            sym = ca.SX(sym)
            if sym.size2() != 1 or not all(sym[i].is_symbolic() for i in range(sym.numel())):
                raise ValueError(f"{what} must be a column of distinct SX symbols")
        p = ca.SX(0, 1) if p is None else ca.SX(p)
        pvals = [] if p.numel() == 0 else _flat_values(p_values, p.numel())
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
            Inputs making up the box vector, in this order.
        fixed : dict, optional
            ``{name: values}`` for every other input (see :meth:`from_expr`).

        Returns
        -------
        VecFunction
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
        for i, nm in enumerate(names):
            if not f.sparsity_in(i).is_dense():
                raise ValueError(f"input {nm} is not dense")
        syms = {nm: ca.SX.sym(nm, f.sparsity_in(i).shape) for i, nm in enumerate(names)}
        outs = f.call([syms[nm] for nm in names])
        y = ca.vertcat(*[ca.vec(ca.densify(o)) for o in outs])
        x = ca.vertcat(*[ca.vec(syms[nm]) for nm in vary])
        p = ca.vertcat(*[ca.vec(syms[nm]) for nm in fixed]) if fixed else ca.SX(0, 1)
        pvals = []
        for nm in fixed:
            pvals += _flat_values(fixed[nm], syms[nm].numel())
        labels = []
        for i, o in enumerate(outs):
            labels += _labels(f.name_out(i), o.shape)
        return cls(None, _internal=(x, p, y, pvals, labels))

    # -- compilation -------------------------------------------------------

    def index(self, label):
        """Flat output index of ``label``."""
        return self.labels.index(label)

    def kernel(self, sel):
        """Compiled value and value+Jacobian tapes for outputs ``sel`` (cached)."""
        sel = tuple(int(s) for s in sel)
        if sel in self._kernels:
            return self._kernels[sel]
        for s in sel:
            if not 0 <= s < self.m:
                raise IndexError(f"output index {s} out of range (m = {self.m})")
        ys = ca.vertcat(*[self._y[s] for s in sel])
        ms, n = len(sel), self.n
        # CasADi does not merge repeated subexpressions (e.g. the same
        # sin(q_1) built twice); cse() does, without changing any value
        val_f = ca.Function("val", [self._z], [ca.cse(ys)])
        rows_v = val_f.sparsity_out(0).row()
        val = _Tape(val_f, lambda i, nz: rows_v[nz], ms)
        J = ca.jacobian(ys, self._x)
        full_f = ca.Function("full", [self._z], ca.cse([ys, J]))
        rows_y = full_f.sparsity_out(0).row()
        spJ = full_f.sparsity_out(1)
        rJ, cJ = spJ.row(), spJ.get_col()

        def pos(i, nz):
            return rows_y[nz] if i == 0 else ms + rJ[nz] * n + cJ[nz]

        full = _Tape(full_f, pos, ms + ms * n)
        jmask = np.zeros((ms, n), dtype=bool)
        for r, c in zip(rJ, cJ):
            jmask[r, c] = True

        def bits(mask_int):
            return np.array([(mask_int >> i) & 1 for i in range(n)], dtype=bool)

        pmask = np.array([bits(val.out_pdep[r]) for r in range(ms)]).reshape(ms, n)
        pmask_full = np.array(
            [
                bits(full.out_pdep[r] | _or_all(full.out_pdep[ms + r * n : ms + (r + 1) * n]))
                for r in range(ms)
            ]
        ).reshape(ms, n)
        # no domain-restricted operation: split along the structural dependencies
        pmask = np.where(pmask.any(axis=1, keepdims=True), pmask, jmask)
        pmask_full = np.where(pmask_full.any(axis=1, keepdims=True), pmask_full, jmask)
        kern = _Kernel(sel, val, full, jmask, pmask, pmask_full, not val.jumps)
        self._kernels[sel] = kern
        return kern

    # -- evaluation --------------------------------------------------------

    def _z_arrays(self, xlo, xhi):
        """(n + n_params, k) input arrays from (n, k) box arrays."""
        k = xlo.shape[1]
        if self.n_params == 0:
            return xlo, xhi
        return (
            np.vstack([xlo, np.broadcast_to(self._plo, (self.n_params, k))]),
            np.vstack([xhi, np.broadcast_to(self._phi, (self.n_params, k))]),
        )

    def eval_points(self, X, output=None):
        """Interval enclosures of outputs at the exact double points ``X``.

        Parameters
        ----------
        X : array_like
            (k, n) points (or (n,)).
        output : int, str or sequence, optional

        Returns
        -------
        lo, hi : numpy.ndarray
            (k, len(sel)) with ``lo <= y(x) <= hi`` (NaN/inf where undefined).
        """
        sel = _sel(self, output)
        X = np.atleast_2d(np.asarray(X, dtype=float))
        check_fpu()
        zlo, zhi = self._z_arrays(X.T.copy(), X.T.copy())
        lo, hi = self.kernel(sel).val.run(zlo, zhi)
        return lo.T, hi.T

    def enclose(self, lo, hi, output=None, method="centred"):
        """Certified bounds of outputs over one box or a batch of boxes.

        Parameters
        ----------
        lo, hi : array_like
            (n,) or (k, n) box corners, ``lo <= hi``.
        output : int, str or sequence, optional
        method : {"centred", "natural"}
            Natural enclosure, or natural intersected with the mean-value form.

        Returns
        -------
        L, U : numpy.ndarray
            (len(sel),) or (k, len(sel)); ``-inf``/``inf`` where no finite
            enclosure exists.
        """
        sel = _sel(self, output)
        single = np.ndim(lo) == 1
        lo = np.atleast_2d(np.asarray(lo, dtype=float))
        hi = np.atleast_2d(np.asarray(hi, dtype=float))
        if lo.shape != hi.shape or lo.shape[1] != self.n or np.any(lo > hi):
            raise ValueError(f"need lo <= hi of shape (k, {self.n})")
        kern = self.kernel(sel)
        ms = len(sel)
        comp_k = np.repeat(np.arange(ms), lo.shape[0])
        cl, ch = np.tile(lo, (ms, 1)), np.tile(hi, (ms, 1))
        ev = _evaluate(self, kern, cl, ch, comp_k, np.ones(comp_k.size), method == "centred")
        L = ev.blo.reshape(ms, -1).T
        U = ev.bhi.reshape(ms, -1).T
        return (L[0], U[0]) if single else (L, U)

    def eval_float(self, x):
        """CasADi's float value of ``y`` at the (n,) point ``x`` (parameters at
        their nearest doubles)."""
        x = np.asarray(x, dtype=float).reshape(self.n)
        return np.asarray(self._ffun(x, self._pfloat), dtype=float).reshape(self.m)

    def eval_float_many(self, X):
        """CasADi float values at (k, n) points: (k, m) array (``Function.map``)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        k = X.shape[0]
        fm = self._maps.get(k)
        if fm is None:
            if len(self._maps) > 8:
                self._maps.clear()
            fm = self._maps[k] = self._ffun.map(k)
        P = np.tile(np.asarray(self._pfloat, float).reshape(-1, 1), (1, k))
        return np.asarray(fm(X.T, P), dtype=float).reshape(self.m, k).T


def _or_all(xs):
    acc = 0
    for x in xs:
        acc |= x
    return acc


def _sel(fun, output):
    if output is None:
        return tuple(range(fun.m))
    if isinstance(output, (int, np.integer)):
        return (int(output),)
    if isinstance(output, str):
        return (fun.index(output),)
    return tuple(fun.index(o) if isinstance(o, str) else int(o) for o in output)


# ---------------------------------------------------------------------------
# Batch of cells
# ---------------------------------------------------------------------------


@dataclass
class _Eval:
    """Bounds of a batch of items (cell, output row, sign)."""

    blo: np.ndarray  # (k,) lower bound of y_row on the cell
    bhi: np.ndarray  # (k,) upper bound
    ub: np.ndarray  # (k,) upper bound of s * y_row (inf if unresolved)
    c: np.ndarray  # (k, n) centres
    clo: np.ndarray  # (k, ms) lower enclosure of every selected output at c
    chi: np.ndarray  # (k, ms)
    score: np.ndarray  # (k, n) bisection score
    inc: np.ndarray  # (k, n) bool: s * y_row certainly increasing in x_i
    dec: np.ndarray  # (k, n) bool: certainly decreasing
    flat: np.ndarray  # (k, n) bool: J_row,i == [0, 0]


def _evaluate(fun, kern, lo, hi, comp_k, comp_s, centred=True):
    """Enclose output ``comp_k[j]`` (times sign ``comp_s[j]``) on cell j.

    Parameters
    ----------
    lo, hi : (k, n) arrays
    comp_k : (k,) int array of rows into ``kern.sel``
    comp_s : (k,) array of +1 / -1
    """
    check_fpu()
    k, n = lo.shape
    ms = len(kern.sel)
    ar = np.arange(k)
    c = np.minimum(np.maximum(0.5 * (lo + hi), lo), hi)
    zlo, zhi = fun._z_arrays(c.T.copy(), c.T.copy())
    yclo, ychi = kern.val.run(zlo, zhi)  # (ms, k) enclosures at the centres
    fclo, fchi = yclo[comp_k, ar], ychi[comp_k, ar]
    centred = centred and kern.smooth
    zlo, zhi = fun._z_arrays(lo.T.copy(), hi.T.copy())
    aff = getattr(fun, "affine", False)
    if centred and aff == "full":
        # every node (values and Jacobian entries) in affine arithmetic
        # intersected with the interval rule (ivec_affine)
        from dracon.verify.ivec_affine import run_affine

        Flo, Fhi = run_affine(kern.full, zlo, zhi, n)
    elif centred:
        Flo, Fhi = kern.full.run(zlo, zhi)
    else:
        Flo, Fhi = kern.val.run(zlo, zhi)
    nlo, nhi = Flo[comp_k, ar], Fhi[comp_k, ar]
    width = hi - lo
    active = width > 0
    mask = kern.jmask[comp_k] & active  # (k, n)
    blo, bhi = nlo.copy(), nhi.copy()
    inc = np.zeros((k, n), dtype=bool)
    dec = np.zeros((k, n), dtype=bool)
    flat = np.zeros((k, n), dtype=bool)
    ok = np.isfinite(nlo) & np.isfinite(nhi)
    # without derivative information: widest first among the dimensions that
    # can make the enclosure finite / the derivative bounded
    pm = np.where(ok[:, None], kern.pmask_full[comp_k], kern.pmask[comp_k]) & active
    pm = np.where(pm.any(axis=1, keepdims=True), pm, mask)
    score = np.where(pm, width, 0.0)
    if centred:
        rows = ms + comp_k[:, None] * n + np.arange(n)[None, :]  # (k, n)
        Jlo = Flo[rows, ar[:, None]]
        Jhi = Fhi[rows, ar[:, None]]
        with np.errstate(all="ignore"):
            jok = np.all(np.isfinite(Jlo) & np.isfinite(Jhi), axis=1)
            dlo = np.where(active, _dn(lo - c), 0.0)
            dhi = np.where(active, _up(hi - c), 0.0)
            plo, phi = _mul((Jlo, Jhi), (dlo, dhi))
            plo = np.where(active, plo, 0.0)
            phi = np.where(active, phi, 0.0)
            slo, shi = fclo, fchi
            for i in range(n):
                if np.any(active[:, i]):
                    slo, shi = _add((slo, shi), (plo[:, i], phi[:, i]))
        mv = jok & np.isfinite(slo) & np.isfinite(shi)
        blo = np.where(mv, np.maximum(blo, slo), blo)
        bhi = np.where(mv, np.minimum(bhi, shi), bhi)
        if aff is True:
            # affine-arithmetic enclosure (ivec_affine), intersected where finite
            from dracon.verify.ivec_affine import run_affine

            Alo, Ahi = run_affine(kern.val, zlo, zhi, n)
            alo, ahi = Alo[comp_k, ar], Ahi[comp_k, ar]
            af = np.isfinite(alo) & np.isfinite(ahi)
            blo = np.where(af, np.maximum(blo, alo), blo)
            bhi = np.where(af, np.minimum(bhi, ahi), bhi)
        s = comp_s[:, None]
        sJlo = np.where(s > 0, Jlo, -Jhi)
        sJhi = np.where(s > 0, Jhi, -Jlo)
        good = (jok & np.isfinite(nlo) & np.isfinite(nhi))[:, None] & active
        inc = good & (sJlo > 0)
        dec = good & (sJhi < 0)
        flat = good & (Jlo == 0) & (Jhi == 0)
        mag = np.maximum(np.abs(Jlo), np.abs(Jhi))
        score = np.where((jok & ok)[:, None], np.where(active, mag * width, 0.0), score)
    blo = np.where(ok, blo, -_INF)
    bhi = np.where(ok, bhi, _INF)
    ub = np.where(comp_s > 0, bhi, -blo)
    return _Eval(blo, bhi, ub, c, yclo.T, ychi.T, score, inc, dec, flat)


# ---------------------------------------------------------------------------
# Branch and bound
# ---------------------------------------------------------------------------


def _box(fun, lo, hi):
    lo = np.asarray(lo, dtype=float).reshape(-1)
    hi = np.asarray(hi, dtype=float).reshape(-1)
    if lo.shape != (fun.n,) or hi.shape != (fun.n,):
        raise ValueError(f"lo and hi must have shape ({fun.n},)")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("box corners must be finite")
    if np.any(lo > hi):
        raise ValueError("need lo <= hi")
    return lo, hi


class _Pool:
    """Open items: cell corners, output row, sign, bound, split data."""

    def __init__(self, n):
        self.lo = np.zeros((0, n))
        self.hi = np.zeros((0, n))
        self.comp = np.zeros(0, dtype=int)
        self.ub = np.zeros(0)
        self.score = np.zeros((0, n))
        self.dirty = np.zeros(0, dtype=bool)

    def __len__(self):
        return self.ub.size

    def add(self, lo, hi, comp, ub, score, dirty):
        self.lo = np.concatenate([self.lo, lo])
        self.hi = np.concatenate([self.hi, hi])
        self.comp = np.concatenate([self.comp, comp])
        self.ub = np.concatenate([self.ub, ub])
        self.score = np.concatenate([self.score, score])
        self.dirty = np.concatenate([self.dirty, dirty])

    def keep(self, mask):
        self.lo, self.hi, self.comp = self.lo[mask], self.hi[mask], self.comp[mask]
        self.ub, self.score, self.dirty = self.ub[mask], self.score[mask], self.dirty[mask]

    def take(self, idx):
        out = (self.lo[idx], self.hi[idx], self.comp[idx], self.ub[idx],
               self.score[idx], self.dirty[idx])
        mask = np.ones(len(self), dtype=bool)
        mask[idx] = False
        self.keep(mask)
        return out


def _run(fun, lo, hi, sel, absolute, mode, gap, tiny, budget_s, hints, batch, progress, thr,
         centred, seed=0):
    t0 = time.perf_counter()
    kern = fun.kernel(sel)
    # structured problems (ivec_quad) bring their own sound batch evaluator
    evaluate = getattr(fun, "_batch_evaluate", None)
    if evaluate is None:
        def evaluate(kern_, L, H, ck, cs, cen):
            return _evaluate(fun, kern_, L, H, ck, cs, cen)
    lo, hi = _box(fun, lo, hi)
    n, ms = fun.n, len(sel)
    comps_k = np.array([k for k in range(ms) for _ in ((1, -1) if absolute else (1,))])
    comps_s = np.array([s for _ in range(ms) for s in ((1.0, -1.0) if absolute else (1.0,))])
    use_mono = centred and kern.smooth
    best = {"v": -_INF, "x": None}
    state = {"fail": None, "float_only": 0}

    def objective_lower(clo, chi):
        """(k,) certain lower bound of the objective at points, from (k, ms)."""
        with np.errstate(invalid="ignore"):
            v = np.maximum(clo, -chi) if absolute else clo.copy()
        v = np.where(np.isfinite(clo) & np.isfinite(chi), v, -_INF)
        return np.max(v, axis=1)

    def offer(points, vals):
        j = int(np.argmax(vals))
        if vals[j] > best["v"]:
            best["v"], best["x"] = float(vals[j]), points[j].copy()
        if mode == "le" and state["fail"] is None:
            above = np.nonzero(vals > thr[1])[0]
            if above.size:
                # certain in interval arithmetic; confirm in CasADi floats
                for j in above[np.argsort(-vals[above])][:8]:
                    vf = _objective_float(fun, sel, absolute, points[j])
                    if vf > thr[2]:
                        state["fail"] = (points[j].copy(), vf, float(vals[j]))
                        break
                else:
                    state["float_only"] += 1

    # seed the attained value: centre, corners (few dims), random points, hints
    rng = np.random.default_rng(seed)
    act = np.nonzero(hi > lo)[0]
    pts = [0.5 * (lo + hi)]
    if act.size <= 10:
        for bits in range(2 ** act.size):
            p = lo.copy()
            for t, i in enumerate(act):
                if bits >> t & 1:
                    p[i] = hi[i]
            pts.append(p)
    pts.append(lo + (hi - lo) * rng.random((256, n)))
    if hints is not None:
        H = np.atleast_2d(np.asarray(hints, dtype=float))
        if H.shape[1] != n:
            raise ValueError(f"lower_hint points must have {n} coordinates")
        H = H[np.all(np.isfinite(H), axis=1)]
        pts.append(np.minimum(np.maximum(H, lo), hi))
    P = np.vstack([np.atleast_2d(p) for p in pts])
    plo, phi = fun.eval_points(P, output=sel)
    offer(P, objective_lower(plo, phi))

    pool = _Pool(n)
    nc = comps_k.size
    ev = evaluate(kern, np.tile(lo, (nc, 1)), np.tile(hi, (nc, 1)), comps_k, comps_s, centred)
    cells = nc
    offer(ev.c, objective_lower(ev.clo, ev.chi))

    def absorb(clo, chi, comp, ev, parent_ub):
        ub = np.minimum(ev.ub, parent_ub)
        clo, chi = clo.copy(), chi.copy()
        dirty = np.zeros(ub.size, dtype=bool)
        if use_mono:
            up_face = ev.inc
            lo_face = ev.dec | ev.flat
            dirty = np.any(up_face | lo_face, axis=1)
            clo = np.where(up_face, chi, clo)
            chi = np.where(lo_face, clo, chi)
        score = np.where(chi > clo, ev.score, 0.0)
        cut = thr[0] if mode == "le" else best["v"]
        keep = ub > cut
        if mode == "le":
            dropped = float(np.max(ub[~keep], initial=-_INF))
            state["pruned"] = max(state.get("pruned", -_INF), dropped)
        pool.add(clo[keep], chi[keep], comp[keep], ub[keep], score[keep], dirty[keep])

    absorb(np.tile(lo, (nc, 1)), np.tile(hi, (nc, 1)), np.arange(nc), ev,
           np.full(nc, _INF))
    stuck_ub, stuck_n = -_INF, 0
    status, reason = "budget", ""
    last = t0

    def upper_now():
        top = float(np.max(pool.ub)) if len(pool) else -_INF
        return max(top, stuck_ub, best["v"], state.get("pruned", -_INF))

    while True:
        if mode == "max":
            u = upper_now()
            if math.isfinite(u) and best["x"] is not None:
                if u - best["v"] <= gap * max(abs(best["v"]), tiny):
                    status = "converged"
                    break
        elif state["fail"] is not None:
            reason = "witness certain in interval arithmetic and confirmed in floats"
            break
        if not len(pool):
            break
        now = time.perf_counter()
        if now - t0 > budget_s:
            reason = "time budget"
            break
        if progress is not None and now - last > 0.25:
            last = now
            progress(dict(lower=best["v"], upper=upper_now(), cells=cells, elapsed=now - t0,
                          open=len(pool)))
        # drop items that cannot exceed the attained value / the threshold
        if mode == "max":
            pool.keep(pool.ub > best["v"])
        if not len(pool):
            break
        b = min(batch, len(pool))
        idx = np.argpartition(-pool.ub, b - 1)[:b] if b < len(pool) else np.arange(len(pool))
        plo_, phi_, pcomp, pub, pscore, pdirty = pool.take(idx)
        d = np.argmax(pscore, axis=1)
        ar = np.arange(b)
        a_d, b_d = plo_[ar, d], phi_[ar, d]
        mid = 0.5 * (a_d + b_d)
        split = (pscore[ar, d] > 0) & (a_d < mid) & (mid < b_d)
        again = ~split & pdirty  # collapsed to a face: evaluate it as it is
        stuck = ~split & ~pdirty
        if np.any(stuck):
            stuck_ub = max(stuck_ub, float(np.max(pub[stuck])))
            stuck_n += int(np.sum(stuck))
        s_idx = np.nonzero(split)[0]
        g_idx = np.nonzero(again)[0]
        L1, H1 = plo_[s_idx].copy(), phi_[s_idx].copy()
        L2, H2 = plo_[s_idx].copy(), phi_[s_idx].copy()
        H1[np.arange(s_idx.size), d[s_idx]] = mid[s_idx]
        L2[np.arange(s_idx.size), d[s_idx]] = mid[s_idx]
        CL = np.vstack([L1, L2, plo_[g_idx]])
        CH = np.vstack([H1, H2, phi_[g_idx]])
        ccomp = np.concatenate([pcomp[s_idx], pcomp[s_idx], pcomp[g_idx]])
        cpar = np.concatenate([pub[s_idx], pub[s_idx], pub[g_idx]])
        if ccomp.size == 0:
            continue
        ev = evaluate(kern, CL, CH, comps_k[ccomp], comps_s[ccomp], centred)
        cells += ccomp.size
        offer(ev.c, objective_lower(ev.clo, ev.chi))
        absorb(CL, CH, ccomp, ev, cpar)

    return dict(
        kern=kern, best=best, upper=upper_now(), cells=cells, open=len(pool) + stuck_n,
        stuck=stuck_n, elapsed=time.perf_counter() - t0, status=status, reason=reason,
        fail=state["fail"], empty=not len(pool), float_only=state["float_only"],
        pruned=state.get("pruned", -_INF),
    )


def _objective_float(fun, sel, absolute, x):
    y = fun.eval_float(x)[list(sel)]
    if absolute:
        y = np.abs(y)
    return float(np.max(y)) if np.all(np.isfinite(y)) else math.nan


def _recheck(fun, sel, absolute, x, lower, upper):
    """CasADi float value at the witness; raise if it contradicts the bounds."""
    if x is None:
        return math.nan
    vf = _objective_float(fun, sel, absolute, x)
    scale = max(1.0, abs(lower) if math.isfinite(lower) else 1.0)
    if math.isfinite(vf) and math.isfinite(upper) and vf > upper + 1e-9 * scale:
        raise RuntimeError(
            f"inconsistent certificate: float value {vf!r} at {x} exceeds the certified "
            f"upper bound {upper!r}"
        )
    if math.isfinite(vf) and abs(vf - lower) > 1e-6 * scale:
        raise RuntimeError(f"inconsistent evaluators: float {vf!r} vs interval {lower!r} at {x}")
    return vf


_METHOD = "vec-centred"


def certified_max(fun, lo, hi, *, output=None, absolute=False, gap=1e-2, tiny=1e-12,
                  budget_s=5.0, lower_hint=None, batch=4096, progress=None, method="centred"):
    """Certified maximum of an output (or the max of several) over a box.

    Parameters
    ----------
    fun : VecFunction
    lo, hi : array_like
        (n,) box corners (doubles); a zero-width dimension is a fixed value.
    output : int, str, sequence or None
        Output(s); a sequence means the objective is their max; None needs a
        scalar function.
    absolute : bool
        Maximize ``|y_k|``.
    gap : float
        Stop when ``upper - lower <= gap * max(|lower|, tiny)``.
    tiny : float
        Floor of the gap scale.
    budget_s : float
        Wall-clock budget (seconds).
    lower_hint : array_like, optional
        (k, n) or (n,) points (projected into the box) seeding the attained
        value.
    batch : int
        Cells bisected per round (each gives two children, evaluated at once).
    progress : callable, optional
        Called about every 0.25 s with a dict (lower, upper, cells, elapsed,
        open).
    method : {"centred", "natural"}
        Mean-value form (with the monotonicity rule) or natural enclosure.

    Returns
    -------
    MaxResult
        ``method`` is ``"vec-centred"`` or ``"vec-natural"``.
    """
    sel = _sel(fun, output)
    if output is None and fun.m != 1:
        raise ValueError(f"the function has {fun.m} outputs: choose output=")
    if method not in ("centred", "natural"):
        raise ValueError("method must be 'centred' or 'natural'")
    r = _run(fun, lo, hi, sel, absolute, "max", gap, tiny, budget_s, lower_hint, batch,
             progress, None, method == "centred")
    lower, x = r["best"]["v"], r["best"]["x"]
    upper = r["upper"]
    notes = []
    if r["stuck"]:
        notes.append(f"{r['stuck']} cell(s) could not be split further")
    if not math.isfinite(upper):
        notes.append("no finite enclosure on some cell (singularity, domain error or overflow?)")
    if method == "centred" and not r["kern"].smooth:
        notes.append("graph has jumps: mean-value form off, natural enclosure only")
    vf = _recheck(fun, sel, absolute, x, lower, upper)
    g = upper - lower if x is not None else _INF
    return MaxResult(
        lower=lower, upper=upper, x=None if x is None else np.array(x), value_float=vf,
        gap=g, rel_gap=g / max(abs(lower), tiny) if x is not None else _INF,
        cells=r["cells"], open_cells=r["open"], elapsed=r["elapsed"], status=r["status"],
        output=sel, absolute=absolute, method="vec-" + method, notes=notes,
    )


def certified_max_abs(fun, lo, hi, **kw):
    """:func:`certified_max` with ``absolute=True`` (maximum of ``|y|``)."""
    return certified_max(fun, lo, hi, absolute=True, **kw)


def _arb_confirm(fun, sel, absolute, x, threshold):
    """True/False if interval.py's arb evaluator confirms objective(x) > threshold,
    None if it cannot be run (e.g. unsupported operation)."""
    try:
        from dracon.verify.interval import IntervalFunction, to_arb
    except ImportError:  # pragma: no cover
        return None
    try:
        F = IntervalFunction.from_expr(
            fun._y, fun._x, fun._p if fun.n_params else None,
            fun._pexact if fun.n_params else None,
        )
        vals = F.eval_arb(x, output=list(sel))
        T = to_arb(threshold)
    except (UnsupportedOperationError, ValueError, TypeError):
        return None
    for v in vals:
        v = abs(v) if absolute else v
        if v.is_finite() and v > T:
            return True
    return False


def certify_le(fun, lo, hi, threshold, *, output=None, absolute=False, budget_s=5.0,
               lower_hint=None, batch=4096, progress=None, method="centred"):
    """Decide whether the objective is <= ``threshold`` on the whole box.

    Parameters
    ----------
    fun : VecFunction
    lo, hi : array_like
        (n,) box corners.
    threshold : float, int, str or Fraction
        Entered exactly (a str as the decimal it spells, bracketed by doubles).
    output, absolute, budget_s, lower_hint, batch, progress, method
        As in :func:`certified_max`.

    Returns
    -------
    LeResult
        ``"pass"`` only if every cell of a cover of the box has a certified
        upper bound <= threshold; ``"fail"`` only with a point of the box
        whose value is certainly > threshold (interval lower endpoint) and
        > threshold in CasADi floats (and, where interval.py can evaluate
        the graph, in arb); otherwise ``"undecided"``.
    """
    sel = _sel(fun, output)
    if output is None and fun.m != 1:
        raise ValueError(f"the function has {fun.m} outputs: choose output=")
    tlo, thi = _float_bounds(threshold)
    thr = (tlo, thi, 0.5 * (tlo + thi))
    r = _run(fun, lo, hi, sel, absolute, "le", 0.0, 0.0, budget_s, lower_hint, batch,
             progress, thr, method == "centred")
    meth = "vec-" + method
    lower, x = r["best"]["v"], r["best"]["x"]
    if r["fail"] is not None:
        xw, vf, lw = r["fail"]
        reason = r["reason"]
        conf = _arb_confirm(fun, sel, absolute, xw, threshold)
        if conf is False:
            return LeResult("undecided", thr[2], r["upper"], lw, np.array(xw), vf, r["cells"],
                            r["elapsed"], sel, absolute, meth,
                            "witness not confirmed by the arb evaluator")
        if conf:
            reason += "; confirmed by the arb evaluator"
        return LeResult("fail", thr[2], r["upper"], lw, np.array(xw), vf, r["cells"],
                        r["elapsed"], sel, absolute, meth, reason)
    vf = _recheck(fun, sel, absolute, x, lower, r["upper"]) if x is not None else math.nan
    if r["empty"] and r["stuck"] == 0 and r["upper"] <= tlo:
        verdict, reason = "pass", "every cell of the cover is certified <= threshold"
    else:
        verdict = "undecided"
        reason = r["reason"] or (
            "cells that cannot be split still exceed the threshold" if r["stuck"] else "undecided"
        )
        if r["float_only"]:
            reason += "; values certainly above the threshold were not confirmed in floats"
    return LeResult(verdict, thr[2], r["upper"], lower, None if x is None else np.array(x), vf,
                    r["cells"], r["elapsed"], sel, absolute, meth, reason)
