"""Compiling CasADi SX graphs into arb tapes; :class:`ArbFunction`.

Part of :mod:`dracon.verify.certify.arb_engine`. ``_compile`` turns the algorithm of
an SX ``casadi.Function`` into a ``_Tape``: a list of ``(op, out, a, b)``
tuples plus two generated Python evaluators, one on arb balls (kernels of
:mod:`dracon.verify.certify.arb_ops`) and one on first-order Taylor forms
(:mod:`dracon.verify.certify.arb_taylor`). :class:`ArbFunction` wraps a
CasADi function (box variables, fixed parameters, output labels) and
caches a compiled ``_Kernel`` (values, and values + Jacobian) per selection
of outputs; its :meth:`~ArbFunction.enclose` bounds outputs on a box
with :mod:`dracon.verify.certify.arb_cell`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from flint import arb

from dracon.verify.certify.arb_taylor import AFFINE_TEMPLATES, AFFINE_NAMESPACE
from dracon.verify.certify.sxgraph import check_box, labels, prepare_expr, prepare_function, select_outputs
from dracon.verify.certify.results import UnsupportedOperationError
from dracon.verify.certify.tape import CONST, IN, OUT, compile_sx
from dracon.verify.certify.arb_cell import cell_bounds
from dracon.verify.certify.arb_ops import (
    NAMESPACE,
    OP_NAMES,
    OPS,
    ZERO,
    ipow,
    nearest_float,
    sq,
    to_arb,
)

__all__ = ["ArbFunction"]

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

    def affine(self, X, R, K=None):
        """Evaluate on first-order Taylor forms.

        Parameters
        ----------
        X : list of tuple
            (n_in,) input nodes ``(ball, arb_mat (1, d) or None)``.
        R : flint.arb_mat
            (d, 1) balls ``0 +/- r_i``.
        K : list of int, optional
            One-element counter; the kinks met (fabs / fmin / fmax whose
            argument straddles its kink) are added to ``K[0]``.

        Returns
        -------
        list of tuple
            (n_out,) output nodes.
        """
        return self.afn(X, R, [0] if K is None else K)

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
                w[o] = sq(w[a])
            elif op == _IPOW:
                w[o] = ipow(w[a], b)
            else:
                arity, _, f, _ = OPS[op]
                w[o] = f(w[a]) if arity == 1 else f(w[a], w[b])
        return y


def _compile(fun, out_pos, n_out):
    """Compile an SX ``casadi.Function`` with one dense column input.

    The graph is read by the shared compiler
    (:func:`dracon.verify.certify.tape.compile_sx`); each step is lowered
    to an arb instruction and a line of each generated evaluator.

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
    tape = compile_sx(fun, out_pos, n_out)
    ops, consts, lines, alines = [], [], [], []
    for k, ins in enumerate(tape.code):
        op, line, aline = _lower(ins, k, tape.name, consts)
        ops.append(op)
        lines.append(line)
        alines.append(aline)
    # The generated source contains only integer indices and fixed helper
    # names; no string from a model or a user reaches it.
    src = "def _tape(z):\n    y = [ZERO] * %d\n" % n_out
    src += "".join(f"    {ln}\n" for ln in lines)
    src += "    return y\n"
    ns = dict(NAMESPACE)
    ns["C"] = tuple(consts)
    exec(compile(src, "<interval tape>", "exec"), ns)  # noqa: S102
    asrc = "def _atape(z, R, K):\n    y = [ZNODE] * %d\n" % n_out
    asrc += "".join(f"    {ln}\n" for ln in alines)
    asrc += "    return y\n"
    ans = dict(AFFINE_NAMESPACE)
    ans["CA"] = tuple((c, None) for c in consts)
    exec(compile(asrc, "<affine tape>", "exec"), ans)  # noqa: S102
    return _Tape(ops, consts, tape.n_in, n_out, tape.jumps, src, ns["_tape"], asrc, ans["_atape"], tape.kinks)


def _lower(ins, k, name, consts):
    """One shared-tape instruction as (arb instruction, value line, Taylor line).

    Constants are appended to ``consts`` (the stored double, exactly: inf
    and nan become poison balls). Only integer indices, integer exponents
    and the fixed templates of :data:`OPS` / :data:`AFFINE_TEMPLATES` reach
    the lines.
    """
    o, a, b = ins.out, ins.a, ins.b
    if ins.kind == IN:
        return (_IN, o, a, -1), f"w{o} = z[{a}]", f"w{o} = z[{a}]"
    if ins.kind == OUT:
        return (_OUT, o, a, -1), f"y[{o}] = w{a}", f"y[{o}] = w{a}"
    if ins.kind == CONST:
        consts.append(arb(ins.value))
        j = len(consts) - 1
        return (_CONST, o, j, -1), f"w{o} = C[{j}]", f"w{o} = CA[{j}]"
    op = ins.op
    if op not in OPS:
        raise UnsupportedOperationError(
            f"CasADi operation {OP_NAMES.get(op, str(op))} (instruction {k} of {name!r}) has no "
            "interval enclosure here; supported: " + ", ".join(sorted(OP_NAMES[c] for c in OPS))
        )
    arity, tmpl = OPS[op][0], OPS[op][1]
    b = b if arity == 2 else -1
    e = ins.const_b
    if op == ca.OP_MUL and a == b:
        return (_SQ_MUL, o, a, -1), f"w{o} = sq(w{a})", f"w{o} = _asq(w{a}, R)"
    if (op in (ca.OP_POW, ca.OP_CONSTPOW) and e is not None and math.isfinite(e) and e.is_integer()
            and abs(e) <= 1024):
        kexp = int(e)
        return (_IPOW, o, a, kexp), f"w{o} = ipow(w{a}, {kexp})", f"w{o} = _aipow(w{a}, {kexp}, R)"
    args = [f"w{a}"] + ([f"w{b}"] if arity == 2 else [])
    return ((op, o, a, b), f"w{o} = " + tmpl.format(*args),
            f"w{o} = " + AFFINE_TEMPLATES[op].format(*args))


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
# ArbFunction
# ---------------------------------------------------------------------------


def _flatten_values(vals, size):
    arr = np.asarray(vals, dtype=object)
    if arr.ndim == 2:
        arr = arr.flatten(order="F")  # column-major like CasADi
    arr = arr.reshape(-1)
    if arr.size != size:
        raise ValueError(f"expected {size} values, got {arr.size}")
    return [to_arb(v) for v in arr]


class ArbFunction:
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
        self._pfloat = [nearest_float(v) for v in self.params]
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
        ArbFunction
        """
        return cls(None, _internal=prepare_expr(expr, x, p, p_values, labels, _flatten_values))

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
        ArbFunction

        Examples
        --------
        >>> F = ArbFunction.from_function(dyn.D, ["q", "dq"], {"beta": [0.012, 0.012]})
        """
        return cls(None, _internal=prepare_function(f, vary, fixed, _flatten_values))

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
        sel = select_outputs(self, output)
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
        sel = select_outputs(self, output)
        kern = self.kernel(sel)
        lo, hi = check_box(self, lo, hi)
        L, U = cell_bounds(self, kern, lo.tolist(), hi.tolist(), method)[:2]
        return np.array(L), np.array(U)


_labels = labels  # shared with the other engine (verify/sxgraph.py)
