"""Certified maxima of ``|D_i|``, D = -beta^-1 M(u)^-1 b(u, v), b quadratic in v: one search, structured.

Structured path of the float arithmetic for the dynamics term of (2-4),
``D = -beta^-1 M^-1 (c + g + f)``, on arms with many joints. ``u`` are the
positions the model depends on (M does not depend on q_1 of a vertical
first axis: it is not a variable here), ``v`` the joint velocities; the load
``b = c(u, v) + g(u) + f(v)`` is a polynomial of degree <= 2 in ``v``
(Coriolis and centrifugal terms are a quadratic form in ``v``, viscous
friction is linear, gravity does not depend on ``v``):

    b(u, v) = sum_m F_m(u) phi_m(v),   phi = (1, v_j, v_j v_k (j <= k)),

with ``F_0 = b(u, 0)``, ``F_j = db/dv_j (u, 0)``, ``F_jj = d^2 b / dv_j^2 / 2``
and ``F_jk = d^2 b / dv_j dv_k`` (j < k). Then ``D(u, v) = K(u) phi(v)`` with
``K = -beta^-1 M^-1 F`` (p x m), a function of the positions alone, built
once as an SX graph by the LDL^T solve of the derived model
(:func:`dracon.design.dynamics.spd_solve`: divisions by the pivots only).
Per cell ``U x V``:

1. ``[K]`` and ``[dK/du_t]`` on ``U`` by the float engine's value+Jacobian
   tape of K in affine arithmetic (:mod:`dracon.verify.certify.float_affine`:
   first-order correlations through the whole solve are kept, which plain
   interval products of ``[M^-1]`` and ``[F]`` lose), and ``K(c)`` at the
   centre ``c`` of ``U`` (a point: a tight enclosure);
2. ``[K]`` is intersected with its mean-value form ``K(c) + sum_t
   [dK/du_t] (U_t - c_t)``;
3. at every vertex ``v`` of ``V`` the mean-value form in ``u``:
   ``D(U, v) in K(c) phi(v) + sum_t [dK/du_t] phi(v) (U_t - c_t)``,
   intersected with ``[K] phi(v)``;
4. over ``V``: ``max_V s D_i <= max over the vertices of s D_i(U, v) + sum_j
   max(0, -s K_i,jj) w_j^2 / 4``, ``K_i,jj`` the coefficient of ``v_j^2`` in
   ``D_i`` and ``w_j`` the width of ``V_j``;
5. the row ``y_i = |D_i|``: the larger of the bounds for ``s = +1, -1``.

Attained values: the lower ends of point enclosures of ``|D_i|`` at ``(c,
v)`` for every vertex ``v`` of ``V`` and its centre (points of the box).
The Krawczyk-type enclosure of ``M^-1``
(:class:`dracon.verify.certify.inverse.MatrixEnclosure`) is kept for the
diagnosis of cells where K has no finite enclosure (``krawczyk_test``).

Soundness argument
------------------
*Structure (checked when the problem is built).* ``b`` has no jumps or
kinks (no sign, fabs, comparison: Coulomb friction is rejected); the
Hessian of ``b`` in ``v`` does not depend on ``v``, and neither do ``M`` nor
the coefficients ``F`` (``casadi.depends_on``, structural). Then for every
``u``, ``b(u, .)`` equals its second-order Taylor polynomial at ``v = 0``,
which is ``sum_m F_m(u) phi_m(v)`` exactly, so ``D(u, v) = K(u) phi(v)``
wherever the LDL^T solve is defined (then M is invertible and the solve
gives ``M^-1 F``).

*Steps 1-2* are the float engine's argument: a finite enclosure of every
node of K's tape on the cell shows every operation in its domain (every
pivot nonzero) for all ``u`` of the cell, so K is C^1 on the convex cell and
its AD Jacobian is its derivative; each enclosure contains the exact values
(affine arithmetic's invariant, :mod:`~dracon.verify.certify.float_affine`),
and the mean value theorem per entry gives the centred form. Where anything
is not finite the cell's bound is ``inf``.

*Step 3.* For a fixed vertex ``v``, ``u -> D(u, v) = K(u) phi(v)`` is C^1
on the cell with derivative ``dK/du_t phi(v)``; the mean value theorem per
entry gives a point of the cell where the derivative takes the value needed,
and that value lies in ``[dK/du_t] phi(v)``. ``phi(v)`` is enclosed from the
vertex's doubles (products rounded outward). The intersection of two sound
enclosures is sound.

*Step 4.* For fixed ``u``, ``psi(t) = D_i(u, ..., v_j = t, ...)`` is a
quadratic in ``t`` with leading coefficient ``K_i,jj(u)`` (the other
coordinates fixed). On ``[l, h]``, ``psi(t) - L(t) = K_i,jj (t - l)(t - h)``
with ``L`` the chord, and ``(t - l)(t - h) in [-(h - l)^2 / 4, 0]``, so
``s psi(t) <= max(s psi(l), s psi(h)) + max(0, -s K_i,jj) (h - l)^2 / 4``.
Applying this one coordinate after the other (each leading coefficient
does not depend on the other coordinates) bounds ``s D_i`` on ``{u} x V``
by its maximum over the vertices plus the sum of the corrections;
``K_i,jj(u)`` lies in ``[K]`` for every ``u`` of the cell.

*Products.* Interval matrix products are
:func:`~dracon.verify.certify.inverse.imatmul` (midpoint-radius form with a
bound on the float matmul's error); every other step is an outward-rounded
operation of :mod:`dracon.verify.certify.float_ops`.

*Branch and bound* is :func:`dracon.verify.certify.shared.shared_max`: the
cells cover the box, a cell is dropped only when every row's bound is below
its target, the witness is re-evaluated in CasADi floats on the derived
graph of D (the symbolic inverse) and must lie in the point enclosure.
"""

from __future__ import annotations

import itertools
import math

import casadi as ca
import numpy as np

from dracon.verify.certify import float_ops
from dracon.verify.certify.float_affine import run_affine
from dracon.verify.certify.float_tape import FloatFunction
from dracon.design.dynamics import spd_solve
from dracon.verify.certify.inverse import MatrixEnclosure, imatmul
from dracon.verify.certify.tape import compile_sx

__all__ = ["LoadProblem", "load_coefficients"]

_INF = math.inf
#: cells bounded per inner pass (keeps the (cells, rows, vertices) arrays small)
_CHUNK = 1024


def _no_jumps_or_kinks(expr, x):
    f = ca.Function("b", [x], [ca.vec(ca.SX(expr))])
    t = compile_sx(f, lambda i, nz: nz, int(f.nnz_out(0)))
    return not (t.jumps or t.kinks)


def load_coefficients(b, x, vidx):
    """``F`` (p x m) with ``b(x) = F(u) phi(v)`` and the monomials of ``v = x[vidx]``.

    Parameters
    ----------
    b : casadi.SX
        (p, 1) load, a polynomial of degree <= 2 in ``x[vidx]``.
    x : casadi.SX
        (n, 1) symbols.
    vidx : sequence of int
        The quadratic variables.

    Returns
    -------
    F : casadi.SX
        (p, m) coefficients, functions of the other variables only.
    monomials : list of tuple
        (m,) ``()``, ``(j,)``, ``(j, k)`` (j <= k; positions in ``vidx``).

    Raises
    ------
    ValueError
        If ``b`` has jumps or kinks or is not quadratic in ``x[vidx]``.
    """
    b, x = ca.SX(b), ca.SX(x)
    v = ca.vertcat(*[x[i] for i in vidx])
    nv = v.numel()
    if not _no_jumps_or_kinks(b, x):
        raise ValueError("the load has jumps or kinks (e.g. Coulomb friction sign(dq)): not a polynomial in dq")
    zero = ca.DM.zeros(nv, 1)
    cols, mons = [ca.substitute(b, v, zero)], [()]
    J = ca.jacobian(b, v)
    for j in range(nv):
        cols.append(ca.substitute(J[:, j], v, zero))
        mons.append((j,))
    Hs = [ca.hessian(b[i], v)[0] for i in range(b.numel())]
    if any(ca.depends_on(H, v) for H in Hs):
        raise ValueError("the Hessian of the load in the velocities depends on them: not quadratic")
    for j in range(nv):
        for k in range(j, nv):
            f = 0.5 if j == k else 1.0
            cols.append(ca.vertcat(*[f * H[j, k] for H in Hs]))
            mons.append((j, k))
    F = ca.horzcat(*cols)
    if ca.depends_on(F, v):
        raise ValueError("the load's coefficients depend on the velocities")
    return F, mons


class LoadProblem:
    """The rows ``|D_i|`` of ``D = -beta^-1 M^-1 b`` for :func:`dracon.verify.certify.shared.shared_max`.

    Parameters
    ----------
    M : casadi.SX
        (p, p) symmetric M(x), not depending on ``x[vidx]``.
    b : casadi.SX
        (p, 1) load, quadratic in ``x[vidx]``.
    x : casadi.SX
        (n, 1) symbols of the box.
    vidx : sequence of int
        Positions of the velocities in ``x``.
    beta : (p,) array_like
        Positive doubles.
    objective : casadi.SX
        (p, 1) ``|D_i|`` on the derived graph (CasADi floats at witnesses).

    Raises
    ------
    ValueError
        On a structure the argument of the module docstring does not cover.
    """

    def __init__(self, M, b, x, vidx, beta, objective):
        M, b, x = ca.SX(M), ca.SX(b), ca.SX(x)
        p = M.shape[0]
        beta = np.asarray(beta, float).reshape(-1)
        if M.shape != (p, p) or b.shape != (p, 1) or beta.size != p or not np.all(beta > 0):
            raise ValueError("need a square M, a load of its size and a positive beta of its size")
        self.vidx = np.array(sorted(int(i) for i in vidx), dtype=int)
        v = ca.vertcat(*[x[i] for i in self.vidx])
        if self.vidx.size == 0 or ca.depends_on(M, v):
            raise ValueError("M must not depend on the velocities, and there must be some")
        self.p, self.n, self.m = p, int(x.numel()), p
        self.uidx = np.array([i for i in range(self.n) if i not in set(self.vidx.tolist())], dtype=int)
        self.Menc = MatrixEnclosure(M, x)  # the Krawczyk test of the diagnosis
        F, self.mons = load_coefficients(b, x, self.vidx)
        self.nm = len(self.mons)
        # K = -beta^-1 M^-1 F by the symbolic LDL^T (divisions by the pivots
        # only), a function of the positions alone; column-major flat: entry
        # (i, m) at m * p + i
        K = -ca.diag(ca.DM(1.0 / beta)) @ spd_solve(M, F)
        # a function of the positions only (fewer noise symbols in the affine run)
        self.Kf = FloatFunction.from_expr(K, ca.vertcat(*[x[i] for i in self.uidx]))
        self.kK = self.Kf.kernel(tuple(range(p * self.nm)))
        if not self.kK.smooth:
            raise ValueError("the load's coefficients have jumps")
        self.labels = [f"|D[{i}]|" for i in range(p)]
        obj = ca.SX(objective)
        if obj.numel() != p:
            raise ValueError(f"objective must have {p} entries")
        self._ffun = ca.Function("obj", [x], [ca.vec(obj)])

    # -- the face shared_max and recheck use -------------------------------------

    def eval_float(self, x):
        return np.asarray(self._ffun(np.asarray(x, float)), float).reshape(self.m)

    def eval_points(self, X, output=None):
        """(k, len(sel)) enclosures of ``|D_i|`` at the points ``X``."""
        X = np.atleast_2d(np.asarray(X, float))
        sel = list(range(self.m)) if output is None else list(np.atleast_1d(output))
        K = self._point_K(X)
        phi = self._phi(X[:, self.vidx][:, :, None], X[:, self.vidx][:, :, None])  # (k, nm, 1)
        y = imatmul(K, phi)
        lo, hi = _abs(y[0][:, :, 0], y[1][:, :, 0])
        return lo[:, sel], hi[:, sel]

    def rows_on_cells(self, lo, hi, comp):
        """Bounds of every row on (k, n) cells; attained points; scores for row ``comp`` of each cell.

        Returns
        -------
        ub : (k, m)
        points : (k', n), values : (k', m)
            Points of the cells with values of every row certainly attained there.
        score : (k, n)
        """
        float_ops.check_fpu()
        # the tape once for the whole batch (its cost is per instruction), the
        # vertices in chunks (their arrays grow with cells x rows x vertices)
        Kc, K, dK, c, d = self._K_on_cells(lo, hi)
        parts = []
        for s in range(0, lo.shape[0], _CHUNK):
            sl = slice(s, s + _CHUNK)
            cut = lambda A: None if A is None else (A[0][sl], A[1][sl])  # noqa: E731 - local one-liner
            parts.append(self._chunk(lo[sl], hi[sl], comp[sl], (cut(Kc), cut(K), [cut(g) for g in dK], c[sl],
                                                                  cut(d))))
        return tuple(np.concatenate([pt[i] for pt in parts]) for i in range(4))

    def krawczyk_test(self, lo, hi):
        """See :meth:`dracon.verify.certify.inverse.MatrixEnclosure.krawczyk_test`."""
        return self.Menc.krawczyk_test(lo, hi)

    # -- enclosures -----------------------------------------------------------

    def _K_matrix(self, flat_lo, flat_hi):
        """(k, p, nm) from the (p * nm, k) column-major rows."""
        k = flat_lo.shape[1]
        shape = (self.nm, self.p, k)
        return (np.transpose(flat_lo.reshape(shape), (2, 1, 0)), np.transpose(flat_hi.reshape(shape), (2, 1, 0)))

    def _point_K(self, P):
        """K = -beta^-1 M^-1 F at the (k, n) points: (lo, hi) of (k, p, nm)."""
        Pu = P[:, self.uidx].T.copy()
        return self._K_matrix(*self.kK.val.run(Pu, Pu))

    def _phi(self, vlo, vhi):
        """(k, nm, V) intervals of the monomials at V points whose coordinates are (k, nv, V) [vlo, vhi]."""
        out_lo, out_hi = [], []
        for mon in self.mons:
            if not mon:
                out_lo.append(np.ones_like(vlo[:, 0]))
                out_hi.append(np.ones_like(vlo[:, 0]))
            elif len(mon) == 1:
                out_lo.append(vlo[:, mon[0]])
                out_hi.append(vhi[:, mon[0]])
            else:
                a = (vlo[:, mon[0]], vhi[:, mon[0]])
                b = (vlo[:, mon[1]], vhi[:, mon[1]])
                r = float_ops.sq(a) if mon[0] == mon[1] else float_ops.mul(a, b)
                out_lo.append(r[0])
                out_hi.append(r[1])
        return np.stack(out_lo, axis=1), np.stack(out_hi, axis=1)

    def _vertices(self, lo, hi):
        """(k, nv, V) coordinates of the vertices of the velocity cells, and of their centres (k, nv, 1)."""
        vl, vh = lo[:, self.vidx], hi[:, self.vidx]
        nv = self.vidx.size
        corners = np.array(list(itertools.product((0, 1), repeat=nv)), dtype=bool).T  # (nv, V)
        V = np.where(corners[None], vh[:, :, None], vl[:, :, None])
        cv = np.minimum(np.maximum(0.5 * (vl + vh), vl), vh)[:, :, None]
        return V, cv

    def _K_on_cells(self, lo, hi):
        """K at the centres, [K] and [dK/du_t] on the cells, and the centred offsets."""
        k, n = lo.shape
        nK = self.p * self.nm
        c = np.minimum(np.maximum(0.5 * (lo + hi), lo), hi)
        act = hi > lo
        d = (np.where(act, float_ops.round_down(lo - c), 0.0), np.where(act, float_ops.round_up(hi - c), 0.0))
        Kc = self._point_K(c)
        nu = self.uidx.size
        Flo, Fhi = run_affine(self.kK.full, lo[:, self.uidx].T.copy(), hi[:, self.uidx].T.copy(), nu)
        K = self._K_matrix(Flo[:nK], Fhi[:nK])
        tu = {int(t): j for j, t in enumerate(self.uidx)}
        dK = []
        with np.errstate(all="ignore"):
            mv = Kc
            for t in range(n):
                if t not in tu or not act[:, t].any():
                    dK.append(None)
                    continue
                rows = [nK + e * nu + tu[t] for e in range(nK)]
                dK.append(self._K_matrix(Flo[rows], Fhi[rows]))
                mv = float_ops.add(mv, float_ops.mul(dK[t], (d[0][:, t, None, None], d[1][:, t, None, None])))
            fin = np.isfinite(mv[0]) & np.isfinite(mv[1])
            K = (np.where(fin, np.maximum(K[0], mv[0]), K[0]), np.where(fin, np.minimum(K[1], mv[1]), K[1]))
        return Kc, K, dK, c, d

    def _chunk(self, lo, hi, comp, Ks):
        k, n = lo.shape
        Kc, K, dK, c, d = Ks
        V, cv = self._vertices(lo, hi)
        phiV = self._phi(V, V)  # (k, nm, nV)
        with np.errstate(all="ignore"):
            Y = imatmul(Kc, phiV)  # (k, p, nV) at the centre of U
            radius = np.zeros(Y[0].shape)
            uscore = np.zeros((k, n))
            for t in range(n):
                if dK[t] is None:
                    continue
                g = _mag(*imatmul(dK[t], phiV))  # (k, p, nV)
                h = float_ops.round_up(np.maximum(-d[0][:, t], d[1][:, t]))[:, None, None]
                radius = float_ops.round_up(radius + float_ops.round_up(g * h))
                uscore[:, t] = np.max(g[np.arange(k), comp], axis=1) * (hi[:, t] - lo[:, t])
            mvlo, mvhi = float_ops.round_down(Y[0] - radius), float_ops.round_up(Y[1] + radius)
            nat = imatmul(K, phiV)
            ylo, yhi = np.maximum(mvlo, nat[0]), np.minimum(mvhi, nat[1])
            ylo, yhi = np.where(np.isfinite(mvlo) & np.isfinite(mvhi), ylo, nat[0]), \
                np.where(np.isfinite(mvlo) & np.isfinite(mvhi), yhi, nat[1])
            up_pos, up_neg, vscore = self._curvature(K, lo, hi, comp)
            ub = np.maximum(float_ops.round_up(np.max(yhi, axis=2) + up_pos),
                            float_ops.round_up(np.max(-ylo, axis=2) + up_neg))
            ub = np.where(np.isfinite(ub), ub, _INF)
        points, values = self._attained(Kc, c, V, cv, Y)
        score = np.nan_to_num(uscore + vscore, nan=0.0, posinf=0.0)
        # no finite bound (a pivot interval containing 0, say): split the
        # positions, widest first (the velocities enter polynomially)
        blind = ~np.isfinite(ub[np.arange(k), comp]) | ~np.any(score > 0, axis=1)
        width_u = np.zeros((k, n))
        width_u[:, self.uidx] = (hi - lo)[:, self.uidx]
        score = np.where(blind[:, None], width_u, score)
        return ub, points, values, score

    def _curvature(self, K, lo, hi, comp):
        """Step 4's corrections for s = +1 and -1, (k, p) each, and the velocity scores (k, n)."""
        k = lo.shape[0]
        up_pos, up_neg = np.zeros((k, self.p)), np.zeros((k, self.p))
        vscore = np.zeros((k, self.n))
        for j, col in enumerate(self.vidx):
            m = self.mons.index((j, j))
            w = hi[:, col] - lo[:, col]
            q = float_ops.round_up(float_ops.round_up(w * w) * 0.25)[:, None]
            cp = float_ops.round_up(np.maximum(0.0, -K[0][:, :, m]) * q)
            cn = float_ops.round_up(np.maximum(0.0, K[1][:, :, m]) * q)
            up_pos, up_neg = float_ops.round_up(up_pos + cp), float_ops.round_up(up_neg + cn)
            ar = np.arange(k)
            vscore[:, col] = np.maximum(cp[ar, comp], cn[ar, comp])
        return up_pos, up_neg, vscore

    def _attained(self, Kc, c, V, cv, Y):
        """Per cell and row, the best vertex (or the velocity centre) at the centre of U."""
        k = c.shape[0]
        yc = imatmul(Kc, self._phi(cv, cv))  # (k, p, 1)
        alo = np.concatenate([_abs(*Y)[0], _abs(yc[0], yc[1])[0]], axis=2)  # (k, p, nV + 1)
        alo = np.where(np.isfinite(alo), alo, -_INF)
        best = np.argmax(alo, axis=2)  # (k, p): per row its best point
        pts = np.repeat(c[:, None, :], self.p, axis=1)  # (k, p, n)
        allv = np.concatenate([V, cv], axis=2)  # (k, nv, nV + 1)
        ar = np.arange(k)[:, None]
        pts[:, :, self.vidx] = np.transpose(allv, (0, 2, 1))[ar, best]  # (k, p, nv)
        vals = np.take_along_axis(alo, np.broadcast_to(best[:, None, :], (k, self.p, self.p)), axis=2)
        # vals[c, i, r]: row i at the point chosen for row r -> (k * p points, m rows)
        return pts.reshape(k * self.p, self.n), np.transpose(vals, (0, 2, 1)).reshape(k * self.p, self.p)


def _mag(lo, hi):
    return np.maximum(np.abs(lo), np.abs(hi))


def _abs(lo, hi):
    """|y| for intervals: (mig, mag)."""
    mig = np.where(lo >= 0, lo, np.where(hi <= 0, -hi, 0.0))
    bad = ~(np.isfinite(lo) & np.isfinite(hi))
    return np.where(bad, -_INF, mig), np.where(bad, _INF, _mag(lo, hi))
