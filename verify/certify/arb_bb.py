"""The arb back end of the branch and bound: certified maxima and ``<=`` checks.

:class:`ArbBackend` bounds cells one at a time in arb balls
(:func:`dracon.verify.certify.arb_cell.cell_bounds`, one of
:data:`~dracon.verify.certify.arb_cell.METHODS`) for the shared driver
:func:`dracon.verify.certify.branch.branch_and_bound`, with the monotonicity
test below; :func:`certified_max`, :func:`certified_max_abs` and
:func:`certify_le` wrap it. What is proved: the docstring of
:mod:`dracon.verify.certify.arb_engine`; why the search is sound: that of
:mod:`dracon.verify.certify.branch`.
"""

from __future__ import annotations

import math

import numpy as np
from flint import arb, ctx

from dracon.verify.certify.arb_cell import METHODS, cell_bounds
from dracon.verify.certify.arb_ops import arb_lower_float, arb_upper_float, nearest_float, to_arb
from dracon.verify.certify.branch import Evaluated, Goal, branch_and_bound, deadline_of, le_result, max_result
from dracon.verify.certify.results import DEFAULT_WORK
from dracon.verify.certify.sxgraph import check_box, select_outputs

__all__ = ["ArbBackend", "certified_max", "certified_max_abs", "certify_le"]

_INF = math.inf


class ArbBackend:
    """Bounds of the objective (max of the selected outputs, of ``|y|`` if
    ``absolute``) on cells, one at a time, in arb balls.

    Parameters
    ----------
    fun : ArbFunction
    sel : tuple of int
    absolute : bool
    method : str
        One of :data:`METHODS`; with ``"taylor"`` (and a C^1 graph) the
        monotonicity test of :meth:`monotone` is on.
    box_lo, box_hi : (n,) arrays
        The whole box (the test needs to know its faces).
    """

    def __init__(self, fun, sel, absolute, method, box_lo, box_hi):
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}")
        self.fun, self.sel, self.absolute, self.method = fun, sel, absolute, method
        self.n = fun.n
        self.kern = fun.kernel(sel)
        self.box_lo, self.box_hi = list(box_lo), list(box_hi)
        self.use_mono = method == "taylor" and self.kern.smooth
        self.units = {}
        self.mono_drop = self.mono_face = 0

    def components(self):
        return np.zeros(1, dtype=int)

    def seed_points(self, lo, hi, hints):
        """The hint points, projected into the box (the cells' centres follow)."""
        if hints is None:
            return np.zeros((0, self.n))
        H = np.atleast_2d(np.asarray(hints, dtype=float))
        if H.shape[1] != self.n:
            raise ValueError(f"lower_hint points must have {self.n} coordinates")
        H = H[np.all(np.isfinite(H), axis=1)]
        return np.minimum(np.maximum(H, lo), hi)

    def _balls(self, x):
        vals = self.kern.val([arb(float(v)) for v in x] + self.fun.params)
        return [abs(v) for v in vals] if self.absolute else vals

    def _lower_of(self, balls):
        """Certainly attained objective value from output enclosures at a point."""
        return max((arb_lower_float(v) for v in balls if v.is_finite()), default=-_INF)

    def points_lower(self, P):
        return np.array([self._lower_of(self._balls(x)) for x in P])

    def evaluate(self, lo, hi, comp):
        k = lo.shape[0]
        out = dict(lo=lo.copy(), hi=hi.copy(), ub=np.empty(k), keep=np.ones(k, dtype=bool),
                   score=np.zeros((k, self.n)), points=np.empty((k, self.n)), point_lower=np.empty(k))
        count = 0
        for j in range(k):
            count += self._evaluate_one(lo[j].tolist(), hi[j].tolist(), j, out)
        return Evaluated(out["lo"], out["hi"], out["ub"], out["keep"], np.zeros(k, dtype=bool), out["score"],
                         out["points"], out["point_lower"], count)

    def _evaluate_one(self, clo, chi, j, out):
        """Bound cell j; a cell whose maximum is on a face of the box becomes that face (evaluated again)."""
        u_par, best, count = _INF, (-_INF, None), 0
        while True:
            L, U, yc, c, score, mono = cell_bounds(self.fun, self.kern, clo, chi, self.method, self.units)
            count += 1
            u = max(max(uk, -lk) for lk, uk in zip(L, U)) if self.absolute else max(U)
            u = min(u, u_par)  # the parent's bound holds on the child too
            v = self._lower_of([abs(y) for y in yc] if self.absolute else yc)
            if best[1] is None or v > best[0]:
                best = (v, c)
            act = self.monotone(L, U, mono, clo, chi) if self.use_mono else "keep"
            if act == "drop":
                self.mono_drop += 1
                out["keep"][j] = False
                break
            if act == "keep":
                break
            i, side = act  # the cell's maximum is on its face at the box boundary
            self.mono_face += 1
            clo, chi = list(clo), list(chi)
            if side > 0:
                clo[i] = chi[i]
            else:
                chi[i] = clo[i]
            u_par = u
        out["lo"][j], out["hi"][j], out["ub"][j], out["score"][j] = clo, chi, u, score
        out["point_lower"][j], out["points"][j] = best
        return count

    def monotone(self, L, U, mono, clo, chi):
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
            sk = 1
            if self.absolute:
                if not (L[k] > 0 or U[k] < 0):
                    return "keep"
                sk = 1 if L[k] > 0 else -1
            excluded = False
            for i, sg in m:
                if sg * sk > 0:
                    if chi[i] < self.box_hi[i]:
                        excluded = True
                        break
                    face = face or (i, 1)
                else:
                    if clo[i] > self.box_lo[i]:
                        excluded = True
                        break
                    face = face or (i, -1)
            if not excluded:
                return face if (len(L) == 1 and face is not None) else "keep"
        return "drop"

    def choose_split(self, lo, hi, score):
        """The splittable dimension of largest score (then width) among those
        the objective depends on, per cell; -1 if none."""
        d = np.full(lo.shape[0], -1)
        for j in range(lo.shape[0]):
            order = sorted(self.kern.deps, key=lambda i: (score[j, i], hi[j, i] - lo[j, i]), reverse=True)
            for i in order:
                a, b = lo[j, i], hi[j, i]
                if a < 0.5 * (a + b) < b:
                    d[j] = i
                    break
        return d

    def objective_float(self, x):
        y = self.fun.eval_float(x)[list(self.sel)]
        if self.absolute:
            y = np.abs(y)
        return float(np.max(y)) if np.all(np.isfinite(y)) else math.nan

    def point_enclosure(self, x):
        balls = self._balls(x)
        return max(arb_lower_float(b) for b in balls), max(arb_upper_float(b) for b in balls)


def certified_max(fun, lo, hi, *, output=None, absolute=False, gap=1e-2, tiny=1e-12, work=DEFAULT_WORK,
                  max_seconds=None, lower_hint=None, progress=None, method="taylor", prec=53, evaluator=None):
    """Certified maximum of an output (or the max of several) over a box.

    Parameters
    ----------
    fun : ArbFunction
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
    work : int
        Most cells to evaluate (the deterministic budget).
    max_seconds : float or None
        Optional wall-clock cap on top of ``work`` (None: none).
    lower_hint : array_like, optional
        (k, n) or (n,) points (e.g. from an optimizer), projected into the
        box, whose values seed the attained lower bound.
    progress : callable, optional
        Called about every 0.25 s with a dict (lower, upper, work, seconds, open).
    method : {"taylor", "affine", "centred", "natural"}
        Cell enclosure (see :meth:`ArbFunction.enclose`). With
        ``"taylor"`` a monotonicity test also discards cells on which the
        objective certainly increases towards a neighbouring cell.
    prec : int
        arb working precision in bits during the run (python-flint's global
        ``ctx.prec`` is restored afterwards); it affects tightness and speed,
        never soundness.
    evaluator : object, optional
        Bounds the batches of cells (:mod:`dracon.verify.certify.parallel`; None:
        here). arb rounds bisect one cell, so they stay in this process.

    Returns
    -------
    MaxResult
    """
    deadline = deadline_of(max_seconds)  # the cap counts the set-up too
    sel = select_outputs(fun, output)
    if output is None and fun.m != 1:
        raise ValueError(f"the function has {fun.m} outputs: choose output=")
    lo, hi = check_box(fun, lo, hi)
    with ctx.workprec(int(prec)):
        be = ArbBackend(fun, sel, absolute, method, lo, hi)
        goal = Goal("max", gap, tiny, None, int(work), max_seconds, 1, progress, evaluator, deadline)
        r = branch_and_bound(be, lo, hi, goal, lower_hint)
        notes = []
        if method in ("taylor", "centred") and not be.kern.smooth:
            notes.append("graph has jumps: mean-value / second-order forms off")
        if be.mono_drop or be.mono_face:
            notes.append(f"monotonicity test: {be.mono_drop} cell(s) dropped, "
                         f"{be.mono_face} reduced to a face of the box")
        return max_result(r, be, sel, absolute, method, tiny, notes)


def certified_max_abs(fun, lo, hi, **kw):
    """Certified maximum of ``|y|`` (symmetric bound ``max(U, -L)`` per cell).

    Same parameters and result as :func:`certified_max` with
    ``absolute=True``.
    """
    return certified_max(fun, lo, hi, absolute=True, **kw)


def certify_le(fun, lo, hi, threshold, *, output=None, absolute=False, work=DEFAULT_WORK, max_seconds=None,
               lower_hint=None, progress=None, method="taylor", prec=53, evaluator=None):
    """Decide whether the objective is <= ``threshold`` on the whole box.

    Parameters
    ----------
    fun : ArbFunction
    lo, hi : array_like
        (n,) box corners.
    threshold : float, int, str or Fraction
        Entered exactly (:func:`to_arb`).
    output, absolute, work, max_seconds, lower_hint, progress, method, prec, evaluator
        As in :func:`certified_max`.

    Returns
    -------
    LeResult
        ``"pass"`` only if every cell of a cover of the box has a certified
        upper bound <= threshold; ``"fail"`` only with a point of the box
        whose value is certainly > threshold in arb and > threshold in
        CasADi floats; otherwise ``"undecided"``.
    """
    deadline = deadline_of(max_seconds)  # the cap counts the set-up too
    sel = select_outputs(fun, output)
    if output is None and fun.m != 1:
        raise ValueError(f"the function has {fun.m} outputs: choose output=")
    lo, hi = check_box(fun, lo, hi)
    with ctx.workprec(int(prec)):
        T = to_arb(threshold)
        thr = (arb_lower_float(T), arb_upper_float(T), nearest_float(T))
        be = ArbBackend(fun, sel, absolute, method, lo, hi)
        goal = Goal("le", 0.0, 0.0, thr, int(work), max_seconds, 1, progress, evaluator, deadline)
        r = branch_and_bound(be, lo, hi, goal,
                             lower_hint)
        return le_result(r, be, thr, sel, absolute, method)
