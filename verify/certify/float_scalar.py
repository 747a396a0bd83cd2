"""The float engine's cell bounds for tiny batches, in plain Python floats.

A best-first search that closes in a round or two (the paper's arm: most
quantities in 2 cells) spends nearly all its time in the fixed cost of numpy
calls on arrays of one or two entries: about 40 calls per affine rule. Here
the same rules run on Python floats, one cell at a time, and give the same
bits as :func:`dracon.verify.certify.float_tape.evaluate_cells` on the same
batch, for three reasons:

- IEEE 754 +, -, *, / and sqrt are correctly rounded, so a Python float
  operation and numpy's on a float64 entry give the same double; every
  formula here is the numpy one written out, operation for operation, in the
  same order (``float_ops``, ``float_affine._f*``, ``float_tape._mean_value``);
- ``np.maximum`` / ``np.minimum`` (NaN from either operand; the second
  operand when they compare equal, which decides the sign of a zero) and
  ``np.where`` are reproduced by :func:`_mx`, :func:`_mn` and conditionals;
  numpy sums the ``n`` terms of ``sum |v_i|`` in sequence for ``n < 8``
  (pairwise from 8 on, so the path is only taken for ``n < 8``);
- the library functions (sin, cos) are numpy's own (``np.sin`` of a Python
  float), not ``math``'s: the same function as the array path (the tests
  check the agreement), and the same 16-ulp widening after it.

A Jacobian term of dimension ``i`` enters the mean-value sum of a cell only
when that cell is active in ``i`` (as in the array code: a cell's bounds do not
depend on the other cells of its batch). Only tapes whose every instruction has a rule
here are run (:func:`supported`); the others, and the affine-values option
``affine=True``, take the array path.
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from dracon.verify.certify import float_ops as fo

__all__ = ["float_objective", "supported", "usable", "evaluate_small", "small_items", "few_cells", "point_value", "run_interval", "run_affine_cell", "MAX_DIM", "SMALL_CELLS"]

#: most distinct cells in a batch for the float path (measured crossover against
#: the array path on the paper's arm tapes, see bench/bench_verify.py)
SMALL_CELLS = 2
#: most box dimensions (numpy's sums over the noise symbols are sequential below 8)
MAX_DIM = 7

_INF, _NAN = math.inf, math.nan
_RC, _RT = 2.0**-51, 2.0**-969  # float_ops.round_down / round_up
_CL, _GL = 2.0**-48, 1e-300  # float_ops._dnl / _upl
_S, _TINY, _E = fo.AFFINE_S, fo.AFFINE_TINY, fo.AFFINE_E
_TWOPI, _TRIG_MAX, _ENL = 2 * math.pi, 2.0**20, 1e-9
_isfinite, _floor, _ceil = math.isfinite, math.floor, math.ceil
fo.check_constants(__name__, [(_RC, "0x1p-51"), (_RT, "0x1p-969"), (_CL, "0x1p-48"), (_GL, "0x1.56e1fc2f8f359p-997"),
                              (_TRIG_MAX, "0x1p20"), (_ENL, "0x1.12e0be826d695p-30")])


def _mx(a, b):
    """np.maximum(a, b) on floats."""
    return a if (a > b or a != a) else b


def _mn(a, b):
    """np.minimum(a, b) on floats."""
    return a if (a < b or a != a) else b


def _rd(x):
    return x - (abs(x) + _RT) * _RC


def _ru(x):
    return x + (abs(x) + _RT) * _RC


def _dnl(x):
    return x - (abs(x) * _CL + _GL)


def _upl(x):
    return x + (abs(x) * _CL + _GL)


# ---------------------------------------------------------------------------
# Interval rules (float_ops) on (lo, hi) float pairs
# ---------------------------------------------------------------------------


# The rules below write _rd, _ru, _mn and _mx out (the same operations: a
# function call costs more than the arithmetic on floats).


def _add(x, y):
    lo, hi = x[0] + y[0], x[1] + y[1]
    return lo - (abs(lo) + _RT) * _RC, hi + (abs(hi) + _RT) * _RC  # _rd(lo), _ru(hi)


def _sub(x, y):
    lo, hi = x[0] - y[1], x[1] - y[0]
    return lo - (abs(lo) + _RT) * _RC, hi + (abs(hi) + _RT) * _RC  # _rd(lo), _ru(hi)


def _neg(x):
    return -x[1], -x[0]


def _twice(x):
    return 2.0 * x[0], 2.0 * x[1]


def _mul(x, y):
    a, b = x
    c, d = y
    return _mul4(a * c, a * d, b * c, b * d)


def _mul4(p1, p2, p3, p4):
    """_rd(_mn(_mn(p1, p2), _mn(p3, p4))), _ru(_mx(_mx(p1, p2), _mx(p3, p4)))."""
    q = p1 if (p1 < p2 or p1 != p1) else p2
    r = p3 if (p3 < p4 or p3 != p3) else p4
    lo = q if (q < r or q != q) else r
    q = p1 if (p1 > p2 or p1 != p1) else p2
    r = p3 if (p3 > p4 or p3 != p3) else p4
    hi = q if (q > r or q != q) else r
    return lo - (abs(lo) + _RT) * _RC, hi + (abs(hi) + _RT) * _RC


def _mulc(x, c):
    if c >= 0:
        lo, hi = x[0] * c, x[1] * c
    else:
        lo, hi = x[1] * c, x[0] * c
    return lo - (abs(lo) + _RT) * _RC, hi + (abs(hi) + _RT) * _RC  # _rd(lo), _ru(hi)


def _mag_lo(lo, hi):
    return lo if lo >= 0 else (-hi if hi <= 0 else 0.0)


def _sq(x):
    lo, hi = x
    m0 = _mag_lo(lo, hi)
    m1 = _mx(-lo, hi)
    return _mx(_rd(m0 * m0), 0.0), _ru(m1 * m1)


def _fabs(x):
    lo, hi = x
    return _mag_lo(lo, hi), _mx(-lo, hi)


def _nonzero_ok(lo, hi):
    return (lo > 0 or hi < 0) and abs(lo) < _INF and abs(hi) < _INF


def _div(x, y):
    c, d = y
    if not ((c > 0 or d < 0) and abs(c) < _INF and abs(d) < _INF):  # _nonzero_ok(c, d)
        return _NAN, _NAN
    a, b = x
    return _mul4(a / c, a / d, b / c, b / d)


def _divc(x, c):
    if not (c != 0 and _isfinite(c)):
        return x[0] + _NAN, x[1] + _NAN
    if c > 0:
        return _rd(x[0] / c), _ru(x[1] / c)
    return _rd(x[1] / c), _ru(x[0] / c)


def _inv(y):
    c, d = y
    if not _nonzero_ok(c, d):
        return _NAN, _NAN
    return _rd(1.0 / d), _ru(1.0 / c)


def _sqrt(x):
    lo, hi = x
    if not lo >= 0:
        return _NAN, _NAN
    return _mx(_rd(math.sqrt(lo)), 0.0), _ru(math.sqrt(hi) if hi >= 0 else _NAN)


def _crit(ea, eb, p):
    """float_ops._trig's test ceil((ea - p) / 2 pi) <= floor((eb - p) / 2 pi) (finite operands)."""
    return _ceil((ea - p) / _TWOPI) <= _floor((eb - p) / _TWOPI)


def _trig(x, fn, pmax, pmin):
    """float_ops._trig on floats, ``fn`` numpy's sin or cos of a float."""
    a, b = x
    if not (_isfinite(a) and _isfinite(b)):
        return _NAN, _NAN  # the poison term of float_ops._trig
    # one library call for a point: equal ends give the same value, but for the sign of
    # a zero (sin of -0.0 and 0.0), which the widening below drops
    fa = float(fn(a))
    fb = fa if a == b else float(fn(b))
    lo = fa if (fa < fb or fa != fa) else fb  # _dnl(_mn(fa, fb)), _upl(_mx(fa, fb)) written out
    hi = fa if (fa > fb or fa != fa) else fb
    lo = lo - (abs(lo) * _CL + _GL)
    hi = hi + (abs(hi) * _CL + _GL)
    aa, ab = abs(a), abs(b)
    ea = a - _ENL * (1.0 + aa)
    eb = b + _ENL * (1.0 + ab)
    full = not ((b - a) < _TWOPI and aa <= _TRIG_MAX and ab <= _TRIG_MAX)
    return _clamp(lo, hi, full, ea, eb, pmax, pmin)  # (+ 0.0: + p with p = 0, the array rule's bits)


_PIO2, _MPIO2, _PI = math.pi / 2, -math.pi / 2, math.pi


def _sin(x):
    return _trig(x, np.sin, _PIO2, _MPIO2)


def _cos(x):
    return _trig(x, np.cos, 0.0, _PI)


def _clamp(lo, hi, full, ea, eb, pmax, pmin):
    """The end of float_ops._trig: +-1 where a critical point may be inside
    (_crit, _mn and _mx written out; for finite u, v, ``ceil(u) <= floor(v)``, an
    integer in [u, v], is ``floor(v) >= u``, Python comparing the int and the float exactly)."""
    if full or _floor((eb - pmax) / _TWOPI) >= (ea - pmax) / _TWOPI:
        hi = 1.0
    elif not (hi < 1.0 or hi != hi):
        hi = 1.0
    if full or _floor((eb - pmin) / _TWOPI) >= (ea - pmin) / _TWOPI:
        lo = -1.0
    elif not (lo > -1.0 or lo != lo):
        lo = -1.0
    return lo + 0.0, hi + 0.0


def _sincos(a, b):
    """(_sin((a, b)), _cos((a, b))) with the shared parts computed once."""
    if not (_isfinite(a) and _isfinite(b)):
        return (_NAN, _NAN), (_NAN, _NAN)
    aa, ab = abs(a), abs(b)
    ea = a - _ENL * (1.0 + aa)
    eb = b + _ENL * (1.0 + ab)
    full = not ((b - a) < _TWOPI and aa <= _TRIG_MAX and ab <= _TRIG_MAX)
    # per function: _clamp(_dnl(_mn(fa, fb)), _upl(_mx(fa, fb)), ...) with _dnl, _upl, _mn, _mx written out
    fa, fb = float(np.sin(a)), float(np.sin(b))
    lo = fa if (fa < fb or fa != fa) else fb
    hi = fa if (fa > fb or fa != fa) else fb
    sr = _clamp(lo - (abs(lo) * _CL + _GL), hi + (abs(hi) * _CL + _GL), full, ea, eb, _PIO2, _MPIO2)
    fa, fb = float(np.cos(a)), float(np.cos(b))
    lo = fa if (fa < fb or fa != fa) else fb
    hi = fa if (fa > fb or fa != fa) else fb
    return sr, _clamp(lo - (abs(lo) * _CL + _GL), hi + (abs(hi) * _CL + _GL), full, ea, eb, 0.0, _PI)


def _trig_point(m, fn, pmax, pmin):
    """_trig((m, m)) (one library call)."""
    if not _isfinite(m):
        return _NAN, _NAN
    f = float(fn(m))
    am = abs(m)
    g = _ENL * (1.0 + am)
    d = abs(f) * _CL + _GL  # _dnl(f), _upl(f) written out
    return _clamp(f - d, f + d, not am <= _TRIG_MAX, m - g, m + g, pmax, pmin)


def _fmax(x, y):
    if not (_isfinite(x[0]) and _isfinite(x[1]) and _isfinite(y[0]) and _isfinite(y[1])):
        return _NAN, _NAN
    return _mx(x[0], y[0]) + 0.0, _mx(x[1], y[1]) + 0.0  # + the poison term 0


def _fmin(x, y):
    if not (_isfinite(x[0]) and _isfinite(x[1]) and _isfinite(y[0]) and _isfinite(y[1])):
        return _NAN, _NAN
    return _mn(x[0], y[0]) + 0.0, _mn(x[1], y[1]) + 0.0  # + the poison term 0


def _sgn(t):
    return 1.0 if t > 0 else (-1.0 if t < 0 else 0.0)


def _sign(x):
    """float_ops._sign (np.sign of each end, plus the poison term)."""
    if not (_isfinite(x[0]) and _isfinite(x[1])):
        return _NAN, _NAN
    return _sgn(x[0]), _sgn(x[1])


_UNARY = {fo.neg: _neg, fo.twice: _twice, fo.sq: _sq, fo.fabs: _fabs, fo.inv: _inv, fo.sqrt: _sqrt,
          fo.sin: _sin, fo.cos: _cos, fo.UNARY_RULES[ca.OP_SIGN]: _sign}
_BINARY = {fo.add: _add, fo.sub: _sub, fo.mul: _mul, fo.div: _div, fo.BINARY_RULES[ca.OP_FMAX]: _fmax,
           fo.BINARY_RULES[ca.OP_FMIN]: _fmin}


def supported(tape):
    """Whether every instruction of ``tape`` has a rule here (memoized on the tape)."""
    ok = tape.memo.get("scalar_ok")
    if ok is None:
        ok = True
        for kind, _, _, b in tape.ops:
            if ((kind == fo.K_UNARY and b not in _UNARY) or (kind == fo.K_BINARY and b not in _BINARY)
                    or (kind == fo.K_IPOW and b not in (1, 2))):
                ok = False
                break
        tape.memo["scalar_ok"] = ok
    return ok


def _identity(x):
    return x


def _interval_program(tape):
    """``tape.ops`` for :func:`run_interval`: ``(code, o, a, f)`` with the rule resolved
    and each constant's interval made; made once per tape (its memo)."""
    prog = tape.memo.get("interval_program")
    if prog is None:
        prog = []
        for kind, o, a, b in tape.ops:
            if kind == fo.K_BINARY:
                prog.append((0, o, a, _BINARY[b]))
            elif kind == fo.K_UNARY:
                prog.append((1, o, a, _UNARY[b]))
            elif kind == fo.K_IPOW:
                prog.append((1, o, a, _sq if b == 2 else _identity))
            elif kind in (fo.K_MULC, fo.K_DIVC):
                prog.append((2, o, a, (_mulc if kind == fo.K_MULC else _divc, b)))
            elif kind == fo.K_CONST:
                prog.append((3, o, a, (a, a)))
            elif kind == fo.K_IN:
                prog.append((4, o, a, None))
            elif kind == fo.K_OUT:
                prog.append((5, o, a, None))
            else:  # K_ASSIGN
                prog.append((1, o, a, _identity))
        tape.memo["interval_program"] = prog
    return prog


def run_interval(tape, zlo, zhi):
    """``tape.run`` for one cell: lists ``zlo``, ``zhi`` (n_in,) -> lists (n_out,)."""
    w = [None] * tape.nw
    ylo, yhi = [0.0] * tape.n_out, [0.0] * tape.n_out
    for code, o, a, f in _interval_program(tape):
        if code == 0:
            w[o] = f(w[a[0]], w[a[1]])
        elif code == 1:
            w[o] = f(w[a])
        elif code == 2:
            w[o] = f[0](w[a], f[1])
        elif code == 3:
            w[o] = f
        elif code == 4:
            w[o] = (zlo[a], zhi[a])
        else:
            ylo[o], yhi[o] = w[a]
    return ylo, yhi


# ---------------------------------------------------------------------------
# Affine rules (float_affine._f*) for one cell: a node is
# (c, v, e, lo, hi, A, R) with v a list of n floats (an (n, k) array in
# run_affine) or a float (a scalar or (k,) array there)
# ---------------------------------------------------------------------------


def _absum(v):
    if type(v) is list:
        if len(v) == 1:
            return abs(v[0]) * _S + _TINY
        s = abs(v[0])
        for t in v[1:]:
            s = s + abs(t)
        return s * _S + _TINY
    return abs(v)


# float_ops.affine_rounding of 2, 3 and 4 magnitudes (its sum, in its order)


def _rnd2(a, b):
    return ((a * _E + b * _E) * _S + _TINY) + _TINY  # _rnd(a, b)


def _rnd3(a, b, c):
    return (((a * _E + b * _E) + c * _E) * _S + _TINY) + _TINY  # _rnd(a, b, c)


def _rnd4(a, b, c, d):
    return ((((a * _E + b * _E) + c * _E) + d * _E) * _S + _TINY) + _TINY  # _rnd(a, b, c, d)


def _vadd(x, y):
    if type(x) is list and len(x) == 1:
        return [x[0] + y[0]] if type(y) is list else [x[0] + y]
    if type(x) is list:
        return [p + q for p, q in zip(x, y)] if type(y) is list else [p + y for p in x]
    return [x + q for q in y] if type(y) is list else x + y


def _vsub(x, y):
    if type(x) is list and len(x) == 1:
        return [x[0] - y[0]] if type(y) is list else [x[0] - y]
    if type(x) is list:
        return [p - q for p, q in zip(x, y)] if type(y) is list else [p - y for p in x]
    return [x - q for q in y] if type(y) is list else x - y


def _vscale(s, v):
    """s * v (the scalar on the left, as in the array code)."""
    if type(v) is list:
        return [s * v[0]] if len(v) == 1 else [s * t for t in v]
    return s * v


def _node(c, v, e, nlo, nhi, A=None):
    if A is None:
        A = _absum(v)
    R = (A + e) * _S + _TINY
    lo = c - R
    lo = lo - (abs(lo) + _RT) * _RC
    hi = c + R
    hi = hi + (abs(hi) + _RT) * _RC
    # _mx(lo, nlo), _mn(hi, nhi) inline
    return (c, v, e, lo if (lo > nlo or lo != lo) else nlo, hi if (hi < nhi or hi != hi) else nhi, A, R)


def _node1(c, t, e, nlo, nhi):
    """_node(c, [t], e, nlo, nhi) (one noise symbol: _absum([t]) is abs(t) * _S + _TINY), written out."""
    A = abs(t) * _S + _TINY
    R = (A + e) * _S + _TINY
    lo = c - R
    lo = lo - (abs(lo) + _RT) * _RC
    hi = c + R
    hi = hi + (abs(hi) + _RT) * _RC
    return (c, [t], e, lo if (lo > nlo or lo != lo) else nlo, hi if (hi < nhi or hi != hi) else nhi, A, R)


def _a_interval(nat):
    lo, hi = nat
    c = 0.5 * lo + 0.5 * hi
    e = _ru(_mx(hi - c, c - lo))
    return _node(c, 0.0, e, lo, hi)


def _a_add(x, y):
    xc, xv, xe, xlo, xhi, xA, _ = x
    yc, yv, ye, ylo, yhi, yA, _ = y
    # _rnd4(abs(xc), abs(yc), xA, yA), _rd(xlo + ylo), _ru(xhi + yhi) written out
    e = ((xe + ye) + (((((abs(xc) * _E + abs(yc) * _E) + xA * _E) + yA * _E) * _S + _TINY) + _TINY)) * _S + _TINY
    lo, hi = xlo + ylo, xhi + yhi
    if type(xv) is list and type(yv) is list and len(xv) == 1:
        # one noise symbol: _vadd and _node(c, v, e, nlo, nhi) (its _absum) written out
        return _node1(xc + yc, xv[0] + yv[0], e, lo - (abs(lo) + _RT) * _RC, hi + (abs(hi) + _RT) * _RC)
    return _node(xc + yc, _vadd(xv, yv), e, lo - (abs(lo) + _RT) * _RC, hi + (abs(hi) + _RT) * _RC)


def _a_sub(x, y):
    xc, xv, xe, xlo, xhi, xA, _ = x
    yc, yv, ye, ylo, yhi, yA, _ = y
    # _rnd4(abs(xc), abs(yc), xA, yA), _rd(xlo - yhi), _ru(xhi - ylo) written out
    e = ((xe + ye) + (((((abs(xc) * _E + abs(yc) * _E) + xA * _E) + yA * _E) * _S + _TINY) + _TINY)) * _S + _TINY
    lo, hi = xlo - yhi, xhi - ylo
    if type(xv) is list and type(yv) is list and len(xv) == 1:  # as in _a_add
        return _node1(xc - yc, xv[0] - yv[0], e, lo - (abs(lo) + _RT) * _RC, hi + (abs(hi) + _RT) * _RC)
    return _node(xc - yc, _vsub(xv, yv), e, lo - (abs(lo) + _RT) * _RC, hi + (abs(hi) + _RT) * _RC)


def _a_neg(x):
    c, v, e, lo, hi, A, _ = x
    return _node(-c, [-t for t in v] if type(v) is list else -v, e, -hi, -lo, A)


def _a_twice(x):
    c, v, e, lo, hi, _, _ = x
    if type(v) is list and len(v) == 1:  # _vscale written out
        return _node1(2.0 * c, 2.0 * v[0], 2.0 * e, 2.0 * lo, 2.0 * hi)
    return _node(2.0 * c, _vscale(2.0, v), 2.0 * e, 2.0 * lo, 2.0 * hi)


def _a_mulc(x, k):
    xc, xv, xe, xlo, xhi, _, _ = x
    c = xc * k
    if type(xv) is list and len(xv) == 1:  # _vscale, _absum written out
        v = [k * xv[0]]
        A = abs(v[0]) * _S + _TINY
    else:
        v = _vscale(k, xv)
        A = _absum(v)
    # _rnd2(abs(c), A) written out
    e = (((xe * abs(k)) * _S + _TINY) + (((abs(c) * _E + A * _E) * _S + _TINY) + _TINY)) * _S + _TINY
    # _mulc((xlo, xhi), k) and _node(c, v, e, nlo, nhi, A) written out
    if k >= 0:
        nlo, nhi = xlo * k, xhi * k
    else:
        nlo, nhi = xhi * k, xlo * k
    nlo = nlo - (abs(nlo) + _RT) * _RC
    nhi = nhi + (abs(nhi) + _RT) * _RC
    R = (A + e) * _S + _TINY
    lo = c - R
    lo = lo - (abs(lo) + _RT) * _RC
    hi = c + R
    hi = hi + (abs(hi) + _RT) * _RC
    return (c, v, e, lo if (lo > nlo or lo != lo) else nlo, hi if (hi < nhi or hi != hi) else nhi, A, R)


def _a_divc(x, k):
    xc, xv, xe, xlo, xhi, _, _ = x
    nat = _divc((xlo, xhi), k)
    if not (k != 0 and _isfinite(k)):
        return _a_interval(nat)
    c = xc / k
    v = [t / k for t in xv] if type(xv) is list else xv / k
    A = _absum(v)
    e = (((xe / abs(k)) * _S + _TINY) + _rnd2(abs(c), A)) * _S + _TINY
    return _node(c, v, e, nat[0], nat[1], A)


def _a_mul(x, y):
    c, v, e, nlo, nhi = _a_mul_parts(x, y)
    if type(v) is list and len(v) == 1:
        return _node1(c, v[0], e, nlo, nhi)
    return _node(c, v, e, nlo, nhi)


def _a_mul_parts(x, y):
    """(c, v, e, nlo, nhi) of _a_mul's node."""
    xc, xv, xe, xlo, xhi, _, rx = x
    yc, yv, ye, ylo, yhi, _, ry = y
    c = xc * yc
    if type(xv) is list and type(yv) is list and len(xv) == 1:
        # one noise symbol: _vscale, _vadd and _absum written out
        a0, b0 = xc * yv[0], yc * xv[0]
        v = [a0 + b0]
        sa, sb = abs(a0) * _S + _TINY, abs(b0) * _S + _TINY
    elif type(yv) is list and len(yv) == 1 and type(xv) is not list:
        # x without noise symbols (a float v), y with one: _vscale, _vadd, _absum written out
        a0, b0 = xc * yv[0], yc * xv
        v = [a0 + b0]
        sa, sb = abs(a0) * _S + _TINY, abs(b0)
    elif type(xv) is list and len(xv) == 1 and type(yv) is not list:  # the other way round
        a0, b0 = xc * yv, yc * xv[0]
        v = [a0 + b0]
        sa, sb = abs(a0), abs(b0) * _S + _TINY
    else:
        a = _vscale(xc, yv)
        b = _vscale(yc, xv)
        v = _vadd(a, b)
        sa, sb = _absum(a), _absum(b)
    # the last term is _rnd3(abs(c), _absum(a), _absum(b)) written out
    e = ((((abs(xc) * ye) * _S + _TINY) + ((abs(yc) * xe) * _S + _TINY) + ((rx * ry) * _S + _TINY)
          + ((((abs(c) * _E + sa * _E) + sb * _E) * _S + _TINY) + _TINY)) * _S + _TINY)
    # _mul((xlo, xhi), (ylo, yhi)): _mul4 written out
    p1, p2, p3, p4 = xlo * ylo, xlo * yhi, xhi * ylo, xhi * yhi
    q = p1 if (p1 < p2 or p1 != p1) else p2
    r = p3 if (p3 < p4 or p3 != p3) else p4
    nlo = q if (q < r or q != q) else r
    q = p1 if (p1 > p2 or p1 != p1) else p2
    r = p3 if (p3 > p4 or p3 != p3) else p4
    nhi = q if (q > r or q != q) else r
    return c, v, e, nlo - (abs(nlo) + _RT) * _RC, nhi + (abs(nhi) + _RT) * _RC


def _a_sq(x):
    xc, xv, xe, xlo, xhi, _, rx = x
    c0 = xc * xc
    v = _vscale(2.0 * xc, xv)
    h = 0.5 * ((rx * rx) * _S + _TINY)
    c = c0 + h
    A = _absum(v)
    e = ((((2.0 * abs(xc)) * xe) * _S + _TINY) + h + _rnd3(abs(c0), abs(h), A)) * _S + _TINY
    nlo, nhi = _sq((xlo, xhi))
    return _node(c, v, e, nlo, nhi, A)


def _d_cos(x):
    return _neg(_sin(x))


def _d_inv_of_range(nat):
    return _neg(_sq(nat))


def _d_sqrt_of_range(nat):
    return _mulc(_inv(nat), 0.5)


class _Linearized:
    """float_affine._flinearize(fn, dfn, dfn_of_range) for one cell."""

    def __init__(self, fn, dfn, dfn_of_range=None):
        self.fn, self.dfn, self.dfn_of_range = fn, dfn, dfn_of_range

    def _parts(self, a, b, m):
        """(fn((a, b)), fn((m, m)), the derivative's enclosure on (a, b))."""
        nat = self.fn((a, b))
        return nat, self.fn((m, m)), self.dfn((a, b)) if self.dfn_of_range is None else self.dfn_of_range(nat)

    def __call__(self, x):
        # _mn, _mx, _ru and _rnd4 written out (the same operations)
        xc, xv, xe, a, b, _, _ = x
        m = xc if (xc > a or xc != xc) else a
        m = m if (m < b or m != m) else b  # _mn(_mx(xc, a), b)
        nat, (F0, F1), (P0, P1) = self._parts(a, b, m)
        fm = 0.5 * F0 + 0.5 * F1
        p, q = F1 - fm, fm - F0
        er0 = p if (p > q or p != p) else q
        er0 = er0 + (abs(er0) + _RT) * _RC  # _ru(_mx(F1 - fm, fm - F0))
        s = 0.5 * P0 + 0.5 * P1
        p, q = P1 - s, s - P0
        dev = p if (p > q or p != p) else q
        dev = dev + (abs(dev) + _RT) * _RC  # _ru(_mx(P1 - s, s - P0))
        p, q = b - m, m - a
        dist = p if (p > q or p != p) else q
        dist = dist + (abs(dist) + _RT) * _RC  # _ru(_mx(b - m, m - a))
        sd = s * (xc - m)
        c = fm + sd
        if type(xv) is list and len(xv) == 1:  # _vscale, _absum written out
            v = [s * xv[0]]
            A = abs(v[0]) * _S + _TINY
        else:
            v = _vscale(s, xv)
            A = _absum(v)
        sa = abs(s)
        rnd = ((((abs(fm) * _E + abs(sd) * _E) + abs(c) * _E) + A * _E) * _S + _TINY) + _TINY
        e = (((((sa * xe) * _S + _TINY) + er0 + ((dev * dist) * _S + _TINY)
               + rnd) + ((sa * abs(xc - m)) * _S + _TINY) * _E) * _S + _TINY)
        if _isfinite(c) and _isfinite(e) and _isfinite(dev) and _isfinite(dist):
            nlo, nhi = nat  # _node(c, v, e, nat[0], nat[1], A) written out
            R = (A + e) * _S + _TINY
            lo = c - R
            lo = lo - (abs(lo) + _RT) * _RC
            hi = c + R
            hi = hi + (abs(hi) + _RT) * _RC
            return (c, v, e, lo if (lo > nlo or lo != lo) else nlo, hi if (hi < nhi or hi != hi) else nhi, A, R)
        fb = _a_interval(nat)
        return _node(fb[0], [0.0] * len(v) if type(v) is list else 0.0, fb[2], nat[0], nat[1])


#: (a, b) -> _sincos(a, b) for the cell run_affine_cell is evaluating
_SINCOS = {}


class _LinearizedTrig(_Linearized):
    """_Linearized(_sin, _cos) or _Linearized(_cos, _d_cos), the library calls shared."""

    def __init__(self, is_sin):
        super().__init__(_sin if is_sin else _cos, _cos if is_sin else _d_cos)
        self.is_sin = is_sin

    def _parts(self, a, b, m):
        # sin and cos nodes of one argument (a tape's sin(q), cos(q)) share the four
        # library calls: _sincos is a function of the floats a, b (its values for
        # +0.0 and -0.0 are the same: the widening and "+ 0.0" drop the zero's
        # sign), kept for the cell being evaluated (cleared by run_affine_cell)
        key = (a, b)
        r = _SINCOS.get(key)
        if r is None:
            if len(_SINCOS) > 64:  # called outside run_affine_cell
                _SINCOS.clear()
            r = _SINCOS[key] = _sincos(a, b)
        sr, cr = r
        if self.is_sin:
            return sr, _trig_point(m, np.sin, _PIO2, _MPIO2), cr
        return cr, _trig_point(m, np.cos, 0.0, _PI), (-sr[1], -sr[0])


class _LinearizedInv(_Linearized):
    """_Linearized(_inv, None, _d_inv_of_range) with its rules written out (the same operations)."""

    def __init__(self):
        super().__init__(_inv, None, _d_inv_of_range)

    def _parts(self, a, b, m):
        # _nonzero_ok, _rd, _ru, _mag_lo and _mx written out (the same operations)
        if (a > 0 or b < 0) and abs(a) < _INF and abs(b) < _INF:
            lo, hi = 1.0 / b, 1.0 / a
            lo, hi = lo - (abs(lo) + _RT) * _RC, hi + (abs(hi) + _RT) * _RC
        else:
            lo = hi = _NAN
        if (m > 0 or m < 0) and abs(m) < _INF:
            t = 1.0 / m
            F = (t - (abs(t) + _RT) * _RC, t + (abs(t) + _RT) * _RC)
        else:
            F = (_NAN, _NAN)
        m0 = lo if lo >= 0 else (-hi if hi <= 0 else 0.0)
        m1 = -lo if (-lo > hi or -lo != -lo) else hi
        d0 = m0 * m0
        d0 = d0 - (abs(d0) + _RT) * _RC
        d0 = d0 if (d0 > 0.0 or d0 != d0) else 0.0
        d1 = m1 * m1
        return (lo, hi), F, (-(d1 + (abs(d1) + _RT) * _RC), -d0)  # _neg(_sq(nat))


_a_inv = _LinearizedInv()
#: id(node) -> (node, _a_inv(node)) for the cell run_affine_cell is evaluating
_INVERSES = {}


def _a_div(x, y):
    """``r = _a_mul(x, _a_inv(y))`` intersected with the quotient's interval:
    ``_node(r[0], r[1], r[2], _mx(r[3], dlo), _mn(r[4], dhi), r[5])``, written
    out: that second node's radius and rounded ends are r's (the same
    operations on the same floats), computed once."""
    # quotients by one node (a tape's x1 / d, x2 / d) share its reciprocal: a function of
    # the node's floats, kept for the cell being evaluated (cleared by run_affine_cell;
    # the node itself is kept with it, so its id is not reused meanwhile)
    r = _INVERSES.get(id(y))
    if r is None or r[0] is not y:
        if len(_INVERSES) > 64:  # called outside run_affine_cell
            _INVERSES.clear()
        r = _INVERSES[id(y)] = (y, _a_inv(y))
    c, v, e, nlo, nhi = _a_mul_parts(x, r[1])
    A = abs(v[0]) * _S + _TINY if (type(v) is list and len(v) == 1) else _absum(v)  # _absum(v)
    R = (A + e) * _S + _TINY
    lo = c - R
    lo = lo - (abs(lo) + _RT) * _RC
    hi = c + R
    hi = hi + (abs(hi) + _RT) * _RC
    lo1 = lo if (lo > nlo or lo != lo) else nlo  # r[3], r[4]
    hi1 = hi if (hi < nhi or hi != hi) else nhi
    a, b, c0, d0 = x[3], x[4], y[3], y[4]  # _div((a, b), (c0, d0)) written out
    if (c0 > 0 or d0 < 0) and abs(c0) < _INF and abs(d0) < _INF:
        dlo, dhi = _mul4(a / c0, a / d0, b / c0, b / d0)
    else:
        dlo = dhi = _NAN
    mlo = lo1 if (lo1 > dlo or lo1 != lo1) else dlo
    mhi = hi1 if (hi1 < dhi or hi1 != hi1) else dhi
    return (c, v, e, lo if (lo > mlo or lo != lo) else mlo, hi if (hi < mhi or hi != hi) else mhi, A, R)


_A_UNARY = {fo.neg: _a_neg, fo.twice: _a_twice, fo.sq: _a_sq, fo.inv: _a_inv,
            fo.sqrt: _Linearized(_sqrt, None, _d_sqrt_of_range), fo.sin: _LinearizedTrig(True),
            fo.cos: _LinearizedTrig(False)}
_A_BINARY = {fo.add: _a_add, fo.sub: _a_sub, fo.mul: _a_mul, fo.div: _a_div}


def _frame(lo, hi):
    """The noise symbol of a box variable: (mid, rad) as run_affine computes them."""
    mid = _mn(_mx(0.5 * lo + 0.5 * hi, lo), hi)
    return mid, _ru(_mx(hi - mid, mid - lo))


def _a_input(zlo, zhi, a, n):
    lo, hi = zlo[a], zhi[a]
    if a >= n:
        return _a_interval((lo, hi))
    if n == 1:  # _frame and _node written out
        t = 0.5 * lo + 0.5 * hi
        t = t if (t > lo or t != t) else lo
        mid = t if (t < hi or t != t) else hi
        p, q = hi - mid, mid - lo
        r = p if (p > q or p != p) else q
        return _node1(mid, (r + (abs(r) + _RT) * _RC) if hi > lo else 0.0, 0.0, lo, hi)
    mid, rad = _frame(lo, hi)
    v = [0.0] * n
    v[a] = rad if hi > lo else 0.0
    return _node(mid, v, 0.0, lo, hi)


class _OnRange:
    """An interval rule as an affine one: the node of the operands' ranges' image."""

    def __init__(self, rule):
        self.rule = rule

    def __call__(self, *xs):
        return _a_interval(self.rule(*[(x[3], x[4]) for x in xs]))


def _affine_program(tape):
    """``tape.ops`` for :func:`run_affine_cell`: ``(code, o, a, f)`` with the rule
    resolved and each constant's node made (nodes are tuples of floats, never
    changed); made once per tape (its memo)."""
    prog = tape.memo.get("affine_program")
    if prog is None:
        prog = []
        for kind, o, a, b in tape.ops:
            if kind == fo.K_BINARY:
                f = _A_BINARY.get(b)
                prog.append((0, o, a, f if f is not None else _OnRange(_BINARY[b])))
            elif kind == fo.K_UNARY:
                f = _A_UNARY.get(b)
                prog.append((1, o, a, f if f is not None else _OnRange(_UNARY[b])))
            elif kind == fo.K_IPOW:
                prog.append((1, o, a, _a_sq if b == 2 else _identity))
            elif kind in (fo.K_MULC, fo.K_DIVC):
                prog.append((2, o, a, (_a_mulc if kind == fo.K_MULC else _a_divc, b)))
            elif kind == fo.K_CONST:
                prog.append((3, o, a, _node(a, 0.0, 0.0, a, a)))
            elif kind == fo.K_IN:
                prog.append((4, o, a, None))
            elif kind == fo.K_OUT:
                prog.append((5, o, a, None))
            else:  # K_ASSIGN
                prog.append((1, o, a, _identity))
        tape.memo["affine_program"] = prog
    return prog


def run_affine_cell(tape, zlo, zhi, n):
    """``float_affine.run_affine`` for one cell (lists (n_in,) -> lists (n_out,)), ``n <= MAX_DIM``."""
    w = [None] * tape.nw
    ylo, yhi = [0.0] * tape.n_out, [0.0] * tape.n_out
    _SINCOS.clear()  # the library values of this cell only (see _LinearizedTrig)
    _INVERSES.clear()  # and its reciprocals (see _a_div)
    for code, o, a, f in _affine_program(tape):
        if code == 0:
            w[o] = f(w[a[0]], w[a[1]])
        elif code == 1:
            w[o] = f(w[a])
        elif code == 2:
            w[o] = f[0](w[a], f[1])
        elif code == 3:
            w[o] = f
        elif code == 4:
            w[o] = _a_input(zlo, zhi, a, n)
        else:
            ylo[o], yhi[o] = w[a][3], w[a][4]
    return ylo, yhi


# ---------------------------------------------------------------------------
# The value tape in plain floats: an upper bound of the attained values
# ---------------------------------------------------------------------------

# (2 x and 1 / x with the constant a 0-d array, see _zero_d: the same bits)
_FLOAT_UNARY = {fo.neg: np.negative, fo.twice: functools.partial(np.multiply, np.array(2.0)),
                fo.sq: lambda x: x * x, fo.fabs: np.abs, fo.inv: functools.partial(np.divide, np.array(1.0)),
                fo.sqrt: np.sqrt, fo.sin: np.sin, fo.cos: np.cos,
                fo.UNARY_RULES[ca.OP_SIGN]: np.sign}
_FLOAT_BINARY = {fo.add: np.add, fo.sub: np.subtract, fo.mul: np.multiply, fo.div: np.divide,
                 fo.BINARY_RULES[ca.OP_FMAX]: np.maximum, fo.BINARY_RULES[ca.OP_FMIN]: np.minimum}
#: every instruction with an interval rule here has a float rule (else float_objective gives None)
_FLOAT_RULES_COMPLETE = not (set(_UNARY) - set(_FLOAT_UNARY) or set(_BINARY) - set(_FLOAT_BINARY))


def _zero_d(x):
    """``x`` as a read-only 0-d float64 array: numpy operates on an array and a 0-d array
    faster than on an array and a Python float (no conversion per call), with the same bits."""
    a = np.array(x, dtype=float)
    a.setflags(write=False)
    return a


def _float_program(tape):
    """``tape.ops`` for :func:`float_objective`: ``(code, o, a, f)`` with the numpy
    function (or constant) resolved; made once per tape (its memo)."""
    prog = tape.memo.get("float_program")
    if prog is None:
        prog = []
        for kind, o, a, b in tape.ops:
            if kind == fo.K_BINARY:
                prog.append((0, o, a, _FLOAT_BINARY[b]))
            elif kind == fo.K_UNARY:
                prog.append((1, o, a, _FLOAT_UNARY[b]))
            elif kind == fo.K_MULC:
                prog.append((2, o, a, _zero_d(b)))
            elif kind == fo.K_DIVC:
                prog.append((3, o, a, _zero_d(b)))
            elif kind == fo.K_IN:
                prog.append((4, o, a, None))
            elif kind == fo.K_CONST:
                prog.append((5, o, a, _zero_d(a)))
            elif kind == fo.K_OUT:
                prog.append((6, o, a, None))
            elif kind == fo.K_IPOW and b == 2:
                prog.append((7, o, a, None))
            else:  # K_ASSIGN, K_IPOW 1
                prog.append((8, o, a, None))
        tape.memo["float_program"] = prog
    return prog


def float_objective(tape, P, plo, absolute):
    """The objective (max over the outputs, of ``|y|`` if ``absolute``) at points
    ``P`` (k, n) in plain float64 along ``tape``: (k,) or None if the tape has
    an instruction without a float rule here.

    Why it bounds the attained values: every instruction's interval rule
    (float_ops) contains the rounded-to-nearest value of its operation at any
    float operands inside its operand intervals (round-to-nearest is monotone,
    so ``RN(x + y) >= RN(lo_x + lo_y) > round_down(RN(lo_x + lo_y))``; the
    products and quotients of x, y lie between those of the corners; sin,
    cos and sqrt are numpy's own functions, within their 16-ulp widening and
    hulls; sign, fabs, fmax and fmin are monotone or exact). By induction over the tape, started at the point itself (and at
    ``plo``, inside each parameter's interval), each output's float value
    lies in its enclosure ``[lo, hi]`` at the point, so the attained value
    (``lo``, or ``max(lo, -hi)`` for ``|y|``) is at most the float objective.
    NaN where a float value is NaN (no bound known).
    """
    if not (_FLOAT_RULES_COMPLETE and supported(tape)):
        return None
    k = P.shape[0]
    w = [None] * tape.nw
    # parameters (and constants) as Python floats: numpy broadcasts them (one box dimension: P's
    # column is contiguous, taken as it is)
    Z = ([P[:, 0]] if P.shape[1] == 1 else list(P.T.copy())) + list(plo)
    outs = [0.0] * tape.n_out
    with np.errstate(all="ignore"):
        for code, o, a, f in _float_program(tape):
            if code == 0:
                w[o] = f(w[a[0]], w[a[1]])
            elif code == 1:
                w[o] = f(w[a])
            elif code == 2:
                w[o] = w[a] * f
            elif code == 3:
                w[o] = w[a] / f
            elif code == 4:
                w[o] = Z[a]
            elif code == 5:
                w[o] = f
            elif code == 6:
                outs[o] = w[a]
            elif code == 7:
                w[o] = w[a] * w[a]
            else:  # K_ASSIGN, K_IPOW 1
                w[o] = w[a]
        g = None
        for y in outs:  # np.maximum propagates NaN: a NaN row gives NaN
            y = np.abs(y) if absolute else y
            g = y if g is None else np.maximum(g, y)
        if type(g) is np.ndarray and g.shape == (k,) and g.dtype == np.float64:
            return g
        return np.broadcast_to(np.asarray(g, dtype=float), (k,))


# ---------------------------------------------------------------------------
# A batch of cells (float_tape.evaluate_cells)
# ---------------------------------------------------------------------------


def usable(kern, n, centred, affine):
    """Whether :func:`evaluate_small` computes ``evaluate_cells`` for this kernel and options
    (memoized on its value tape)."""
    key = ("scalar_usable", n, bool(centred), affine)
    ok = kern.val.memo.get(key)
    if ok is None:
        if n > MAX_DIM or not supported(kern.val):
            ok = False
        elif centred and kern.smooth:
            # (the values-only affine centred form, affine=True, takes the array path)
            ok = affine is not True and supported(kern.full)
        else:
            ok = True
        kern.val.memo[key] = ok
    return ok


class _Cell:
    """The tapes' values on one cell (shared by the items of the batch on it)."""

    __slots__ = ("c", "act", "yclo", "ychi", "Flo", "Fhi")

    def __init__(self, kern, lo, hi, plo, phi, n, centred, affine):
        c = []
        for a, b in zip(lo, hi):  # _mn(_mx(0.5 * (a + b), a), b) written out
            t = 0.5 * (a + b)
            t = t if (t > a or t != t) else a
            c.append(t if (t < b or t != t) else b)
        self.c = c
        self.act = [b - a > 0 for a, b in zip(lo, hi)]
        self.yclo, self.ychi = run_interval(kern.val, c + plo, c + phi)
        if centred and affine == "full":
            self.Flo, self.Fhi = run_affine_cell(kern.full, lo + plo, hi + phi, n)
        elif centred:
            self.Flo, self.Fhi = run_interval(kern.full, lo + plo, hi + phi)
        else:
            self.Flo, self.Fhi = run_interval(kern.val, lo + plo, hi + phi)


def _mean_value_row(Flo, Fhi, fc, nat, lo, hi, c, active, row, ms, score):
    """float_tape._mean_value for one cell and output row: ``(blo, bhi, score, Jlo,
    Jhi, good)`` (what does not depend on the item's sign; :func:`_signs` the rest)."""
    n = len(lo)
    nlo, nhi = nat
    base = ms + row * n
    Jlo, Jhi = Flo[base:base + n], Fhi[base:base + n]
    ok = _isfinite(nlo) and _isfinite(nhi)
    jok = all(map(_isfinite, Jlo)) and all(map(_isfinite, Jhi))  # every end finite
    slo, shi = fc
    for i in range(n):
        if active[i]:
            # _add((slo, shi), _mul((Jlo[i], Jhi[i]), (_rd(lo[i] - c[i]), _ru(hi[i] - c[i])))) written out
            d0, d1, a, b = lo[i] - c[i], hi[i] - c[i], Jlo[i], Jhi[i]
            d0 = d0 - (abs(d0) + _RT) * _RC
            d1 = d1 + (abs(d1) + _RT) * _RC
            plo, phi = _mul4(a * d0, a * d1, b * d0, b * d1)
            slo, shi = slo + plo, shi + phi
            slo = slo - (abs(slo) + _RT) * _RC
            shi = shi + (abs(shi) + _RT) * _RC
    if jok and _isfinite(slo) and _isfinite(shi):
        blo, bhi = _mx(nlo, slo), _mn(nhi, shi)
    else:
        blo, bhi = nlo, nhi
    good = jok and ok
    if good:
        score = [_mx(abs(jl), abs(jh)) * (b - a) if t else 0.0 for jl, jh, a, b, t in zip(Jlo, Jhi, lo, hi, active)]
    return blo, bhi, score, Jlo, Jhi, good


def _signs(Jlo, Jhi, active, s, good):
    """The (inc, dec, flat) lists of float_tape._mean_value for the sign ``s`` of an item."""
    n = len(Jlo)
    inc, dec, flat = [False] * n, [False] * n, [False] * n
    if good:
        pos = s > 0
        for i in range(n):
            if active[i]:
                jl, jh = Jlo[i], Jhi[i]
                # (s J)_lo > 0, (s J)_hi < 0: -jh > 0 is jh < 0 and -jl < 0 is jl > 0 (NaN: False both ways)
                if pos:
                    inc[i], dec[i] = jl > 0, jh < 0
                else:
                    inc[i], dec[i] = jh < 0, jl > 0
                flat[i] = jl == 0 and jh == 0
    return inc, dec, flat


def _row_part(kern, cell, lo, hi, r, centred, ms):
    """What the items of one cell and output row share: ``(blo, bhi, score, Jlo, Jhi, good)``."""
    jmask, pmask, pmask_full = _masks(kern)
    act = cell.act
    nlo, nhi = cell.Flo[r], cell.Fhi[r]
    ok = _isfinite(nlo) and _isfinite(nhi)
    pm = pmask_full[r] if ok else pmask[r]
    pmj = [p and q for p, q in zip(pm, act)]
    if not any(pmj):
        pmj = [p and q for p, q in zip(jmask[r], act)]
    score = [b - a if p else 0.0 for a, b, p in zip(lo, hi, pmj)]
    if not centred:
        blo, bhi, Jlo, Jhi, good = nlo, nhi, None, None, False
    else:
        blo, bhi, score, Jlo, Jhi, good = _mean_value_row(cell.Flo, cell.Fhi, (cell.yclo[r], cell.ychi[r]),
                                                          (nlo, nhi), lo, hi, cell.c, act, r, ms, score)
    return (blo if ok else -_INF), (bhi if ok else _INF), score, Jlo, Jhi, good


def _masks(kern):
    """The kernel's masks as lists of bools (made once, kept on its value tape)."""
    m = kern.val.memo.get("scalar_masks")
    if m is None:
        m = kern.val.memo["scalar_masks"] = (kern.jmask.tolist(), kern.pmask.tolist(), kern.pmask_full.tolist())
    return m


def small_items(kern, L, H, rows, signs, centred, plo, phi, affine="full"):
    """The items of :func:`evaluate_small` as Python lists (no numpy): the same values.

    Parameters
    ----------
    kern : float_tape.Kernel
        With :func:`usable` true for these options.
    L, H : list of list of float
        (k, n) cells.
    rows, signs : list
        (k,) output row into ``kern.sel`` (int) and sign (+1.0 / -1.0) of each item.
    centred : bool
    plo, phi : list of float
        The fixed parameters' intervals.
    affine : {"full", False}
        ``FloatFunction.affine``.

    Returns
    -------
    list of tuple
        (k,) ``(blo, bhi, ub, c, yclo, ychi, score, inc, dec, flat)`` per item
        (floats; ``c`` (n,), ``yclo``, ``ychi`` (ms,) lists shared by the items on
        one cell; ``score`` (n,) floats; ``inc``, ``dec``, ``flat`` (n,) bools).
    """
    n = len(L[0])
    ms = len(kern.sel)
    centred = centred and kern.smooth
    cells, parts = {}, {}
    no = [False] * n
    items = []
    for lj, hj, r, s in zip(L, H, rows, signs):
        # cells equal as floats share their evaluation (and their rows' parts: what
        # tells +0.0 from -0.0 among the bounds' operations is rounded away)
        key = (tuple(lj), tuple(hj))
        cell = cells.get(key)
        if cell is None:
            cell = cells[key] = _Cell(kern, lj, hj, plo, phi, n, centred, affine)
        part = parts.get((key, r))
        if part is None:
            part = parts[(key, r)] = _row_part(kern, cell, lj, hj, r, centred, ms)
        blo, bhi, score, Jlo, Jhi, good = part
        inc, dec, flat = _signs(Jlo, Jhi, cell.act, s, good) if centred else (no, no, no)
        # (score is shared by the items of a row: read only downstream)
        items.append((blo, bhi, bhi if s > 0 else -blo, cell.c, cell.yclo, cell.ychi, score, inc, dec, flat))
    return items


def evaluate_small(kern, lo, hi, comp_k, comp_s, centred, plo, phi, affine="full"):
    """``float_tape.evaluate_cells`` on a small batch, the same bits.

    Parameters
    ----------
    kern : float_tape.Kernel
        With :func:`usable` true for these options.
    lo, hi : (k, n) arrays
    comp_k, comp_s : (k,) arrays
        Output row into ``kern.sel`` and sign of each item.
    centred : bool
    plo, phi : list of float
        The fixed parameters' intervals.
    affine : {"full", False}
        ``FloatFunction.affine``.

    Returns
    -------
    tuple
        ``(blo, bhi, ub, c, clo, chi, score, inc, dec, flat)`` as numpy arrays
        (the fields of ``float_tape.CellBounds``): items on the same cell share
        one evaluation of the tapes (:func:`small_items`).
    """
    k, n = lo.shape
    ms = len(kern.sel)
    items = small_items(kern, lo.tolist(), hi.tolist(), comp_k.tolist(), comp_s.tolist(), centred, plo, phi,
                        affine)
    flo = [[blo, bhi, ub] + c + yclo + ychi + score for blo, bhi, ub, c, yclo, ychi, score, _, _, _ in items]
    bools = [inc + dec + flat for *_, inc, dec, flat in items]
    # one array per type; the fields are its column blocks (read only downstream)
    F = np.array(flo, dtype=float).reshape(k, 3 + 2 * n + 2 * ms)
    B = np.array(bools, dtype=bool).reshape(k, 3 * n)
    c0, s0 = 3 + n + 2 * ms, 3 + n
    return (F[:, 0], F[:, 1], F[:, 2], F[:, 3:3 + n], F[:, s0:s0 + ms], F[:, s0 + ms:c0], F[:, c0:],
            B[:, :n], B[:, n:2 * n], B[:, 2 * n:])


def point_value(a, b, absolute):
    """The value certainly attained at a point whose one output is enclosed in
    ``[a, b]`` (floats): ``max(a, -b)`` for ``|y|`` (``np.maximum``'s rule: the
    second operand on a tie), else ``a``; -inf unless both are finite."""
    if not (_isfinite(a) and _isfinite(b)):
        return -_INF
    if absolute:
        return a if a > -b else -b
    return a


def few_cells(lo, hi):
    """Whether the (k, n) arrays ``lo``, ``hi`` hold at most :data:`SMALL_CELLS` distinct
    cells (distinct as bytes: -0.0 is not 0.0)."""
    k = lo.shape[0]
    if k <= SMALL_CELLS:
        return True
    return len({(a.tobytes(), b.tobytes()) for a, b in zip(lo, hi)}) <= SMALL_CELLS
