"""Certified maxima of functions that are quadratic polynomials in some variables.

Structured path of :mod:`dracon.verify.certify.float_engine` for ``y(u, v)`` that is, for
every fixed ``u``, a polynomial of degree <= 2 in ``v`` (e.g. the dynamics
term ``D(q, dq) = -beta^-1 M^-1(q) (c(q, dq) + g(q))``, quadratic in ``dq``).
The generic mean-value form bounds the ``v``-dependence through an interval
Jacobian over the whole cell, which multiplies the dependency loss of the
``u``-part (e.g. an interval LDL^T of ``M``) by the range of ``v``. Here a
cell ``U x V`` is bounded by

    y(u, v) = a(u) + sum_i l_i(u) d_i + 1/2 sum_ij H_ij(u) d_i d_j,
    d = v - v_c,  a = y(., v_c),  l = grad_v y(., v_c),  H = hess_v y,

with ``a``, ``l``, ``H`` enclosed over ``U`` (``v`` held at the centre
``v_c``) by the float engine's centred form in the ``u`` dimensions only (its tape in
affine arithmetic, :mod:`dracon.verify.certify.float_affine`), and the polynomial in
``d`` bounded by interval arithmetic over ``V - v_c``. The result is
intersected with the float engine's generic enclosure of ``y`` on the whole cell (plain
intervals; both are sound, so is their intersection).

Soundness argument
------------------
*Structure (checked when the problem is built).* (i) The graph of ``y``
uses only operations that are C-infinity on the open set where they are
defined: + - * / neg, twice, sq, inv, sqrt, sin, cos, exp, log, atan, tanh,
constant integer powers (no fabs, fmin, fmax, comparisons, sign, if_else).
(ii) No domain-restricted operand (denominator, argument of sqrt / log /
negative power) depends on ``v`` (the input-dependency masks of the float engine's tape).
(iii) CasADi's symbolic Hessian ``H = d^2 y / dv^2`` does not depend on
``v`` (``casadi.depends_on``: structural, so the formula of ``H`` contains
no ``v`` symbol at all).

*Definedness on the cell.* The coefficient tape contains the whole graph of
``y`` (it is evaluated at ``(U, v_c)``, not substituted), and the float engine's
enclosures are finite only when every intermediate is finite (poison rule,
see float_engine). A finite enclosure of ``a`` on ``(U, v_c)`` therefore shows every
domain-restricted operand in its domain for all ``u`` in ``U``; by (ii) these
operands do not depend on ``v``, so they are in their domains on all of
``U x V``, and every other operation of (i) is total. Hence ``y`` is
C-infinity on a neighbourhood of the (convex) cell, and its AD derivatives
are its true derivatives there.

*Exactness of the expansion.* For fixed ``u`` in ``U``, ``phi(t) = y(u, v_c +
t d)`` is C^2 with ``phi''(t) = d^T H(u) d`` constant by (iii), so Taylor's
formula with integral remainder gives ``y(u, v) = a(u) + l(u).d + 1/2 d^T
H(u) d`` exactly for every ``v`` in ``V``. With ``a(u) in [a]``, ``l_i(u) in
[l_i]``, ``H_ij(u) in [H_ij]`` (the float engine's centred-form enclosures over
``(U, v_c)``, each sound by the float engine's argument), ``d_i in [d_i]`` (``V_i - v_c``
rounded outward), and the interval rules of ivec (sq for ``d_i^2``,
products for ``d_i d_j``, every step rounded outward), the evaluated
polynomial contains ``y(u, v)`` for every point of the cell.

*Monotonicity in v.* ``dy/dv_i = l_i(u) + sum_j H_ij(u) d_j`` (same
exactness), enclosed the same way; if ``s dy/dv_i > 0`` on the cell, ``s y``
attains its maximum over the cell on the face ``v_i = hi_i`` (the float engine's rule).
No monotonicity rule is applied in ``u``.

*Branch and bound and attained values* are the float engine's (``dracon.verify.certify.branch``): the pool
covers the box, cells are discarded only below a value attained at a point
(interval evaluation of ``y`` itself at the point), and the witness is
re-evaluated in CasADi floats.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from dracon.verify.certify import float_ops, float_tape
from dracon.verify.certify.branch import Goal, branch_and_bound, deadline_of, max_result
from dracon.verify.certify.float_bb import FloatBackend
from dracon.verify.certify.results import DEFAULT_WORK
from dracon.verify.certify.sxgraph import check_box

__all__ = ["QuadraticProblem", "quadratic_variables", "certified_max_quadratic_in"]

_SMOOTH_OPS = {
    ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_DIV, ca.OP_NEG, ca.OP_TWICE, ca.OP_SQ, ca.OP_INV,
    ca.OP_SQRT, ca.OP_SIN, ca.OP_COS, ca.OP_EXP, ca.OP_LOG, ca.OP_ATAN, ca.OP_TANH,
    ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_ASSIGN, ca.OP_POW, ca.OP_CONSTPOW,
}


def _only_smooth_ops(f):
    return all(f.instruction_id(k) in _SMOOTH_OPS for k in range(f.n_instructions()))


def _structure_error(y, x, quad):
    """None if ``y`` (scalar SX) satisfies (i)-(iii) for the variables ``quad``
    of ``x``, else a message."""
    v = ca.vertcat(*[x[i] for i in quad])
    f = ca.Function("y", [x], [y])
    if not _only_smooth_ops(f):
        return "the graph has non-smooth operations (fabs, fmin, fmax, comparisons, ...)"
    tape = float_tape.Tape(f, lambda i, nz: 0, 1)
    pd = tape.out_pdep[0]
    if any((pd >> i) & 1 for i in quad):
        return "a denominator or sqrt/log argument depends on the quadratic variables"
    H = ca.hessian(y, v)[0]
    if ca.depends_on(H, v):
        return "the Hessian in the quadratic variables depends on them (not quadratic)"
    return None


def quadratic_variables(expr, x):
    """Indices of ``x`` in which the scalar ``expr`` is (certifiably) quadratic.

    Greedy: every variable whose own second derivative does not depend on it,
    kept as a set only if the joint conditions (i)-(iii) of the module
    docstring hold; otherwise ``[]``.

    Parameters
    ----------
    expr : casadi.SX
        Scalar.
    x : casadi.SX
        (n, 1) column of symbols.

    Returns
    -------
    list of int
    """
    y, x = ca.SX(expr), ca.SX(x)
    if y.numel() != 1:
        return []
    if not _only_smooth_ops(ca.Function("y", [x], [y])):
        return []
    cand = []
    for i in range(x.numel()):
        if not ca.depends_on(y, x[i]):
            continue
        h = ca.jacobian(ca.jacobian(y, x[i]), x[i])
        if not ca.depends_on(h, x[i]):
            cand.append(i)
    if not cand:
        return []
    return cand if _structure_error(y, x, cand) is None else []


class _Kern:
    smooth = True
    sel = (0,)


class QuadraticProblem:
    """A scalar ``y(x)`` quadratic in ``x[quad]``, prepared for ``dracon.verify.certify.branch``.

    Behaves like a one-output :class:`float_tape.FloatFunction` (``n``, ``m``,
    ``labels``, ``eval_points``, ``eval_float``) and provides the structured
    batch evaluator of the module docstring.

    Parameters
    ----------
    expr : casadi.SX
        Scalar expression.
    x : casadi.SX
        (n, 1) column of symbols.
    quad : sequence of int
        Indices of the variables ``y`` is quadratic in.

    Raises
    ------
    ValueError
        If the structure conditions (i)-(iii) fail.
    """

    def __init__(self, expr, x, quad):
        y, x = ca.SX(expr), ca.SX(x)
        if y.numel() != 1:
            raise ValueError("expr must be scalar")
        quad = sorted(int(i) for i in quad)
        if not quad or len(set(quad)) != len(quad) or not all(0 <= i < x.numel() for i in quad):
            raise ValueError("quad must be distinct indices into x")
        msg = _structure_error(y, x, quad)
        if msg:
            raise ValueError(msg)
        self.n = int(x.numel())
        self.m = 1
        self.labels = ["y"]
        self.quad = np.array(quad)
        self.lin = np.array([i for i in range(self.n) if i not in quad], dtype=int)
        v = ca.vertcat(*[x[i] for i in quad])
        nv = len(quad)
        g = ca.gradient(y, v)
        H = ca.hessian(y, v)[0]
        self._pairs = [(i, j) for i in range(nv) for j in range(i, nv)]
        outs = [y] + [g[i] for i in range(nv)] + [H[i, j] for i, j in self._pairs]
        self.F = float_tape.FloatFunction.from_expr(y, x)
        self.G = float_tape.FloatFunction.from_expr(ca.vertcat(*outs), x)
        # coefficients in affine arithmetic; the intersection with the generic
        # enclosure of y stays in plain intervals (cheap)
        self.G.affine = "full"
        self.F.affine = False
        self.nv = nv

    # -- FloatFunction face ----------------------------------------------------

    def kernel(self, sel):
        if tuple(sel) != (0,):
            raise IndexError("a QuadraticProblem has one output")
        return _Kern()

    def index(self, label):
        return self.labels.index(label)

    def eval_points(self, X, output=None):
        return self.F.eval_points(X, output=0)

    def eval_float(self, x):
        return self.F.eval_float(x)

    # -- structured enclosure --------------------------------------------------

    def _coefficients(self, L, U, centred=True):
        """Enclosures (mG, k) of [y, grad_v y, hess_v y (upper)] over the cells
        (L, U) (v dims degenerate) and (mG, k, n) bisection scores.

        One pass of the value+Jacobian tape for all outputs; per output the
        natural enclosure is intersected with the mean-value form
        ``G(c) + sum_i J_i(X) (X_i - c_i)`` exactly as in ``float_tape.evaluate_cells``
        (same soundness argument: the graph is smooth, see (i)).
        """
        k, n = L.shape
        mG = self.G.m
        kern = self.G.kernel(tuple(range(mG)))
        c = np.minimum(np.maximum(0.5 * (L + U), L), U)
        if getattr(self.G, "affine", False) == "full":
            from dracon.verify.certify.float_affine import run_affine

            Flo, Fhi = run_affine(kern.full, L.T.copy(), U.T.copy(), n)
        else:
            Flo, Fhi = kern.full.run(L.T.copy(), U.T.copy())
        nlo, nhi = Flo[:mG], Fhi[:mG]
        width = U - L
        active = width > 0
        ok = np.isfinite(nlo) & np.isfinite(nhi)
        blo, bhi = nlo.copy(), nhi.copy()
        score = np.broadcast_to(np.where(active, width, 0.0), (mG, k, n)).copy()
        if centred:
            pclo, pchi = kern.val.run(c.T.copy(), c.T.copy())
            with np.errstate(all="ignore"):
                dlo = np.where(active, float_ops.round_down(L - c), 0.0).T  # (n, k)
                dhi = np.where(active, float_ops.round_up(U - c), 0.0).T
                Jlo = Flo[mG:].reshape(mG, n, k)
                Jhi = Fhi[mG:].reshape(mG, n, k)
                slo, shi = pclo, pchi
                for i in range(n):
                    if np.any(active[:, i]):  # only the active cells (see float_tape._mean_value)
                        plo, phi = float_ops.mul((Jlo[:, i], Jhi[:, i]), (dlo[i], dhi[i]))
                        tlo, thi = float_ops.add((slo, shi), (plo, phi))
                        slo = np.where(active[:, i], tlo, slo)
                        shi = np.where(active[:, i], thi, shi)
                jok = np.all(np.isfinite(Jlo) & np.isfinite(Jhi), axis=1)
                mv = jok & np.isfinite(slo) & np.isfinite(shi)
                blo = np.where(mv, np.maximum(blo, slo), blo)
                bhi = np.where(mv, np.minimum(bhi, shi), bhi)
                mag = np.maximum(np.abs(Jlo), np.abs(Jhi)).transpose(0, 2, 1)  # (mG, k, n)
                score = np.where((jok & ok)[:, :, None], mag * width[None], score)
        else:
            Jlo = Jhi = np.full((mG, n, k), math.nan)
        blo = np.where(ok, blo, -math.inf)
        bhi = np.where(ok, bhi, math.inf)
        return blo, bhi, score, (Jlo, Jhi)

    def batch_evaluate(self, kern, lo, hi, comp_k, comp_s, centred=True):
        """Bounds of ``comp_s * y`` on a batch of cells (the float back end's
        protocol, see :func:`dracon.verify.certify.float_tape.evaluate_cells`)."""
        float_ops.check_fpu()
        k, n = lo.shape
        qv = self.quad
        c = np.minimum(np.maximum(0.5 * (lo + hi), lo), hi)
        yclo, ychi = self.F.eval_points(c, output=0)  # (k, 1) at the centres
        # coefficients over (U, v_c)
        L, U = lo.copy(), hi.copy()
        L[:, qv] = c[:, qv]
        U[:, qv] = c[:, qv]
        Clo, Chi, gscore, GJ = self._coefficients(L, U, centred)
        with np.errstate(all="ignore"):
            dlo = float_ops.round_down(lo[:, qv] - c[:, qv])  # (k, nv)
            dhi = float_ops.round_up(hi[:, qv] - c[:, qv])
            act = hi[:, qv] > lo[:, qv]
            dlo = np.where(act, dlo, 0.0)
            dhi = np.where(act, dhi, 0.0)
            s, der = self._expansion(Clo, Chi, dlo, dhi)
        ok = np.all(np.isfinite(Clo) & np.isfinite(Chi), axis=0) & np.isfinite(s[0]) & np.isfinite(s[1])
        # the float engine's generic enclosure of y on the whole cell, intersected (both are
        # sound, so is their intersection)
        evf = float_tape.evaluate_cells(self.F, self.F.kernel((0,)), lo, hi, np.zeros(k, dtype=int),
                                        comp_s, centred)
        blo = np.maximum(np.where(ok, s[0], -math.inf), evf.blo)
        bhi = np.minimum(np.where(ok, s[1], math.inf), evf.bhi)
        ub = np.where(comp_s > 0, bhi, -blo)
        score = self._score(gscore, np.maximum(-dlo, dhi), k)
        inc, dec, flat = (np.zeros((k, n), dtype=bool) for _ in range(3))
        width = hi - lo
        for i in range(self.nv):
            col = qv[i]
            good = ok & act[:, i]
            mag = np.maximum(np.abs(der[i][0]), np.abs(der[i][1]))
            score[:, col] = np.where(good, mag * width[:, col], width[:, col])
            _signs(der[i], good, comp_s, col, inc, dec, flat)
        with np.errstate(all="ignore"):
            for col in self.lin:
                t_ = self._u_derivative(GJ, col, dlo, dhi)
                good = ok & (width[:, col] > 0) & np.isfinite(t_[0]) & np.isfinite(t_[1])
                _signs(t_, good, comp_s, col, inc, dec, flat)
        # where the structured form is not finite, the generic one's split and
        # monotonicity data (sound under the float engine's argument) are used
        nb = ~ok[:, None]
        return float_tape.CellBounds(blo, bhi, ub, c, yclo, ychi, np.where(nb, evf.score, score),
                                     np.where(nb, evf.inc, inc), np.where(nb, evf.dec, dec),
                                     np.where(nb, evf.flat, flat))

    def _hessian(self, Clo, Chi):
        nv = self.nv
        Hm = {}
        for t, (i, j) in enumerate(self._pairs):
            Hm[i, j] = Hm[j, i] = (Clo[1 + nv + t], Chi[1 + nv + t])
        return Hm

    def _expansion(self, Clo, Chi, dlo, dhi):
        """y = a + l.d + d'Hd/2 over the cell, and dy/dv_i = l_i + (H d)_i, in intervals."""
        nv = self.nv
        a = (Clo[0], Chi[0])
        l = [(Clo[1 + i], Chi[1 + i]) for i in range(nv)]
        Hm = self._hessian(Clo, Chi)
        s = a
        for i in range(nv):
            di = (dlo[:, i], dhi[:, i])
            s = float_ops.add(s, float_ops.mul(l[i], di))
            s = float_ops.add(s, float_ops.mul(float_ops.mulc(Hm[i, i], 0.5), float_ops.sq(di)))
            for j in range(i + 1, nv):
                dj = (dlo[:, j], dhi[:, j])
                s = float_ops.add(s, float_ops.mul(Hm[i, j], float_ops.mul(di, dj)))
        der = []
        for i in range(nv):
            t_ = l[i]
            for j in range(nv):
                t_ = float_ops.add(t_, float_ops.mul(Hm[i, j], (dlo[:, j], dhi[:, j])))
            der.append(t_)
        return s, der

    def _score(self, gscore, dmag, k):
        """Bisection score of the u dims: the coefficients' centred-form
        scores weighted by the monomial they multiply (v dims are set by the caller)."""
        nv = self.nv
        w = np.ones((self.G.m, k))
        for i in range(nv):
            w[1 + i] = dmag[:, i]
        for t, (i, j) in enumerate(self._pairs):
            w[1 + nv + t] = dmag[:, i] * dmag[:, j] * (0.5 if i == j else 1.0)
        score = np.einsum("mk,mkn->kn", w, np.nan_to_num(gscore, nan=0.0, posinf=0.0))
        score[:, self.quad] = 0.0
        return score

    def _u_derivative(self, GJ, col, dlo, dhi):
        """dy/du_col = da/du + sum_i dl_i/du d_i + 1/2 sum_ii dH_ii/du d_i^2 + sum_i<j dH_ij/du d_i d_j
        (the expansion is an identity on a neighbourhood: differentiate it)."""
        GJlo, GJhi = GJ
        nv = self.nv
        t_ = (GJlo[0, col], GJhi[0, col])
        for i in range(nv):
            di = (dlo[:, i], dhi[:, i])
            t_ = float_ops.add(t_, float_ops.mul((GJlo[1 + i, col], GJhi[1 + i, col]), di))
        for t, (i, j) in enumerate(self._pairs):
            Jij = (GJlo[1 + nv + t, col], GJhi[1 + nv + t, col])
            di = (dlo[:, i], dhi[:, i])
            if i == j:
                term = float_ops.mul(float_ops.mulc(Jij, 0.5), float_ops.sq(di))
            else:
                term = float_ops.mul(Jij, float_ops.mul(di, (dlo[:, j], dhi[:, j])))
            t_ = float_ops.add(t_, term)
        return t_


def _signs(der, good, comp_s, col, inc, dec, flat):
    """Certain signs of ``comp_s * dy/dx_col`` where ``good``, into inc/dec/flat."""
    dl, dh = der
    sl = np.where(comp_s > 0, dl, -dh)
    sh = np.where(comp_s > 0, dh, -dl)
    inc[:, col] = good & (sl > 0)
    dec[:, col] = good & (sh < 0)
    flat[:, col] = good & (dl == 0) & (dh == 0)


def certified_max_quadratic_in(expr, x, quad, lo, hi, *, absolute=False, gap=1e-2, tiny=1e-12,
                               work=DEFAULT_WORK, max_seconds=None, lower_hint=None, batch=4096,
                               progress=None, evaluator=None):
    """Certified maximum of a scalar ``expr(x)`` quadratic in ``x[quad]``.

    Same contract as :func:`dracon.verify.certify.float_bb.certified_max` (``method`` of the result is
    ``"vec-quadratic"``); the enclosure is the structured one of the module
    docstring.

    Parameters
    ----------
    expr : casadi.SX
        Scalar expression.
    x : casadi.SX
        (n, 1) column of symbols.
    quad : sequence of int
        Variables ``expr`` is quadratic in (see :func:`quadratic_variables`).
    lo, hi : array_like
        (n,) box.
    absolute, gap, tiny, work, max_seconds, lower_hint, batch, progress, evaluator
        As in :func:`dracon.verify.certify.float_bb.certified_max`.

    Returns
    -------
    MaxResult

    Raises
    ------
    ValueError
        If ``expr`` is not certifiably quadratic in ``x[quad]``.
    """
    deadline = deadline_of(max_seconds)  # the cap counts the structure's compilation too
    P = expr if isinstance(expr, QuadraticProblem) else QuadraticProblem(expr, x, quad)
    sel = (0,)
    lo, hi = check_box(P, lo, hi)
    be = FloatBackend(P, sel, absolute, True)
    goal = Goal("max", gap, tiny, None, int(work), max_seconds, int(batch), progress, evaluator, deadline)
    return max_result(branch_and_bound(be, lo, hi, goal, lower_hint), be, sel, absolute, "vec-quadratic", tiny, [])
