"""Affine-arithmetic evaluation of float tapes (first-order, dependency-aware).

Interval evaluation of a graph such as CasADi's symbolic ``M(q)`` (built as
the Hessian of the kinetic energy, full of ``sin^2 + cos^2``-type
cancellations) loses every correlation between intermediates; the centred
form of :mod:`dracon.verify.certify.float_engine` only helps at the outputs. Here every node
carries an affine form

    x = c + sum_i v_i eps_i + e eps',   eps_i, eps' in [-1, 1],

with ``eps_i`` the normalised box variable ``(x_i - m_i) / r_i`` shared by all
nodes (so linear correlations cancel exactly) and ``e >= 0`` collecting
nonlinear and rounding errors, together with an interval (the intersection of
the affine range and the natural interval rule applied to the operands'
intervals). The output interval is intersected with the float engine's other enclosures.

Soundness argument
------------------
*Invariant.* For every point ``x`` of the cell, the exact real value ``y`` of
a node satisfies ``y = c + sum_i v_i eps_i(x) + t`` with ``|t| <= e`` (``c``,
``v``, ``e`` doubles) and ``lo <= y <= hi``. Inputs: ``c = m_i``, ``v_i = r_i``
with ``r_i >= max(hi_i - m_i, m_i - lo_i)`` (rounded up), so ``eps_i(x) =
(x_i - m_i) / r_i`` is in ``[-1, 1]``; constants are exact.

*Rounding.* Every double computed for ``c`` or ``v`` is a sum of at most two
rounded products (or one rounded quotient), so its error is at most ``3 *
2^-53`` times the sum of the magnitudes of the terms, plus ``2^-1074`` per
operation for subnormals; each operation adds ``2^-50`` times that sum of
magnitudes plus ``2^-1000`` to ``e`` (a factor 2 of slack that also covers the
rounding of the bound's own computation). Every sum or product of the
nonnegative error terms is multiplied by ``1 + 2^-40`` and increased by
``2^-1000`` (a float sum of ``N < 8000`` nonnegative terms has relative error
below ``N 2^-53 < 2^-40``). The range ``[c - R, c + R]``, ``R`` an upper bound
of ``sum |v_i| + e``, is rounded outward with the float engine's ``round_down`` / ``round_up``.

*Operations.* ``x +- y``, ``-x``, ``2x``, ``k x``, ``x / k`` (k a constant
double): coefficient-wise, exact up to the rounding above. ``x y``: with
``R_x = sum |v^x_i| + e_x``, ``x y = c_x c_y + sum (c_x v^y_i + c_y v^x_i)
eps_i + t`` with ``|t| <= |c_x| e_y + |c_y| e_x + R_x R_y``. ``x^2``: the
quadratic part lies in ``[0, R_x^2]``, so the centre is shifted by ``h =
R_x^2 / 2`` and ``h`` is added to ``e``. A smooth unary ``f`` (sin, cos,
exp, log, sqrt, atan, tanh, 1/x) on the node interval ``[a, b]``: with ``m``
in ``[a, b]``, ``[F]`` the float engine's enclosure of ``f(m)``, ``[P]`` the float engine's
enclosure of ``f'`` over ``[a, b]`` (finite only where ``f`` is C^1 there,
e.g. ``0`` outside the interval for 1/x, ``a > 0`` for sqrt and log), ``f_m``
and ``s`` the midpoints of ``[F]`` and ``[P]``: for ``x`` in ``[a, b]`` the
mean-value theorem gives ``f(x) = f(m) + f'(xi) (x - m)`` with ``f'(xi)`` in
``[P]``, so ``f(x) = f_m + s (c - m) + s sum v_i eps_i + t`` with ``|t| <=
rad[F] + |s| e + max|[P] - s| max(b - m, m - a)``. ``x / y = x (1/y)``.
Every other operation (and any case above with a non-finite ingredient) is
evaluated by the float engine's interval rule on the operand intervals and re-entered as
``c = midpoint``, ``v = 0``, ``e = radius``: sound by the float engine's argument.

*Poison.* The natural interval of a node is the float engine's rule applied to the
operands' intervals; NaN propagates through the intersection (``np.maximum``
/ ``np.minimum``), so a domain error or overflow still gives a non-finite
output, as the float engine requires.
"""

from __future__ import annotations

import numpy as np

from dracon.verify.certify import float_levels, float_ops

__all__ = ["run_affine", "run_affine_reference"]

_E, _TINY, _S = float_ops.AFFINE_E, float_ops.AFFINE_TINY, float_ops.AFFINE_S


def _absum(v):
    """Upper bound of sum_i |v_i| (v: (n, k) array or the scalar 0)."""
    if np.ndim(v) == 2:
        return np.sum(np.abs(v), axis=0) * _S + _TINY
    return np.abs(v)


def _uadd(*xs):
    """Upper bound of a sum of nonnegative terms."""
    s = xs[0]
    for x in xs[1:]:
        s = s + x
    return s * _S + _TINY


def _umul(a, b):
    """Upper bound of a product of nonnegative terms."""
    return a * b * _S + _TINY


class _Node:
    __slots__ = ("c", "v", "e", "lo", "hi")

    def __init__(self, c, v, e, nat):
        self.c, self.v, self.e = c, v, e
        with np.errstate(all="ignore"):
            R = _uadd(_absum(v), e)
            lo = float_ops.round_down(c - R)
            hi = float_ops.round_up(c + R)
        # np.maximum / np.minimum propagate NaN from either side (poison)
        self.lo = np.maximum(lo, nat[0])
        self.hi = np.minimum(hi, nat[1])

    @property
    def iv(self):
        return (self.lo, self.hi)


def _from_interval(nat):
    lo, hi = nat
    with np.errstate(all="ignore"):
        c = 0.5 * lo + 0.5 * hi
        e = float_ops.round_up(np.maximum(hi - c, c - lo))
    return _Node(c, 0.0, e, nat)


def _const(a):
    return _Node(a, 0.0, 0.0, (a, a))


def _rnd(*mags):
    """Rounding allowance for coefficients whose terms have these magnitudes."""
    return _uadd(*[(_absum(m) if np.ndim(m) == 2 else np.abs(m)) * _E for m in mags]) + _TINY


def _add(x, y):
    c = x.c + y.c
    v = x.v + y.v
    e = _uadd(x.e, y.e, _rnd(x.c, y.c, x.v, y.v))
    return _Node(c, v, e, float_ops.add(x.iv, y.iv))


def _sub(x, y):
    c = x.c - y.c
    v = x.v - y.v
    e = _uadd(x.e, y.e, _rnd(x.c, y.c, x.v, y.v))
    return _Node(c, v, e, float_ops.sub(x.iv, y.iv))


def _neg(x):
    return _Node(-x.c, -x.v, x.e, float_ops.neg(x.iv))


def _twice(x):
    return _Node(2.0 * x.c, 2.0 * x.v, 2.0 * x.e, float_ops.twice(x.iv))


def _mulc(x, k):
    c = x.c * k
    v = x.v * k
    e = _uadd(_umul(x.e, abs(k)), _rnd(c, v))
    return _Node(c, v, e, float_ops.mulc(x.iv, k))


def _divc(x, k):
    nat = float_ops.divc(x.iv, k)
    if not (k != 0 and np.isfinite(k)):
        return _from_interval(nat)
    c = x.c / k
    v = x.v / k
    e = _uadd(x.e / abs(k) * _S + _TINY, _rnd(c, v))
    return _Node(c, v, e, nat)


def _mul(x, y):
    c = x.c * y.c
    a = x.c * y.v
    b = y.c * x.v
    v = a + b
    rx = _uadd(_absum(x.v), x.e)
    ry = _uadd(_absum(y.v), y.e)
    e = _uadd(_umul(np.abs(x.c), y.e), _umul(np.abs(y.c), x.e), _umul(rx, ry), _rnd(c, a, b))
    return _Node(c, v, e, float_ops.mul(x.iv, y.iv))


def _sq(x):
    c0 = x.c * x.c
    v = (2.0 * x.c) * x.v
    rx = _uadd(_absum(x.v), x.e)
    h = 0.5 * _umul(rx, rx)
    c = c0 + h
    e = _uadd(_umul(2.0 * np.abs(x.c), x.e), h, _rnd(c0, h, v))
    return _Node(c, v, e, float_ops.sq(x.iv))


def _linearize(fn, dfn):
    """Affine rule for a smooth unary function with interval derivative dfn."""

    def op(x):
        nat = fn(x.iv)
        a, b = x.lo, x.hi
        with np.errstate(all="ignore"):
            m = np.minimum(np.maximum(x.c, a), b)
            F0, F1 = fn((m, m))
            fm = 0.5 * F0 + 0.5 * F1
            er0 = float_ops.round_up(np.maximum(F1 - fm, fm - F0))
            P0, P1 = dfn((a, b))
            s = 0.5 * P0 + 0.5 * P1
            dev = float_ops.round_up(np.maximum(P1 - s, s - P0))
            dist = float_ops.round_up(np.maximum(b - m, m - a))
            sd = s * (x.c - m)
            c = fm + sd
            v = s * x.v
            e = _uadd(_umul(np.abs(s), x.e), er0, _umul(dev, dist), _rnd(fm, sd, c, v),
                      _umul(np.abs(s), np.abs(x.c - m)) * _E)
            good = np.isfinite(c) & np.isfinite(e) & np.isfinite(dev) & np.isfinite(dist)
        if np.all(good):
            return _Node(c, v, e, nat)
        fb = _from_interval(nat)
        c = np.where(good, c, fb.c)
        e = np.where(good, e, fb.e)
        v = np.where(good, v, 0.0) if np.ndim(v) == 2 else 0.0
        return _Node(c, v, e, nat)

    return op


_inv = _linearize(float_ops.inv, float_ops.d_inv)

_UN = {
    float_ops.neg: _neg,
    float_ops.twice: _twice,
    float_ops.sq: _sq,
    float_ops.inv: _inv,
    float_ops.sqrt: _linearize(float_ops.sqrt, float_ops.d_sqrt),
    float_ops.sin: _linearize(float_ops.sin, float_ops.cos),
    float_ops.cos: _linearize(float_ops.cos, float_ops.d_cos),
    float_ops.exp: _linearize(float_ops.exp, float_ops.exp),
    float_ops.log: _linearize(float_ops.log, float_ops.inv),
    float_ops.atan: _linearize(float_ops.atan, float_ops.d_atan),
    float_ops.tanh: _linearize(float_ops.tanh, float_ops.d_tanh),
}


def _div(x, y):
    r = _mul(x, _inv(y))
    nat = float_ops.div(x.iv, y.iv)
    return _Node(r.c, r.v, r.e, (np.maximum(r.lo, nat[0]), np.minimum(r.hi, nat[1])))


_BIN = {float_ops.add: _add, float_ops.sub: _sub, float_ops.mul: _mul, float_ops.div: _div}


def run_affine_reference(tape, zlo, zhi, n):
    """Affine evaluation of a float ``Tape`` over cells, one ``_Node`` object per
    instruction: the reference implementation that :func:`run_affine` (the
    same operations in the same order, without the objects) is tested
    against bit for bit.

    Parameters
    ----------
    tape : float_tape.Tape
    zlo, zhi : (n_in, k) arrays
        Cells; rows ``>= n`` (fixed parameters) are entered as intervals.
    n : int
        Number of box variables (the first ``n`` rows) that get noise symbols.

    Returns
    -------
    lo, hi : (n_out, k) arrays
        Enclosures of the outputs (NaN / inf where not finite).
    """
    k = zlo.shape[1]
    w = [None] * tape.nw
    ylo = np.zeros((tape.n_out, k))
    yhi = np.zeros((tape.n_out, k))
    with np.errstate(all="ignore"):
        mid = np.minimum(np.maximum(0.5 * zlo + 0.5 * zhi, zlo), zhi)
        rad = float_ops.round_up(np.maximum(zhi - mid, mid - zlo))
        for kind, o, a, b in tape.ops:
            if kind == float_ops.K_BINARY:
                f = _BIN.get(b)
                x, y = w[a[0]], w[a[1]]
                w[o] = f(x, y) if f is not None else _from_interval(b(x.iv, y.iv))
            elif kind == float_ops.K_UNARY:
                f = _UN.get(b)
                x = w[a]
                w[o] = f(x) if f is not None else _from_interval(b(x.iv))
            elif kind == float_ops.K_MULC:
                w[o] = _mulc(w[a], b)
            elif kind == float_ops.K_IN:
                if a < n:
                    v = np.zeros((n, k))
                    v[a] = np.where(zhi[a] > zlo[a], rad[a], 0.0)
                    w[o] = _Node(mid[a], v, 0.0, (zlo[a], zhi[a]))
                else:
                    w[o] = _from_interval((zlo[a], zhi[a]))
            elif kind == float_ops.K_CONST:
                w[o] = _const(a)
            elif kind == float_ops.K_OUT:
                ylo[o], yhi[o] = w[a].lo, w[a].hi
            elif kind == float_ops.K_DIVC:
                w[o] = _divc(w[a], b)
            elif kind == float_ops.K_IPOW:
                x = w[a]
                w[o] = _sq(x) if b == 2 else (x if b == 1 else _from_interval(float_ops.ipow(x.iv, b)))
            else:  # _ASSIGN
                w[o] = w[a]
    return ylo, yhi


# ---------------------------------------------------------------------------
# The fast evaluator: the same float operations, in the same order, as the
# reference above (so the same bits), on plain tuples
#     (c, v, e, lo, hi, A, R),  A = _absum(v),  R = _uadd(A, e),
# with A and R computed once per node (the reference recomputes them for every
# use), no errstate context per node (run_affine sets one for the whole tape)
# and numpy's ufuncs called directly.
# ---------------------------------------------------------------------------

# the constants as 0-d arrays: the same bits, faster than Python floats in numpy calls
_S0, _TINY0, _E0, _HALF0, _TWO0 = float_ops.AFFINE_CONSTANTS0
_abs, _reduce, _isfinite = np.abs, np.add.reduce, np.isfinite
_max, _min, _where = np.maximum, np.minimum, np.where
_rdown, _rup = float_ops.round_down, float_ops.round_up
_RT0, _RC0 = float_ops.ROUND_T0, float_ops.ROUND_C0  # the constants of round_down / round_up


def _fabsum(v):
    """:func:`_absum` (sum over the noise symbols only for an (n, k) array)."""
    if type(v) is np.ndarray and v.ndim == 2:
        return _reduce(_abs(v), 0) * _S0 + _TINY0
    return _abs(v)


def _fnode(c, v, e, nlo, nhi, A=None):
    """A node (as ``_Node(c, v, e, (nlo, nhi))``), A = _absum(v) if known."""
    if A is None:
        if type(v) is np.ndarray and v.ndim == 2:
            A = _reduce(_abs(v), 0) * _S0 + _TINY0
        else:
            A = _abs(v)
    R = (A + e) * _S0 + _TINY0
    lo = c - R  # float_ops.round_down and round_up, inline
    hi = c + R
    return (c, v, e, _max(lo - (_abs(lo) + _RT0) * _RC0, nlo), _min(hi + (_abs(hi) + _RT0) * _RC0, nhi), A, R)


_frnd = float_ops.affine_rounding  # :func:`_rnd` from the magnitudes already reduced (|c| or _absum(v))


def _ffrom_interval(nat):
    lo, hi = nat
    c = _HALF0 * lo + _HALF0 * hi
    e = _rup(_max(hi - c, c - lo))
    return _fnode(c, 0.0, e, lo, hi)


def _fadd(x, y):
    xc, xv, xe, xlo, xhi, xA, _ = x
    yc, yv, ye, ylo, yhi, yA, _ = y
    e = ((xe + ye) + _frnd(_abs(xc), _abs(yc), xA, yA)) * _S0 + _TINY0
    return _fnode(xc + yc, xv + yv, e, _rdown(xlo + ylo), _rup(xhi + yhi))


def _fsub(x, y):
    xc, xv, xe, xlo, xhi, xA, _ = x
    yc, yv, ye, ylo, yhi, yA, _ = y
    e = ((xe + ye) + _frnd(_abs(xc), _abs(yc), xA, yA)) * _S0 + _TINY0
    return _fnode(xc - yc, xv - yv, e, _rdown(xlo - yhi), _rup(xhi - ylo))


def _fneg(x):
    c, v, e, lo, hi, A, _ = x
    return _fnode(-c, -v, e, -hi, -lo, A)


def _ftwice(x):
    c, v, e, lo, hi, _, _ = x
    return _fnode(_TWO0 * c, _TWO0 * v, _TWO0 * e, _TWO0 * lo, _TWO0 * hi)


def _fmulc(x, k):
    xc, xv, xe, xlo, xhi, _, _ = x
    c = xc * k
    v = xv * k
    A = _fabsum(v)
    e = (((xe * abs(k)) * _S0 + _TINY0) + _frnd(_abs(c), A)) * _S0 + _TINY0
    nlo, nhi = float_ops.mulc((xlo, xhi), k)
    return _fnode(c, v, e, nlo, nhi, A)


def _fdivc(x, k):
    xc, xv, xe, xlo, xhi, _, _ = x
    nat = float_ops.divc((xlo, xhi), k)
    if not (k != 0 and np.isfinite(k)):
        return _ffrom_interval(nat)
    c = xc / k
    v = xv / k
    A = _fabsum(v)
    e = (((xe / abs(k)) * _S0 + _TINY0) + _frnd(_abs(c), A)) * _S0 + _TINY0
    return _fnode(c, v, e, nat[0], nat[1], A)


def _fmul(x, y):
    xc, xv, xe, xlo, xhi, _, rx = x
    yc, yv, ye, ylo, yhi, _, ry = y
    c = xc * yc
    a = xc * yv
    b = yc * xv
    v = a + b
    e = ((((_abs(xc) * ye) * _S0 + _TINY0) + ((_abs(yc) * xe) * _S0 + _TINY0) + ((rx * ry) * _S0 + _TINY0)
          + _frnd(_abs(c), _fabsum(a), _fabsum(b))) * _S0 + _TINY0)
    nlo, nhi = float_ops.mul((xlo, xhi), (ylo, yhi))
    return _fnode(c, v, e, nlo, nhi)


def _fsq(x):
    xc, xv, xe, xlo, xhi, _, rx = x
    c0 = xc * xc
    v = (_TWO0 * xc) * xv
    h = _HALF0 * ((rx * rx) * _S0 + _TINY0)
    c = c0 + h
    A = _fabsum(v)
    e = ((((_TWO0 * _abs(xc)) * xe) * _S0 + _TINY0) + h + _frnd(_abs(c0), _abs(h), A)) * _S0 + _TINY0
    nlo, nhi = float_ops.sq((xlo, xhi))
    return _fnode(c, v, e, nlo, nhi, A)


def _fn_range_and_point(fn, a, b, m):
    """``fn((a, b))`` and ``fn((m, m))`` by one call on the concatenated
    arrays (the interval rules are elementwise: the same bits)."""
    if np.ndim(a) == 1 and np.ndim(b) == 1 and np.ndim(m) == 1:
        k = a.shape[0]
        lo, hi = fn((np.concatenate((a, m)), np.concatenate((b, m))))
        return (lo[:k], hi[:k]), lo[k:], hi[k:]
    nat = fn((a, b))
    F0, F1 = fn((m, m))
    return nat, F0, F1


def _flinearize(fn, dfn, dfn_of_range=None):
    """The fast form of :func:`_linearize`; ``dfn_of_range(nat)`` gives
    ``dfn((a, b))`` from ``nat = fn((a, b))`` where it is built on it."""

    def op(x):
        xc, xv, xe, a, b, _, _ = x
        m = _min(_max(xc, a), b)
        nat, F0, F1 = _fn_range_and_point(fn, a, b, m)
        P = dfn((a, b)) if dfn_of_range is None else dfn_of_range(nat)
        fm, er0, s, dev, dist, sd, c = float_ops.affine_linearization(F0, F1, P, xc, a, b, m)
        v = s * xv
        A = _fabsum(v)
        e = float_ops.affine_linearization_error(s, xe, xc, m, er0, dev, dist, fm, sd, c, A)
        good = _isfinite(c) & _isfinite(e) & _isfinite(dev) & _isfinite(dist)
        if np.all(good):
            return _fnode(c, v, e, nat[0], nat[1], A)
        fb = _ffrom_interval(nat)
        c = _where(good, c, fb[0])
        e = _where(good, e, fb[2])
        v = _where(good, v, 0.0) if np.ndim(v) == 2 else 0.0
        return _fnode(c, v, e, nat[0], nat[1])

    return op


_finv = _flinearize(float_ops.inv, float_ops.d_inv, float_ops.d_inv_of_range)


def _fdiv(x, y):
    r = _fmul(x, _finv(y))
    nlo, nhi = float_ops.div((x[3], x[4]), (y[3], y[4]))
    return _fnode(r[0], r[1], r[2], _max(r[3], nlo), _min(r[4], nhi), r[5])


_FUN = {
    float_ops.neg: _fneg,
    float_ops.twice: _ftwice,
    float_ops.sq: _fsq,
    float_ops.inv: _finv,
    float_ops.sqrt: _flinearize(float_ops.sqrt, float_ops.d_sqrt, float_ops.d_sqrt_of_range),
    float_ops.sin: _flinearize(float_ops.sin, float_ops.cos),
    float_ops.cos: _flinearize(float_ops.cos, float_ops.d_cos),
    float_ops.exp: _flinearize(float_ops.exp, float_ops.exp, float_ops.d_exp_of_range),
    float_ops.log: _flinearize(float_ops.log, float_ops.inv),
    float_ops.atan: _flinearize(float_ops.atan, float_ops.d_atan),
    float_ops.tanh: _flinearize(float_ops.tanh, float_ops.d_tanh, float_ops.d_tanh_of_range),
}
_FBIN = {float_ops.add: _fadd, float_ops.sub: _fsub, float_ops.mul: _fmul, float_ops.div: _fdiv}


def _fast_ops(tape):
    """The tape's instructions with their constants (CONST values, MULC and
    DIVC factors) as 0-d arrays (the same doubles), made once per tape."""
    ops = tape.memo.get("affine_ops")
    if ops is None:
        ops = tape.memo["affine_ops"] = [
            (kind, o, np.array(a), b) if kind == float_ops.K_CONST
            else (kind, o, a, np.array(b)) if kind in (float_ops.K_MULC, float_ops.K_DIVC)
            else (kind, o, a, b) for kind, o, a, b in tape.ops]
    return ops


def run_affine(tape, zlo, zhi, n):
    """Affine evaluation of a float ``Tape`` over cells.

    Parameters
    ----------
    tape : float_tape.Tape
    zlo, zhi : (n_in, k) arrays
        Cells; rows ``>= n`` (fixed parameters) are entered as intervals.
    n : int
        Number of box variables (the first ``n`` rows) that get noise symbols.

    Returns
    -------
    lo, hi : (n_out, k) arrays
        Enclosures of the outputs (NaN / inf where not finite), bit for bit
        those of :func:`run_affine_reference` (small batches go through
        :func:`dracon.verify.certify.float_levels.run_grouped`, the same
        bits again).
    """
    k = zlo.shape[1]
    if float_levels.pays(tape, n, k):  # small batches: a group of instructions per numpy call
        return float_levels.run_grouped(tape, zlo, zhi, n)
    w = [None] * tape.nw
    ylo = np.zeros((tape.n_out, k))
    yhi = np.zeros((tape.n_out, k))
    K_BINARY, K_UNARY, K_MULC, K_IN, K_CONST, K_OUT, K_DIVC, K_IPOW = (
        float_ops.K_BINARY, float_ops.K_UNARY, float_ops.K_MULC, float_ops.K_IN, float_ops.K_CONST,
        float_ops.K_OUT, float_ops.K_DIVC, float_ops.K_IPOW)
    with np.errstate(all="ignore"):
        mid = np.minimum(np.maximum(_HALF0 * zlo + _HALF0 * zhi, zlo), zhi)
        rad = float_ops.round_up(np.maximum(zhi - mid, mid - zlo))
        for kind, o, a, b in _fast_ops(tape):
            if kind == K_BINARY:
                f = _FBIN.get(b)
                x, y = w[a[0]], w[a[1]]
                w[o] = f(x, y) if f is not None else _ffrom_interval(b((x[3], x[4]), (y[3], y[4])))
            elif kind == K_UNARY:
                f = _FUN.get(b)
                x = w[a]
                w[o] = f(x) if f is not None else _ffrom_interval(b((x[3], x[4])))
            elif kind == K_MULC:
                w[o] = _fmulc(w[a], b)
            elif kind == K_IN:
                if a < n:
                    v = np.zeros((n, k))
                    v[a] = np.where(zhi[a] > zlo[a], rad[a], 0.0)
                    w[o] = _fnode(mid[a], v, 0.0, zlo[a], zhi[a])
                else:
                    w[o] = _ffrom_interval((zlo[a], zhi[a]))
            elif kind == K_CONST:
                w[o] = _fnode(a, 0.0, 0.0, a, a)
            elif kind == K_OUT:
                ylo[o], yhi[o] = w[a][3], w[a][4]
            elif kind == K_DIVC:
                w[o] = _fdivc(w[a], b)
            elif kind == K_IPOW:
                x = w[a]
                w[o] = _fsq(x) if b == 2 else (x if b == 1 else _ffrom_interval(float_ops.ipow((x[3], x[4]), b)))
            else:  # _ASSIGN
                w[o] = w[a]
    return ylo, yhi
