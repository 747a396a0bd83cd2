"""Compilation of CasADi SX graphs to tapes, and their batch evaluation.

Part of :mod:`dracon.verify.certify.float_engine` (soundness argument in its docstring):
:class:`Tape` (an SX algorithm as a list of interval instructions),
:class:`FloatFunction` (a function prepared for vectorized interval
evaluation, with cached value and value+Jacobian tapes) and
:func:`evaluate_cells`, the natural / mean-value enclosure of a batch of cells
that the branch and bound of :mod:`dracon.verify.certify.float_bb` is built on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import casadi as ca
import numpy as np

from dracon.verify.certify import float_ops as fo
from dracon.verify.certify import float_scalar
from dracon.verify.certify.float_affine import run_affine
from dracon.verify.certify.results import UnsupportedOperationError
from dracon.verify.certify.sxgraph import labels, prepare_expr, prepare_function, select_outputs
from dracon.verify.certify.tape import CONST, IN, OUT, compile_sx
from dracon.verify.certify.float_ops import (
    K_ASSIGN,
    K_BINARY,
    BINARY_RULES,
    K_CONST,
    K_DIVC,
    K_IN,
    INF,
    K_IPOW,
    K_MULC,
    OP_NAMES,
    K_OUT,
    K_UNARY,
    UNARY_RULES,
    SUPPORTED,
    add,
    divc,
    round_down,
    ipow,
    mul,
    mulc,
    round_up,
    check_constants,
    check_fpu,
)

__all__ = ["FloatFunction", "FAST_RULES"]


# ---------------------------------------------------------------------------
# Tape
# ---------------------------------------------------------------------------


def _lower(ins, k, name):
    """One shared-tape instruction as a float interval instruction."""
    if ins.kind == IN:
        return (K_IN, ins.out, ins.a, None)
    if ins.kind == OUT:
        return (K_OUT, ins.out, ins.a, None)
    if ins.kind == CONST:
        return (K_CONST, ins.out, ins.value, None)
    op, o, a, b = ins.op, ins.out, ins.a, ins.b
    if op == ca.OP_ASSIGN:
        return (K_ASSIGN, o, a, None)
    if op in (ca.OP_POW, ca.OP_CONSTPOW):
        e = ins.const_b
        if e is None or not math.isfinite(e) or not e.is_integer() or abs(e) > 1024:
            raise UnsupportedOperationError(
                f"{OP_NAMES[op]} with a non-constant or non-integer exponent "
                f"(instruction {k} of {name!r}) is not supported"
            )
        return (K_IPOW, o, a, int(e))
    if op == ca.OP_MUL and (ins.const_a is not None or ins.const_b is not None):
        if ins.const_a is not None and ins.const_b is not None:
            return (K_BINARY, o, (a, b), mul)
        if ins.const_a is not None:
            return (K_MULC, o, b, ins.const_a)
        return (K_MULC, o, a, ins.const_b)
    if op == ca.OP_DIV and ins.const_b is not None and ins.const_a is None:
        return (K_DIVC, o, a, ins.const_b)
    if op in UNARY_RULES:
        return (K_UNARY, o, a, UNARY_RULES[op])
    if op in BINARY_RULES:
        return (K_BINARY, o, (a, b), BINARY_RULES[op])
    raise UnsupportedOperationError(
        f"CasADi operation {OP_NAMES.get(op, op)} (instruction {k} of "
        f"{name!r}) has no vectorized interval enclosure; supported: " + ", ".join(SUPPORTED)
    )


class Tape:
    """A compiled SX algorithm lowered to float interval instructions.

    The graph is read by the shared compiler
    (:func:`dracon.verify.certify.tape.compile_sx`); here each of its steps
    becomes a ``(kind, out, a, b)`` instruction of this arithmetic.
    ``run(zlo, zhi)`` takes (n_in, k) arrays and returns (n_out, k) arrays
    ``lo``, ``hi``; structural zeros of the outputs are exactly 0.
    """

    def __init__(self, fun, out_pos, n_out):
        tape = compile_sx(fun, out_pos, n_out)
        self.n_in, self.n_out, self.nw = tape.n_in, n_out, tape.n_work
        self.out_pdep = list(tape.out_pdep)
        self.jumps = tape.jumps
        self.ops = [_lower(ins, k, tape.name) for k, ins in enumerate(tape.code)]
        #: CasADi op code of each instruction (-1 for inputs, outputs, constants):
        #: what :mod:`dracon.verify.certify.diagnose` names when a node blows up
        self.codes = [ins.op for ins in tape.code]
        #: what evaluators derive from the instructions once per tape (the
        #: affine evaluators' constants and schedules), keyed by their name
        self.memo = {}


    def run(self, zlo, zhi):
        """(n_out, k) enclosures ``lo``, ``hi`` from (n_in, k) input arrays.

        A few rules are replaced by :data:`FAST_RULES` (the same bits; one
        errstate for the whole tape instead of one per rule, and the points
        of a degenerate interval passed as one array computed once).
        """
        k = zlo.shape[1]
        w = [None] * self.nw
        ylo = np.zeros((self.n_out, k))
        yhi = np.zeros((self.n_out, k))
        fast = FAST_RULES
        with np.errstate(all="ignore"):
            for kind, o, a, b in self.ops:
                if kind == K_BINARY:
                    w[o] = fast.get(b, b)(w[a[0]], w[a[1]])
                elif kind == K_UNARY:
                    w[o] = fast.get(b, b)(w[a])
                elif kind == K_MULC:
                    w[o] = mulc(w[a], b)
                elif kind == K_IN:
                    if zhi is zlo:
                        t = zlo[a]
                        w[o] = (t, t)
                    else:
                        w[o] = (zlo[a], zhi[a])
                elif kind == K_CONST:
                    w[o] = (a, a)
                elif kind == K_OUT:
                    ylo[o], yhi[o] = w[a]
                elif kind == K_DIVC:
                    w[o] = divc(w[a], b)
                elif kind == K_IPOW:
                    w[o] = ipow(w[a], b)
                else:  # K_ASSIGN
                    w[o] = w[a]
        return ylo, yhi


# ---------------------------------------------------------------------------
# Faster forms of some interval rules of float_ops for Tape.run (inside its
# errstate): the same float operations on the same operands, so the same
# bits, with fewer numpy calls. An interval whose two ends are the same array
# object (a point: eval_points passes one array for both) is computed once.
# ---------------------------------------------------------------------------

_CL0, _GL0 = np.array(2.0**-48), np.array(1e-300)  # float_ops._dnl / _upl
_ENL0, _TWOPI0, _TRIG_MAX0 = np.array(1e-9), np.array(2 * math.pi), np.array(2.0**20)
check_constants(__name__, [(_CL0, "0x1p-48"), (_GL0, "0x1.56e1fc2f8f359p-997"), (_ENL0, "0x1.12e0be826d695p-30"),
                           (_TRIG_MAX0, "0x1p20")])
_SIN_CRIT = np.array([[math.pi / 2], [-math.pi / 2]])  # float_ops.sin's (pmax, pmin)
_COS_CRIT = np.array([[0.0], [math.pi]])


def _trig_fast(x, fn, crit):
    """float_ops._trig: both critical-point tests in one pass over (2, k) arrays."""
    a, b = x
    a = np.asarray(a, dtype=float)
    same = b is a
    b = a if same else np.asarray(b, dtype=float)
    fa = fn(a)
    if same:
        t = np.abs(fa) * _CL0 + _GL0
        lo, hi = fa - t, fa + t
        aa = ab = np.abs(a)
        g = _ENL0 * (1.0 + aa)
        ea, eb = a - g, a + g
    else:
        fb = fn(b)
        mlo, mhi = np.minimum(fa, fb), np.maximum(fa, fb)
        lo = mlo - (np.abs(mlo) * _CL0 + _GL0)
        hi = mhi + (np.abs(mhi) * _CL0 + _GL0)
        aa, ab = np.abs(a), np.abs(b)
        ea = a - _ENL0 * (1.0 + aa)
        eb = b + _ENL0 * (1.0 + ab)
    has = np.ceil((ea - crit) / _TWOPI0) <= np.floor((eb - crit) / _TWOPI0)  # rows: max, min
    d = b - a
    full = ~((d < _TWOPI0) & (aa <= _TRIG_MAX0) & (ab <= _TRIG_MAX0))
    hi = np.where(has[0] | full, 1.0, np.minimum(hi, 1.0))
    lo = np.where(has[1] | full, -1.0, np.maximum(lo, -1.0))
    p = (a - a) + d if same else (a - a) + (b - b)  # b - b is a - a = d when same
    return lo + p, hi + p


def _sin_fast(x):
    return _trig_fast(x, np.sin, _SIN_CRIT)


def _cos_fast(x):
    return _trig_fast(x, np.cos, _COS_CRIT)


def _same_twice(x):
    """float_ops.twice (exact): a point stays one array."""
    if x[1] is x[0]:
        t = 2.0 * x[0]
        return t, t
    return 2.0 * x[0], 2.0 * x[1]


def _same_neg(x):
    """float_ops.neg (exact): a point stays one array."""
    if x[1] is x[0]:
        t = -x[0]
        return t, t
    return -x[1], -x[0]


def _div_fast(x, y):
    """float_ops.div without its errstate (Tape.run has one)."""
    a, b = x
    c, d = y
    ok = ((c > 0) | (d < 0)) & (np.abs(c) < INF) & (np.abs(d) < INF)
    q1, q2, q3, q4 = a / c, a / d, b / c, b / d
    lo = np.minimum(np.minimum(q1, q2), np.minimum(q3, q4))
    hi = np.maximum(np.maximum(q1, q2), np.maximum(q3, q4))
    return np.where(ok, round_down(lo), math.nan), np.where(ok, round_up(hi), math.nan)


#: float_ops rule -> its faster form in Tape.run (the same bits; tests/test_float_small.py)
FAST_RULES = {fo.sin: _sin_fast, fo.cos: _cos_fast, fo.twice: _same_twice, fo.neg: _same_neg,
               fo.div: _div_fast}


@dataclass
class Kernel:
    """Tapes for a selection of outputs."""

    sel: tuple
    val: Tape  # z -> y[sel]
    full: Tape  # z -> [y[sel], J (len(sel) x n, row-major)]
    jmask: np.ndarray  # (len(sel), n) bool: structurally nonzero J entries
    pmask: np.ndarray  # (len(sel), n) bool: inputs of domain-restricted operands (values)
    pmask_full: np.ndarray  # (len(sel), n) same for the value + Jacobian row
    smooth: bool


# ---------------------------------------------------------------------------
# FloatFunction
# ---------------------------------------------------------------------------


def float_bounds(v):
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
        lo = math.nextafter(f, -INF)
    elif Fraction(f) < v:
        hi = math.nextafter(f, INF)
    return lo, hi


def _nearest(v):
    """Nearest double of an exactly given number (see :func:`float_bounds`)."""
    if isinstance(v, str):
        return float(Fraction(v.strip()))
    return float(v)


_labels = labels  # shared with the other engine (verify/sxgraph.py)


def _flat_values(vals, size):
    """[(value as given, (lo, hi))] for ``size`` values (2-D: column-major)."""
    arr = np.asarray(vals, dtype=object)
    if arr.ndim == 2:
        arr = arr.flatten(order="F")
    arr = arr.reshape(-1)
    if arr.size != size:
        raise ValueError(f"expected {size} values, got {arr.size}")
    return [(v, float_bounds(v)) for v in arr]


class FloatFunction:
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
        #: affine arithmetic (float_affine) in the centred form: "full" runs the
        #: value+Jacobian tape in it, True only intersects the values with
        #: it, False is plain interval arithmetic
        self.affine = "full"
        f0 = ca.Function("val", [self._z], [self._y])
        self.smooth = not Tape(f0, lambda i, nz: f0.sparsity_out(0).row()[nz], self.m).jumps

    @classmethod
    def from_expr(cls, expr, x, p=None, p_values=None, labels=None):
        """Build from an SX expression (as ``ArbFunction.from_expr``).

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
        FloatFunction
        """
        return cls(None, _internal=prepare_expr(expr, x, p, p_values, labels, _flat_values))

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
        FloatFunction
        """
        return cls(None, _internal=prepare_function(f, vary, fixed, _flat_values))

    # -- compilation -------------------------------------------------------

    def index(self, label):
        """Flat output index of ``label``."""
        return self.labels.index(label)

    def kernel(self, sel):
        """Compiled value and value+Jacobian tapes for outputs ``sel`` (cached)."""
        kern = self._kernels.get(sel) if type(sel) is tuple else None  # (a tuple of ints: its own key)
        if kern is not None:
            return kern
        sel = tuple(int(s) for s in sel)
        if sel in self._kernels:
            return self._kernels[sel]
        for s in sel:
            if not 0 <= s < self.m:
                raise IndexError(f"output index {s} out of range (m = {self.m})")
        ys = ca.vertcat(*[self._y[s] for s in sel])
        ms, n = len(sel), self.n
        val_f = self.value_function(sel)
        rows_v = val_f.sparsity_out(0).row()
        val = Tape(val_f, lambda i, nz: rows_v[nz], ms)
        J = ca.jacobian(ys, self._x)
        full_f = ca.Function("full", [self._z], ca.cse([ys, J]))
        rows_y = full_f.sparsity_out(0).row()
        spJ = full_f.sparsity_out(1)
        rJ, cJ = spJ.row(), spJ.get_col()

        def pos(i, nz):
            return rows_y[nz] if i == 0 else ms + rJ[nz] * n + cJ[nz]

        full = Tape(full_f, pos, ms + ms * n)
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
        kern = Kernel(sel, val, full, jmask, pmask, pmask_full, not val.jumps)
        self._kernels[sel] = kern
        return kern

    def value_function(self, sel):
        """The SX function of outputs ``sel`` whose algorithm the value tape
        of :meth:`kernel` runs (instruction k of the tape is instruction k of
        this function: ``instructions_sx()`` names its nodes)."""
        ys = ca.vertcat(*[self._y[int(s)] for s in sel])
        # CasADi does not merge repeated subexpressions (e.g. the same
        # sin(q_1) built twice); cse() does, without changing any value
        return ca.Function("val", [self._z], [ca.cse(ys)])

    # -- evaluation --------------------------------------------------------

    def param_list(self):
        """The fixed parameters' intervals as two lists of floats (lo, hi)."""
        return self._plo.ravel().tolist(), self._phi.ravel().tolist()

    def input_arrays(self, xlo, xhi):
        """(n + n_params, k) tape input arrays (lo, hi) from (n, k) box arrays."""
        return self._z_arrays(xlo, xhi)

    def _z_arrays(self, xlo, xhi):
        """(n + n_params, k) input arrays from (n, k) box arrays."""
        k = xlo.shape[1]
        if self.n_params == 0:
            return xlo, xhi
        return (
            np.vstack([xlo, np.broadcast_to(self._plo, (self.n_params, k))]),
            np.vstack([xhi, np.broadcast_to(self._phi, (self.n_params, k))]),
        )

    def graph(self):
        """``(y, x, p, p_values)`` the function was built from (``p`` and
        ``p_values`` None without parameters): what a second arithmetic
        needs to evaluate the same graph."""
        if self.n_params:
            return self._y, self._x, self._p, self._pexact
        return self._y, self._x, None, None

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
        sel = select_outputs(self, output)
        X = np.atleast_2d(np.asarray(X, dtype=float))
        check_fpu()
        Xt = X.T.copy()  # one array for both ends: the tape's fast rules see a point
        zlo, zhi = self._z_arrays(Xt, Xt)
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
        sel = select_outputs(self, output)
        single = np.ndim(lo) == 1
        lo = np.atleast_2d(np.asarray(lo, dtype=float))
        hi = np.atleast_2d(np.asarray(hi, dtype=float))
        if lo.shape != hi.shape or lo.shape[1] != self.n or np.any(lo > hi):
            raise ValueError(f"need lo <= hi of shape (k, {self.n})")
        kern = self.kernel(sel)
        ms = len(sel)
        comp_k = np.repeat(np.arange(ms), lo.shape[0])
        cl, ch = np.tile(lo, (ms, 1)), np.tile(hi, (ms, 1))
        ev = evaluate_cells(self, kern, cl, ch, comp_k, np.ones(comp_k.size), method == "centred")
        L = ev.blo.reshape(ms, -1).T
        U = ev.bhi.reshape(ms, -1).T
        return (L[0], U[0]) if single else (L, U)

    def eval_float(self, x):
        """CasADi's float value of ``y`` at the (n,) point ``x`` (parameters at
        their nearest doubles).

        Evaluated through a CasADi function buffer (the same virtual machine
        as a call, without the conversion of the arguments: ~1 us instead of
        ~25 us, which is most of the witness re-check of a short search).
        """
        x = np.asarray(x, dtype=float).reshape(self.n)
        buf = self.__dict__.get("_fbuf")
        if buf is None:
            buf = self._fbuf = _FloatBuffer(self._ffun, self.n, self._pfloat, self.m)
        return buf(x)

    def __getstate__(self):
        state = self.__dict__.copy()
        state.pop("_fbuf", None)  # a CasADi buffer does not pickle; made again on use
        return state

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


class _FloatBuffer:
    """A CasADi function buffer for ``f(x, p)`` with ``p`` fixed: ``buf(x)`` -> (m,) copy."""

    def __init__(self, f, n, pfloat, m):
        self.x, self.p, self.y = np.zeros(n), np.array(pfloat, dtype=float), np.zeros(m)
        self.buf, self.run = f.buffer()
        self.buf.set_arg(0, memoryview(self.x))
        self.buf.set_arg(1, memoryview(self.p))
        self.buf.set_res(0, memoryview(self.y))

    def __call__(self, x):
        self.x[:] = x
        self.run()
        return self.y.copy()


def _or_all(xs):
    acc = 0
    for x in xs:
        acc |= x
    return acc


# ---------------------------------------------------------------------------
# Batch of cells
# ---------------------------------------------------------------------------


@dataclass
class CellBounds:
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


def evaluate_cells(fun, kern, lo, hi, comp_k, comp_s, centred=True):
    """Enclose output ``comp_k[j]`` (times sign ``comp_s[j]``) on cell j.

    Parameters
    ----------
    lo, hi : (k, n) arrays
    comp_k : (k,) int array of rows into ``kern.sel``
    comp_s : (k,) array of +1 / -1
    """
    check_fpu()
    k, n = lo.shape
    aff = getattr(fun, "affine", False)
    params = getattr(fun, "param_list", None)
    if (params is not None and k <= 2 * float_scalar.SMALL_CELLS and float_scalar.few_cells(lo, hi)
            and float_scalar.usable(kern, n, centred, aff)):
        # a round or two of a search: the same rules in Python floats, the same bits
        plo, phi = params()
        return CellBounds(*float_scalar.evaluate_small(kern, lo, hi, comp_k, comp_s, centred, plo, phi, aff))
    ar = np.arange(k)
    c = np.minimum(np.maximum(0.5 * (lo + hi), lo), hi)
    zlo, zhi = fun._z_arrays(c.T.copy(), c.T.copy())
    yclo, ychi = kern.val.run(zlo, zhi)  # (ms, k) enclosures at the centres
    fclo, fchi = yclo[comp_k, ar], ychi[comp_k, ar]
    centred = centred and kern.smooth
    zlo, zhi = fun._z_arrays(lo.T.copy(), hi.T.copy())
    if centred and aff == "full":
        # every node (values and Jacobian entries) in affine arithmetic
        # intersected with the interval rule (float_affine)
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
        blo, bhi, inc, dec, flat, score = _mean_value(
            kern, (Flo, Fhi), (fclo, fchi), (nlo, nhi), lo, hi, c, comp_k, comp_s, score, aff is True, (zlo, zhi))
    blo = np.where(ok, blo, -INF)
    bhi = np.where(ok, bhi, INF)
    ub = np.where(comp_s > 0, bhi, -blo)
    return CellBounds(blo, bhi, ub, c, yclo.T, ychi.T, score, inc, dec, flat)


def _mean_value(kern, F, fc, nat, lo, hi, c, comp_k, comp_s, score, affine_values, z):
    """The mean-value form f(c) + J(X) (X - c) intersected with the natural
    enclosure, the certain signs of s * J (monotonicity data) and the
    derivative-weighted bisection score; optionally the affine enclosure of
    the values intersected too (``affine_values``)."""
    Flo, Fhi = F
    nlo, nhi = nat
    k, n = lo.shape
    ms, ar = len(kern.sel), np.arange(k)
    width = hi - lo
    active = width > 0
    ok = np.isfinite(nlo) & np.isfinite(nhi)
    rows = ms + comp_k[:, None] * n + np.arange(n)[None, :]  # (k, n)
    Jlo = Flo[rows, ar[:, None]]
    Jhi = Fhi[rows, ar[:, None]]
    with np.errstate(all="ignore"):
        jok = np.all(np.isfinite(Jlo) & np.isfinite(Jhi), axis=1)
        dlo = np.where(active, round_down(lo - c), 0.0)
        dhi = np.where(active, round_up(hi - c), 0.0)
        plo, phi = mul((Jlo, Jhi), (dlo, dhi))
        plo = np.where(active, plo, 0.0)
        phi = np.where(active, phi, 0.0)
        slo, shi = fc
        for i in range(n):
            # Only the cells active in dimension i take its term: adding a 0 still rounds
            # outward, and a cell's bounds must not depend on what else is in its batch
            # (the split of a batch across workers would change them).
            if np.any(active[:, i]):
                tlo, thi = add((slo, shi), (plo[:, i], phi[:, i]))
                slo = np.where(active[:, i], tlo, slo)
                shi = np.where(active[:, i], thi, shi)
    mv = jok & np.isfinite(slo) & np.isfinite(shi)
    blo = np.where(mv, np.maximum(nlo, slo), nlo)
    bhi = np.where(mv, np.minimum(nhi, shi), nhi)
    if affine_values:
        # affine-arithmetic enclosure (float_affine), intersected where finite
        Alo, Ahi = run_affine(kern.val, z[0], z[1], n)
        alo, ahi = Alo[comp_k, ar], Ahi[comp_k, ar]
        af = np.isfinite(alo) & np.isfinite(ahi)
        blo = np.where(af, np.maximum(blo, alo), blo)
        bhi = np.where(af, np.minimum(bhi, ahi), bhi)
    s = comp_s[:, None]
    sJlo = np.where(s > 0, Jlo, -Jhi)
    sJhi = np.where(s > 0, Jhi, -Jlo)
    good = (jok & ok)[:, None] & active
    inc = good & (sJlo > 0)
    dec = good & (sJhi < 0)
    flat = good & (Jlo == 0) & (Jhi == 0)
    mag = np.maximum(np.abs(Jlo), np.abs(Jhi))
    score = np.where((jok & ok)[:, None], np.where(active, mag * width, 0.0), score)
    return blo, bhi, inc, dec, flat, score
