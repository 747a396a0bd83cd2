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
``K = -beta^-1 M^-1 F`` (p x m), a function of the positions alone.

0. *Coefficients.* With ``coriolis_of`` the Coriolis and centrifugal part
   of F is the Christoffel form of M, ``c_i = sum_jk (d_j M_ik - d_i M_jk /
   2) v_j v_k``, which is how :func:`dracon.design.dynamics.derive` builds
   ``c`` (``J dq - J^T dq / 2`` with ``J = d(M dq)/dq``, exact AD), and its
   coefficients are sums of the enclosures of ``dM/du_t`` (the derived
   graph of ``c`` has cancellations that interval arithmetic cannot see:
   on puma560 a coefficient that is 0 encloses to width 2e-3 there, against
   4e-6 for the ``dM/du_t`` it is made of); ``b`` is then the rest of the
   load (gravity, friction). Without it F comes from ``b`` itself. The
   ingredients (M's lower triangle, its derivatives, F) go through one float
   value+Jacobian tape in the positions, in affine arithmetic on cells.
   *Exact forms* (``exact_trig=True``, the default): where the ingredients
   are trigonometric polynomials of the positions (revolute joints), that
   tape is rebuilt from their exact reduced forms
   (:mod:`dracon.verify.certify.trigpoly`, rational arithmetic): the
   derived graph's cancellations are gone before any interval is formed,
   entries that are 0 in truth are the constant 0, and positions that M
   and F do not depend on in truth are dropped (``dropped``: never split,
   their derivatives exactly 0 in the Christoffel sums). On puma560 this
   drops q6 (link 6 is symmetric about its axis: ``dM/dq6`` is 0 but the
   derived graph's encloses to 1.7e-3 on a cell 1/16 of the box wide) and
   closes every d[i] to 5 % in about 12000 cells, against 0 of 6 in 31743 before.

Per cell ``U x V`` with centre ``c`` (positions) and offsets ``d_t = u_t - c_t``:

1. at ``c`` (point enclosures), float ``Kc ~ K(c)`` and ``Kt ~ dK/du_t(c)``
   by float solves with ``M(c)`` (``Z = -M^-1 F``, ``Z_t = -M^-1 (F_t + M_t
   Z)``); any finite doubles would do, these make the rest small;
2. the linear model ``K~(u) = Kc + sum_t Kt d_t`` and the residual ``R(u) =
   F(u) + M(u) beta K~(u)``: ``R(c)`` from point enclosures, and the
   mean-value form ``R(U) in R(c) + sum_t [dR/du_t] d_t`` with ``dR/du_t =
   F_t + M_t beta K~ + M beta Kt`` enclosed on the cell (affine ``[M]``,
   ``[M_t]``, ``[F_t]``): R is second order in the offsets;
3. ``[M^-1]`` on the cell by the Krawczyk-type enclosure preconditioned by
   the midpoint inverse (:func:`dracon.verify.certify.inverse.inverse_enclosure`);
4. ``K(u) = K~(u) - beta^-1 M(u)^-1 R(u)`` (exact: ``M beta K = -F``), so
   ``K in K~(U) + [Err]``, ``[Err] = -beta^-1 [M^-1] [R]``: the inverse is
   applied to the small residual, never to F;
5. at every vertex ``v`` of ``V``: ``D(U, v) in Kc phi(v) +- sum_t |Kt
   phi(v)| |d_t| + [Err] phi(v)`` (the linear model's range is exact);
6. over ``V``: ``max_V s D_i <= max over the vertices of s D_i(U, v) + sum_j
   max(0, -s K_i,jj) w_j^2 / 4``, ``K_i,jj`` the coefficient of ``v_j^2`` in
   ``D_i`` (from ``[K]``) and ``w_j`` the width of ``V_j``;
7. the row ``y_i = |D_i|``: the larger of the bounds for ``s = +1, -1``;
8. optionally (``ldl=True``), a second enclosure intersected with steps 5
   and 6: ``K`` by the symbolic LDL^T of M (divisions by the pivots only,
   :func:`dracon.design.dynamics.spd_solve`) as one tape in affine
   arithmetic with its mean-value form (the previous method; with
   ``coriolis_of`` on the symbolic Christoffel coefficients). Per cell it is
   tighter than either alone, but costs 2.5 times a cell of steps 1-7 on
   puma560, which per CPU second does better without it (puma560, planar-3-link).

Attained values: the lower ends of point enclosures of ``|D_i|`` at ``(c,
v)`` for every vertex ``v`` of ``V`` and its centre (points of the box),
with ``K(c)`` enclosed by steps 1-4 at the point. Bisection: a position
scores its share of ``[Err]`` plus the linear model's variation along it,
a velocity its curvature term; where no bound is finite, the positions
along which M moves most.

Soundness argument
------------------
*Structure (checked when the problem is built).* ``b`` has no jumps or
kinks (no sign, fabs, comparison: Coulomb friction is rejected); the
Hessian of ``b`` in ``v`` does not depend on ``v``, and neither do ``M`` nor
the coefficients ``F`` (``casadi.depends_on``, structural). Then for every
``u``, ``b(u, .)`` equals its second-order Taylor polynomial at ``v = 0``,
which is ``sum_m F_m(u) phi_m(v)`` exactly, so ``D(u, v) = K(u) phi(v)``
wherever M is invertible. With ``coriolis_of``, the Christoffel identity
above is exact for the ``c`` of :func:`~dracon.design.dynamics.derive`
(derivatives by positions that are not box variables are 0: M does not
depend on them), and the witness of every row is re-evaluated on the
derived graph of D (below), an independent check of it.

*Exact forms.* :mod:`~dracon.verify.certify.trigpoly`'s argument: the
reduced form equals the graph's real function exactly; a form without
``s_t, c_t`` does not depend on ``u_t`` (so D does not either, as ``D =
K(u) phi(v)`` with K made of M and F); the rebuilt tape differs from the
exact form by the rounding of its coefficients to doubles, at most the
per-output widening (values and each derivative) added outward to every
enclosure of the ingredients, at points and on cells.

*Steps 1-2.* ``Kc``, ``Kt`` are fixed doubles, so ``R`` is a smooth
function (sums and products of the tape's smooth outputs) with the
derivative given; a finite enclosure of every node of the tape on the cell
shows every operation in its domain there, each enclosure contains the
exact values (affine arithmetic's invariant,
:mod:`~dracon.verify.certify.float_affine`), and the mean value theorem per
entry on the convex cell gives ``R(u) = R(c) + sum_t dR/du_t(xi) d_t`` with
``dR/du_t(xi)`` in ``[dR/du_t]``.

*Steps 3-4.* Step 3 proves every ``M(u)``, ``u`` in the cell, invertible
(its argument, :mod:`~dracon.verify.certify.inverse`) and ``M(u)^-1`` in
``[M^-1]``; then ``K(u) - K~(u) = -beta^-1 M(u)^-1 (F + M beta K~)`` holds
exactly. Where anything is not finite, the bound is ``inf``.

*Step 5.* For fixed ``v``, ``K~(u) phi(v)`` is affine in ``u``, so its
range over the box U is ``Kc phi(v) +- sum_t |Kt phi(v)| max|d_t|``; the
products are enclosed with the doubles of ``phi(v)`` rounded outward.

*Step 6.* For fixed ``u``, ``psi(t) = D_i(u, ..., v_j = t, ...)`` is a
quadratic in ``t`` with leading coefficient ``K_i,jj(u)`` (the other
coordinates fixed). On ``[l, h]``, ``psi(t) - L(t) = K_i,jj (t - l)(t - h)``
with ``L`` the chord, and ``(t - l)(t - h) in [-(h - l)^2 / 4, 0]``, so
``s psi(t) <= max(s psi(l), s psi(h)) + max(0, -s K_i,jj) (h - l)^2 / 4``.
Applying this one coordinate after the other (each leading coefficient
does not depend on the other coordinates) bounds ``s D_i`` on ``{u} x V``
by its maximum over the vertices plus the sum of the corrections;
``K_i,jj(u)`` lies in ``[K]`` for every ``u`` of the cell.

*Step 8* is the float engine's argument for the tape of K (a finite
enclosure shows every pivot nonzero on the cell, so K is C^1 there and the
mean value theorem applies per entry); the intersection of two sound
enclosures is sound.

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
from dracon.verify.certify.inverse import MatrixEnclosure, imatmul, inverse_enclosure
from dracon.verify.certify.tape import compile_sx
from dracon.verify.certify.trigpoly import trig_graph, trig_polynomials

__all__ = ["LoadProblem", "PointwiseProblem", "load_coefficients"]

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



def _in_chunks(chunk, lo, hi, comp):
    """``chunk(lo, hi, comp)`` on at most ``_CHUNK`` cells at a time, its four outputs concatenated."""
    float_ops.check_fpu()
    parts = []
    for s in range(0, lo.shape[0], _CHUNK):
        sl = slice(s, s + _CHUNK)
        parts.append(chunk(lo[sl], hi[sl], comp[sl]))
    return tuple(np.concatenate([pt[i] for pt in parts]) for i in range(4))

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

    def __init__(self, M, b, x, vidx, beta, objective, coriolis_of=None, ldl=False, exact_trig=True):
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
        if self.uidx.size == 0:
            raise ValueError("the structured load needs some position variable")
        self.Menc = MatrixEnclosure(M, x)  # the Krawczyk test of the diagnosis
        F, self.mons = load_coefficients(b, x, self.vidx)
        self.nm = len(self.mons)
        self.tri = [(i, j) for i in range(p) for j in range(i + 1)]
        self.dropped, upos = np.zeros(0, dtype=int), self.uidx
        if exact_trig:  # positions M and F do not depend on in truth (exact forms): not split, no d/du
            self.uidx, self.dropped = _positions_used(ca.vertcat(*[M[i, j] for i, j in self.tri], ca.vec(F)), x,
                                                      self.uidx)
        xu = ca.vertcat(*[x[i] for i in self.uidx])
        self.christoffel = None
        if coriolis_of is not None:
            # d/du of a dropped position is 0 (exactly): as for a position that is not a box variable
            gone = set(self.dropped.tolist())
            cof = [-1 if int(q) in gone else int(q) for q in coriolis_of]
            self.christoffel = _christoffel_rows(cof, self.uidx, self.vidx.size, p)
            dM = [ca.jacobian(M[i, j], xu) for i, j in self.tri]
            blocks = [ca.vertcat(*[dM[e][t] for e in range(len(self.tri))]) for t in range(self.uidx.size)]
        else:
            blocks = []
        # the ingredients, functions of the positions alone: the lower
        # triangle of M, (with coriolis_of) its derivatives by each position,
        # then F column-major (entry (i, m) at the offset + m * p + i)
        ing = ca.vertcat(*[M[i, j] for i, j in self.tri], *blocks, ca.vec(F))
        self._ing, self._x, self._M, self._centred_enc = ing, x, M, None
        self.ing = _Ingredients(ing, ca.vertcat(*[x[i] for i in upos]), np.isin(upos, self.uidx), exact_trig)
        self.beta = beta
        self.binv = (float_ops.round_down(1.0 / beta), float_ops.round_up(1.0 / beta))
        self.labels = [f"|D[{i}]|" for i in range(p)]
        obj = ca.SX(objective)
        if obj.numel() != p:
            raise ValueError(f"objective must have {p} entries")
        self._ffun = ca.Function("obj", [x], [ca.vec(obj)])
        self._diag = None
        self.ldl = _LdlTape(M, F, xu, beta, self.christoffel, self.tri) if ldl else None

    @property
    def ingredients(self):
        """FloatFunction of the entries of M and F on the whole box (what the diagnosis reads)."""
        if self._diag is None:
            self._diag = FloatFunction.from_expr(self._ing, self._x)
        return self._diag

    # -- the face shared_max and recheck use -------------------------------------

    def eval_float(self, x):
        return np.asarray(self._ffun(np.asarray(x, float)), float).reshape(self.m)

    def eval_points(self, X, output=None):
        """(k, len(sel)) enclosures of ``|D_i|`` at the points ``X``."""
        X = np.atleast_2d(np.asarray(X, float))
        sel = list(range(self.m)) if output is None else list(np.atleast_1d(output))
        K = self._at_points(X)[0]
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
        return _in_chunks(self._chunk, lo, hi, comp)

    def coefficients(self, X):
        """(lo, hi) of (k, p, nm): enclosures of the load's coefficients F at the (k, n) points ``X``
        (with ``coriolis_of``, the Christoffel part from ``dM/du``; step 0)."""
        Xu = np.atleast_2d(np.asarray(X, float))[:, self.uidx].T.copy()
        return self._split(*self.ing.points(Xu))[1]

    def krawczyk_test(self, lo, hi):
        """See :meth:`dracon.verify.certify.inverse.MatrixEnclosure.krawczyk_test`."""
        return self.Menc.krawczyk_test(lo, hi)

    # -- enclosures -----------------------------------------------------------

    def _split(self, lo, hi):
        """[M] (k, p, p), [F] (k, p, nm) and, if the rows hold them, their derivatives (lists over u)."""
        p, nm, nt, nu = self.p, self.nm, len(self.tri), self.uidx.size
        nd = nt * nu if self.christoffel is not None else 0
        N = nt + nd + p * nm
        M, dM, F = self._mats(lo, hi, np.arange(N), nd)
        if lo.shape[0] == N:
            return M, F, None, None
        # d/du_s of the ingredients: rows N + e * nu + s
        parts = [self._mats(lo, hi, N + np.arange(N) * nu + s, nd) for s in range(nu)]
        dMs, dFs = [pt[0] for pt in parts], [pt[2] for pt in parts]
        if self.christoffel is not None:
            for s in range(nu):
                # d/du_s of the Christoffel coefficients: the same sums of d^2 M / du_t du_s
                dFs[s] = float_ops.add(dFs[s], self._coriolis(parts[s][1]))
        if dM is not None:
            F = float_ops.add(F, self._coriolis(dM))
        return M, F, dMs, dFs

    def _mats(self, lo, hi, rows, nd):
        """[M], the list of [dM/du_t] (None without coriolis_of), [F] from the ingredient rows ``rows``."""
        k, p, nm, nt = lo.shape[1], self.p, self.nm, len(self.tri)
        a, b = lo[rows], hi[rows]

        ti = np.array([i for i, _ in self.tri])
        tj = np.array([j for _, j in self.tri])

        def sym(off):
            out = []
            for z in (a, b):
                S = np.zeros((k, p, p))
                S[:, ti, tj] = z[off:off + nt].T
                S[:, tj, ti] = z[off:off + nt].T
                out.append(S)
            return tuple(out)

        dM = [sym(nt * (1 + t)) for t in range(nd // nt)] if nd else None
        Flo = np.transpose(a[nt + nd:].reshape(nm, p, k), (2, 1, 0))
        Fhi = np.transpose(b[nt + nd:].reshape(nm, p, k), (2, 1, 0))
        return sym(0), dM, (Flo, Fhi)

    def _coriolis(self, dM):
        """(k, p, nm) Christoffel coefficients of the velocity monomials from the [dM/du_t] (step 0)."""
        k, p = dM[0][0].shape[:2]
        lo, hi = np.zeros((k, p, self.nm)), np.zeros((k, p, self.nm))
        for col, terms in self.christoffel.items():
            acc = (np.zeros((k, p)), np.zeros((k, p)))
            for coef, t, jj, rowwise in terms:
                # rowwise: entry (i, jj) of dM/du_t for every row i; else entry
                # (jj[0], jj[1]) for the row i whose position is u_t (a (k,) column)
                if rowwise:
                    e = (dM[t][0][:, :, jj], dM[t][1][:, :, jj])
                else:
                    i, a_, b_ = jj
                    z = np.zeros((k, p))
                    e = (z.copy(), z.copy())
                    e[0][:, i], e[1][:, i] = dM[t][0][:, a_, b_], dM[t][1][:, a_, b_]
                acc = float_ops.add(acc, float_ops.mulc(e, coef))
            lo[:, :, col], hi[:, :, col] = acc
        return lo, hi

    def _approx(self, M, F, dM, dF):
        """Float ``K(c)`` and ``dK/du_t(c)`` from the point enclosures (any finite doubles do: step 2)."""
        mid = lambda A: 0.5 * (A[0] + A[1])  # noqa: E731 - local one-liner
        Mm, Fm = mid(M), mid(F)
        p = self.p
        with np.errstate(all="ignore"):
            good = np.all(np.isfinite(Mm), axis=(1, 2))
            Mm = np.where(good[:, None, None], Mm, np.eye(p))
            try:
                L = np.linalg.inv(Mm)
            except np.linalg.LinAlgError:
                L = np.linalg.pinv(Mm)
            Zc = -(L @ Fm)
            Zt = [-(L @ (mid(dF[t]) + mid(dM[t]) @ Zc)) for t in range(len(dM))]
            Kc = _finite_or_zero(Zc / self.beta[None, :, None])
            Kt = [_finite_or_zero(z / self.beta[None, :, None]) for z in Zt]
        return Kc, Kt

    def _residual_at(self, M, F, Kc):
        """``R(c) = F(c) + M(c) beta Kc`` (step 3) from the point enclosures."""
        b = (self.beta[None, :, None], self.beta[None, :, None])
        return float_ops.add(F, imatmul(M, float_ops.mul(b, (Kc, Kc))))

    def _correct(self, Kl, Minv, R):
        """``Kl - beta^-1 [M^-1] [R]`` (step 4)."""
        nb = (-self.binv[1][None, :, None], -self.binv[0][None, :, None])
        return float_ops.add(Kl, float_ops.mul(nb, imatmul(Minv, R)))

    def _at_points(self, X):
        """K at the (k, n) points: (lo, hi) of (k, p, nm); and the float Kc, Kt and the point data."""
        Xu = X[:, self.uidx].T.copy()
        M, F, dM, dF = self._split(*self.ing.points(Xu))
        Kc, Kt = self._approx(M, F, dM, dF)
        Rc = self._residual_at(M, F, Kc)
        Minv, _ = inverse_enclosure(M)
        return self._correct((Kc, Kc), Minv, Rc), Kc, Kt, Rc

    def _on_cells(self, lo, hi):
        """Steps 1-4 on the cells: [K], the float Kc, Kt, the error term [Err], centres, offsets, [dR/du_t]."""
        k, n = lo.shape
        c = np.minimum(np.maximum(0.5 * (lo + hi), lo), hi)
        act = hi > lo
        d = (np.where(act, float_ops.round_down(lo - c), 0.0), np.where(act, float_ops.round_up(hi - c), 0.0))
        Kpt, Kc, Kt, Rc = self._at_points(c)
        u = self.uidx
        M, F, dM, dF = self._split(*self.ing.cells(lo[:, u].T.copy(), hi[:, u].T.copy()))
        b = (self.beta[None, :, None], self.beta[None, :, None])
        with np.errstate(all="ignore"):
            du = [(d[0][:, t, None, None], d[1][:, t, None, None]) for t in u]
            Kl = (Kc, Kc)  # the linear model K~(u) = Kc + sum_t Kt (u_t - c_t) on the cell
            for j in range(u.size):
                Kl = float_ops.add(Kl, float_ops.mul((Kt[j], Kt[j]), du[j]))
            Zl, R, dR = float_ops.mul(b, Kl), Rc, []
            for j in range(u.size):
                # dR/du_t = dF/du_t + dM/du_t beta K~(u) + M beta Kt (step 3)
                g = float_ops.add(float_ops.add(dF[j], imatmul(dM[j], Zl)), imatmul(M, float_ops.mul(b, (Kt[j], Kt[j]))))
                dR.append(g)
                R = float_ops.add(R, float_ops.mul(g, du[j]))
            Minv, ok = inverse_enclosure(M)
            if not ok.all():  # the centred form on the cells where the hull's test failed
                Minv = self._centred(Minv, ok, c, d, dM)
            zero = np.zeros_like(Kc)
            Err = self._correct((zero, zero), Minv, R)
            K = float_ops.add(Kl, Err)
        return dict(K=K, Kpt=Kpt, Kc=Kc, Kt=Kt, Err=Err, c=c, d=d, dR=dR, Minv=Minv, dM=dM)

    def _centred(self, Minv, ok, c, d, dM):
        """``[M^-1]`` where the hull's test failed (``~ok``) from M's centred form in the positions used
        (:meth:`MatrixEnclosure.centred_fill`; its Taylor forms built on first use)."""
        if self._centred_enc is None:
            xu = ca.vertcat(*[self._x[i] for i in self.uidx])
            M = self._M
            if self.dropped.size:  # positions M does not depend on in truth (exact forms): any value will do
                M = ca.substitute(M, ca.vertcat(*[self._x[i] for i in self.dropped]), ca.DM.zeros(self.dropped.size))
            self._centred_enc = MatrixEnclosure(M, xu)
        u = self.uidx
        X = (Minv[0].copy(), Minv[1].copy())
        self._centred_enc.centred_fill(X, np.flatnonzero(~ok), c[:, u], (d[0][:, u], d[1][:, u]), dM)
        return X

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

    def _chunk(self, lo, hi, comp):
        return self.bound_cells(self._on_cells(lo, hi), lo, hi, comp)

    def bound_cells(self, S, lo, hi, comp, extra=None):
        """Steps 5-7 on the cells from the steps 1-4 enclosures ``S`` (:meth:`rows_on_cells`'s results).

        ``extra(S, V)``, if given: (k, p, nV) upper bounds, added at each velocity vertex ``V``
        (k, nv, nV) to both signs' bounds before their max, of a term that is, for every
        fixed position of the cell, convex in each velocity (:class:`PointwiseProblem`).
        """
        k, n = lo.shape
        V, cv = self._vertices(lo, hi)
        phiV = self._phi(V, V)  # (k, nm, nV)
        d, u = S["d"], self.uidx
        with np.errstate(all="ignore"):
            Y = imatmul((S["Kc"], S["Kc"]), phiV)  # (k, p, nV): the linear model at the centre of U
            radius = np.zeros(Y[0].shape)
            for j, t in enumerate(u):
                # the linear model's exact range over U_t at each vertex (step 5)
                g = _mag(*imatmul((S["Kt"][j], S["Kt"][j]), phiV))
                h = float_ops.round_up(np.maximum(-d[0][:, t], d[1][:, t]))[:, None, None]
                radius = float_ops.round_up(radius + float_ops.round_up(g * h))
            ep = imatmul(S["Err"], phiV)
            ylo = float_ops.round_down(float_ops.round_down(Y[0] - radius) + ep[0])
            yhi = float_ops.round_up(float_ops.round_up(Y[1] + radius) + ep[1])
            K = S["K"]
            # the scores follow the residual form: where it has no finite
            # bound, the positions are split until M^-1 is enclosed
            blind = ~np.all(np.isfinite(ylo[np.arange(k), comp]) & np.isfinite(yhi[np.arange(k), comp]), axis=1)
            if self.ldl is not None:  # the second enclosure (step 8): intersect
                (llo, lhi), K2 = self.ldl.bounds(lo[:, u], hi[:, u], d[0][:, u], d[1][:, u], phiV)
                ylo, yhi = _meet((ylo, yhi), (llo, lhi))
                K = _meet(K, K2)
            up_pos, up_neg, vscore = self._curvature(K, lo, hi, comp)
            if extra is not None:  # step 6 holds for quadratic + convex: the chord argument is the same
                add = extra(S, V)
                yhi, ylo = float_ops.round_up(yhi + add), float_ops.round_down(ylo - add)
            ub = np.maximum(float_ops.round_up(np.max(yhi, axis=2) + up_pos),
                            float_ops.round_up(np.max(-ylo, axis=2) + up_neg))
            ub = np.where(np.isfinite(ub), ub, _INF)
        points, values = self._attained(S["Kpt"], S["c"], V, cv, phiV)
        score = self._scores(S, lo, hi, comp, phiV, vscore, blind)
        return ub, points, values, score

    def _scores(self, S, lo, hi, comp, phiV, vscore, blind):
        """(k, n) bisection scores: each position's share of the error term, the velocities' curvature terms."""
        k, n = lo.shape
        ar = np.arange(k)
        score = vscore.copy()
        with np.errstate(all="ignore"):
            A = _mag(*S["Minv"])[ar, comp] * self.binv[1][comp][:, None]  # (k, p): row comp of |beta^-1 M^-1|
            pm = np.max(_mag(*phiV), axis=2)  # (k, nm)
            for j, t in enumerate(self.uidx):
                h = np.maximum(-S["d"][0][:, t], S["d"][1][:, t])
                # the error term's share of u_t plus the linear model's
                # variation along it (both heuristics: no rounding needed)
                err = np.einsum("kp,kpm,km->k", A, _mag(*S["dR"][j]), pm)
                score[:, t] = (err + np.einsum("kpm,km->kp", np.abs(S["Kt"][j]), pm)[ar, comp]) * h
            score = np.nan_to_num(score, nan=0.0, posinf=0.0)
            # no finite bound (M^-1 not enclosed, say): shrink the spread of M
            # over the cell, the positions where M moves most first
            wM = np.zeros((k, n))
            for j, t in enumerate(self.uidx):
                wM[:, t] = np.nan_to_num(np.sum(_mag(*S["dM"][j]), axis=(1, 2)), posinf=1.0) * (hi - lo)[:, t]
            wM = np.where(np.any(wM > 0, axis=1)[:, None], wM, np.where(np.isin(np.arange(n), self.uidx), hi - lo, 0))
        blind = blind | ~np.any(score > 0, axis=1)
        return np.where(blind[:, None], wM, score)

    def _curvature(self, K, lo, hi, comp):
        """Step 6's corrections for s = +1 and -1, (k, p) each, and the velocity scores (k, n)."""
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

    def _attained(self, Kpt, c, V, cv, phiV):
        """Per cell and row, the best vertex (or the velocity centre) at the centre of U."""
        k = c.shape[0]
        Y = imatmul(Kpt, phiV)
        yc = imatmul(Kpt, self._phi(cv, cv))  # (k, p, 1)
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


class PointwiseProblem:
    """The rows ``ratio_i = (|D_i| + sum_j |E_ij| (|k_j| + rho_j)) / rho_i`` of the pointwise form
    (``METHOD.md`` section 5), ``E = beta^-1 M^-1 - I``, ``k_j = K_x1 q_j + K_x2 dq_j + K_b r_j``,
    for :func:`dracon.verify.certify.shared.shared_max`.

    Per cell: ``[D_i]``'s bound and ``[M^-1]`` are those of :class:`LoadProblem` on the cell
    (one enclosure of M^-1 serves both terms); ``|E_ij| <= mag(beta_i^-1 [M^-1]_ij - delta_ij)``;
    ``|k_j| <= mag`` of its interval (linear, so exact up to rounding). The sum of the three
    sups bounds the sup of the sum (sound; the gap it leaves where D and k peak at different
    corners closes as the cells shrink, which the scores ask for).

    Parameters
    ----------
    load : LoadProblem
        On the same variables ``x`` (the box of the ratio: positions, velocities, references).
    kcoef : (p, 3) array_like
        ``K_x1, K_x2, K_b`` of each joint.
    kvars : (p, 3) array_like of int
        Their variables' positions in ``x`` (-1 where the coefficient is 0).
    rho : (p,) array_like
    objective : casadi.SX
        (p, 1) the ratios on the derived graph (CasADi floats at witnesses).
    """

    def __init__(self, load, kcoef, kvars, rho, objective):
        self.load, self.p, self.n, self.m = load, load.p, load.n, load.p
        self.kcoef, self.kvars = np.asarray(kcoef, float), np.asarray(kvars, int)
        self.rho = np.asarray(rho, float)
        if self.kcoef.shape != (self.p, 3) or self.kvars.shape != (self.p, 3) or self.rho.size != self.p \
                or not np.all(self.rho > 0) or np.any((self.kvars < 0) & (self.kcoef != 0)):
            raise ValueError("need (p, 3) gains with a variable for every nonzero one and a positive rho")
        self.labels = [f"ratio[{i}]" for i in range(self.p)]
        self.max_of_rows = True  # the pointwise form asks for max_i sup ratio_i only (shared_max)
        self._ffun = ca.Function("ratio", [load._x], [ca.vec(ca.SX(objective))])

    def eval_float(self, x):
        return np.asarray(self._ffun(np.asarray(x, float)), float).reshape(self.m)

    def _k(self, lo, hi):
        """(k, p) mag of ``k_j`` over the (k, n) cells, rounded up."""
        acc = (np.zeros((lo.shape[0], self.p)), np.zeros((lo.shape[0], self.p)))
        for c in range(3):
            v = np.maximum(self.kvars[:, c], 0)
            term = float_ops.mul((self.kcoef[None, :, c], self.kcoef[None, :, c]), (lo[:, v], hi[:, v]))
            term = tuple(np.where(self.kvars[None, :, c] >= 0, t, 0.0) for t in term)
            acc = float_ops.add(acc, term)
        return _mag(*acc)

    def _ratios(self, dhi, Minv, kmag):
        """(k, p) upper bounds of the ratios from |D| <= dhi (k, p), [M^-1] (k, p, p), |k| <= kmag."""
        P = self.load
        b = (P.binv[0][None, :, None], P.binv[1][None, :, None])
        eye = np.eye(self.p)[None]
        with np.errstate(all="ignore"):
            E = _mag(*float_ops.sub(float_ops.mul(b, Minv), (eye, eye)))  # (k, p, p)
            w = float_ops.round_up(kmag + self.rho[None, :])  # (k, p)
            s = float_ops.round_up(np.sum(float_ops.round_up(E * w[:, None, :]), axis=2) * (1 + 2.0**-40))
            tot = float_ops.round_up(dhi + s)
            r = float_ops.round_up(tot / float_ops.round_down(self.rho)[None, :])
        return np.where(np.isfinite(r), r, _INF), E

    def eval_points(self, X, output=None):
        """(k, len(sel)) enclosures of the ratios at the points ``X`` (lower ends; upper ends rounded up)."""
        X = np.atleast_2d(np.asarray(X, float))
        sel = list(range(self.m)) if output is None else list(np.atleast_1d(output))
        P = self.load
        dlo, dhi = P.eval_points(X)
        Xu = X[:, P.uidx].T.copy()
        M = P._split(*P.ing.points(Xu))[0]
        Minv, _ = inverse_enclosure(M)
        kmag = self._k(X, X)
        up_, _ = self._ratios(dhi, Minv, kmag)
        b = (P.binv[0][None, :, None], P.binv[1][None, :, None])
        eye = np.eye(self.p)[None]
        with np.errstate(all="ignore"):
            Elo = _abs(*float_ops.sub(float_ops.mul(b, Minv), (eye, eye)))[0]
            klo = _abs(*self._kint(X))[0]
            s = np.sum(float_ops.round_down(Elo * float_ops.round_down(klo + self.rho[None, :])[:, None, :]), axis=2)
            lo_ = float_ops.round_down(float_ops.round_down(dlo + float_ops.round_down(s * (1 - 2.0**-40)))
                                       / float_ops.round_up(self.rho)[None, :])
        lo_ = np.where(np.isfinite(lo_) & np.isfinite(up_), lo_, -_INF)
        return lo_[:, sel], up_[:, sel]

    def _kint(self, X):
        acc = (np.zeros((X.shape[0], self.p)), np.zeros((X.shape[0], self.p)))
        for c in range(3):
            v = np.maximum(self.kvars[:, c], 0)
            term = float_ops.mul((self.kcoef[None, :, c], self.kcoef[None, :, c]), (X[:, v], X[:, v]))
            acc = float_ops.add(acc, tuple(np.where(self.kvars[None, :, c] >= 0, t, 0.0) for t in term))
        return acc

    def rows_on_cells(self, lo, hi, comp):
        """As :meth:`LoadProblem.rows_on_cells`, for the ratios."""
        return _in_chunks(self._chunk, lo, hi, comp)

    def _magE(self, Minv):
        """(k, p, p) upper bounds of |E_ij| = |beta_i^-1 M^-1_ij - delta_ij| from [M^-1]."""
        P = self.load
        b = (P.binv[0][None, :, None], P.binv[1][None, :, None])
        eye = np.eye(self.p)[None]
        with np.errstate(all="ignore"):
            return _mag(*float_ops.sub(float_ops.mul(b, Minv), (eye, eye)))

    def _extra(self, lo, hi):
        """``extra`` of :meth:`LoadProblem.bound_cells`: at each velocity vertex, sum_j |E_ij| (|k_j| + rho_j)
        with ``|k_j|`` the mag of its interval over the cell's q_j, r_j and dq_j at the vertex
        (convex in dq_j: an absolute value of an affine function)."""
        vpos = {int(x): i for i, x in enumerate(self.load.vidx)}

        def extra(S, V):
            E = self._magE(S["Minv"])  # (k, p, p)
            k, nV = V.shape[0], V.shape[2]
            acc = (np.zeros((k, self.p, nV)), np.zeros((k, self.p, nV)))
            for c in range(3):
                for j in range(self.p):
                    t, g = self.kvars[j, c], self.kcoef[j, c]
                    if t < 0 or g == 0:
                        continue
                    x = (V[:, vpos[t]], V[:, vpos[t]]) if t in vpos else (lo[:, t, None], hi[:, t, None])
                    term = float_ops.mul((g, g), x)
                    acc[0][:, j], acc[1][:, j] = float_ops.add((acc[0][:, j], acc[1][:, j]), term)
            w = float_ops.round_up(_mag(*acc) + self.rho[None, :, None])  # (k, p_j, nV)
            with np.errstate(all="ignore"):
                prod = float_ops.round_up(E[:, :, :, None] * w[:, None, :, :])  # (k, i, j, nV)
                return float_ops.round_up(np.sum(prod, axis=2) * (1 + 2.0**-40))
        return extra

    def _chunk(self, lo, hi, comp):
        P = self.load
        S = P._on_cells(lo, hi)
        tot, pts, _, score = P.bound_cells(S, lo, hi, comp, extra=self._extra(lo, hi))
        E = self._magE(S["Minv"])
        with np.errstate(all="ignore"):
            ub = float_ops.round_up(tot / float_ops.round_down(self.rho)[None, :])
        ub = np.where(np.isfinite(ub), ub, _INF)
        ar = np.arange(lo.shape[0])
        pts = pts.reshape(lo.shape[0], self.p, self.n)[ar, comp]  # per cell, the point of its row
        vals = self.eval_points(pts)[0]
        # the E terms' positions: d(M^-1)/du_t = -M^-1 (dM/du_t) M^-1, so the spread of row comp of
        # [E] along u_t is about |M^-1| |dM/du_t| |M^-1| w_t (heuristic, no rounding needed)
        with np.errstate(all="ignore"):
            A = _mag(*S["Minv"])
            wk = (self._k(lo, hi) + self.rho[None, :]) * P.binv[1][comp][:, None] / self.rho[comp][:, None]
            for j, t in enumerate(P.uidx):
                G = np.einsum("kp,kpq,kqr->kr", A[ar, comp], _mag(*S["dM"][j]), A)  # (k, p)
                score[:, t] += np.nan_to_num(np.sum(G * wk, axis=1) * (hi - lo)[:, t], nan=0.0, posinf=0.0)
        # the k terms' variables: split where |E_ij| |K| w / rho_i is large (heuristic, no rounding needed)
        with np.errstate(all="ignore"):
            wE = np.nan_to_num(E[ar, comp] / self.rho[comp][:, None], nan=0.0, posinf=0.0)  # (k, p)
            for c in range(3):
                for j in range(self.p):
                    t = self.kvars[j, c]
                    if t >= 0:
                        score[:, t] += wE[:, j] * abs(self.kcoef[j, c]) * (hi - lo)[:, t]
        return ub, pts, vals, score


class _Ingredients:
    """The tape of the ingredients (value and Jacobian in the positions, rows ``N + e nu + t`` for
    d(entry e)/du_t); with ``exact_trig``, rebuilt from their exact reduced trigonometric forms
    (:mod:`dracon.verify.certify.trigpoly`) where the graph is a trigonometric polynomial, every
    enclosure widened by the rounding of the forms' coefficients to doubles."""

    def __init__(self, ing, xall, used, exact_trig):
        # xall: every position symbol the graph may name; used: (len(xall),) the ones kept
        xu = ca.vertcat(*[xall[t] for t in np.flatnonzero(used)])
        nu, N = int(xu.numel()), int(ing.numel())
        self.widen, self.exact = None, False
        if exact_trig:
            try:
                forms = trig_polynomials(ca.Function("ing", [xall], [ing]))
            except ValueError:  # not a trigonometric polynomial (a prismatic joint, say): the graph as it is
                forms = None
            if forms is not None:
                # the forms do not name the dropped positions (their reduced forms have none of them)
                ing, w, dw = trig_graph(forms, xall)
                self.widen = np.concatenate([w, dw[:, used].reshape(-1)])[:, None]  # (N (1 + nu), 1)
                self.exact = True
            elif not np.all(used):
                raise ValueError("positions dropped by exact forms the ingredients do not have")
        self.fun = FloatFunction.from_expr(ing, xu)
        self.kern = self.fun.kernel(tuple(range(N)))
        self.nu = nu
        if not self.kern.smooth or self.fun.n_params:
            raise ValueError("M or the load's coefficients have jumps")

    def _widened(self, lo, hi):
        if self.widen is None:
            return lo, hi
        with np.errstate(invalid="ignore"):
            return float_ops.round_down(lo - self.widen), float_ops.round_up(hi + self.widen)

    def points(self, Xu):
        """Point enclosures (rows as above) at the (nu, k) points ``Xu``."""
        return self._widened(*self.kern.full.run(Xu, Xu))

    def cells(self, ulo, uhi):
        """Affine enclosures on the (nu, k) cells ``[ulo, uhi]``."""
        return self._widened(*run_affine(self.kern.full, ulo, uhi, self.nu))


def _positions_used(ing, x, uidx):
    """(uidx', dropped): the positions of ``uidx`` the (n_out, 1) SX ``ing`` depends on by its exact
    reduced trigonometric forms (all of them where it is not a trigonometric polynomial), and the others."""
    xu = ca.vertcat(*[x[i] for i in uidx])
    try:
        used = trig_polynomials(ca.Function("ing0", [xu], [ing])).depends()
    except ValueError:
        return uidx, np.zeros(0, dtype=int)
    if not np.any(used):  # M and F constant: keep one position so the cell machinery has one
        used[0] = True
    return uidx[used], uidx[~used]


class _LdlTape:
    """Step 8: ``K = -beta^-1 M^-1 F`` by the symbolic LDL^T of the derived M (divisions by the pivots
    only), as one float tape in the positions, in affine arithmetic with its mean-value form."""

    def __init__(self, M, F, xu, beta, christoffel, tri):
        p = M.shape[0]
        if christoffel is not None:
            F = F + _christoffel_sx(M, xu, christoffel, p, F.shape[1])
        K = -ca.diag(ca.DM(1.0 / beta)) @ spd_solve(M, F)
        self.p, self.nm, self.nu = p, F.shape[1], int(xu.numel())
        self.fun = FloatFunction.from_expr(K, xu)
        self.kern = self.fun.kernel(tuple(range(p * self.nm)))
        if not self.kern.smooth:
            raise ValueError("the load's coefficients have jumps")

    def _matrix(self, flat_lo, flat_hi):
        k = flat_lo.shape[1]
        shape = (self.nm, self.p, k)
        return (np.transpose(flat_lo.reshape(shape), (2, 1, 0)), np.transpose(flat_hi.reshape(shape), (2, 1, 0)))

    def bounds(self, ulo, uhi, dlo, dhi, phiV):
        """(lo, hi) of D at the vertices (k, p, nV) and [K] (k, p, nm) on the position cells ``[ulo, uhi]``
        with centred offsets ``[dlo, dhi]`` (k, nu)."""
        nK, nu = self.p * self.nm, self.nu
        c = np.minimum(np.maximum(0.5 * (ulo + uhi), ulo), uhi)
        Kc = self._matrix(*self.kern.val.run(c.T.copy(), c.T.copy()))
        Flo, Fhi = run_affine(self.kern.full, ulo.T.copy(), uhi.T.copy(), nu)
        K = self._matrix(Flo[:nK], Fhi[:nK])
        Y = imatmul(Kc, phiV)
        radius = np.zeros(Y[0].shape)
        mv = Kc
        for t in range(nu):
            rows = [nK + e * nu + t for e in range(nK)]
            dK = self._matrix(Flo[rows], Fhi[rows])
            dt = (dlo[:, t, None, None], dhi[:, t, None, None])
            mv = float_ops.add(mv, float_ops.mul(dK, dt))
            h = float_ops.round_up(np.maximum(-dlo[:, t], dhi[:, t]))[:, None, None]
            radius = float_ops.round_up(radius + float_ops.round_up(_mag(*imatmul(dK, phiV)) * h))
        K = _meet(K, mv)
        Ymv = (float_ops.round_down(Y[0] - radius), float_ops.round_up(Y[1] + radius))
        return _meet(imatmul(K, phiV), Ymv), K


def _meet(a, b):
    """Intersection of two enclosures, each side taken where it is finite (both contain the exact values)."""
    lo = np.where(np.isfinite(b[0]), np.maximum(a[0], b[0]), a[0])
    hi = np.where(np.isfinite(b[1]), np.minimum(a[1], b[1]), a[1])
    return lo, hi


def _christoffel_sx(M, xu, christoffel, p, nm):
    """(p, nm) SX: the Christoffel coefficients of :func:`_christoffel_rows` from the symbolic dM/du_t."""
    dM = [ca.jacobian(ca.vec(M), xu[t]) for t in range(int(xu.numel()))]
    dM = [ca.reshape(g, p, p) for g in dM]
    cols = [ca.SX.zeros(p, 1) for _ in range(nm)]
    for col, terms in christoffel.items():
        acc = ca.SX.zeros(p, 1)
        for coef, t, jj, rowwise in terms:
            if rowwise:
                acc = acc + coef * dM[t][:, jj]
            else:
                i, a_, b_ = jj
                e = ca.SX.zeros(p, 1)
                e[i] = dM[t][a_, b_]
                acc = acc + coef * e
        cols[col] = acc
    return ca.horzcat(*cols)


def _christoffel_rows(qpos, uidx, nv, p):
    """For each velocity monomial column, the terms ``(coef, t, jj, rowwise)`` of its Christoffel coefficient.

    ``c_i = sum_jk (d_j M_ik - d_i M_jk / 2) v_j v_k`` (``d_j`` the derivative
    by the position of velocity ``j``, 0 where that position is not a box
    variable: M does not depend on it): the coefficient of ``v_j^2`` is
    ``d_j M_ij - d_i M_jj / 2``, of ``v_j v_k`` (j < k) ``d_k M_ij + d_j M_ik -
    d_i M_jk``. ``rowwise`` terms take column ``jj`` of ``dM/du_t`` for every
    row; the others the entry ``(a, b)`` for the one row ``i`` whose position is ``u_t``.
    """
    qpos = [int(q) for q in qpos]
    if len(qpos) != nv or nv != p:
        raise ValueError("coriolis_of needs one position index (or -1) per velocity, as many as joints")
    tpos = {int(x): t for t, x in enumerate(uidx)}
    if any(q >= 0 and q not in tpos for q in qpos):
        raise ValueError("coriolis_of names a position that is not a box variable")
    tq = [tpos.get(q) for q in qpos]  # u index of joint j's position, or None
    mons = [()] + [(j,) for j in range(nv)] + [(j, k) for j in range(nv) for k in range(j, nv)]
    out = {}
    for col, mon in enumerate(mons):
        if len(mon) != 2:
            continue
        j, k = mon
        terms = []
        if j == k:
            if tq[j] is not None:
                terms.append((1.0, tq[j], j, True))
            terms += [(-0.5, tq[i], (i, j, j), False) for i in range(p) if tq[i] is not None]
        else:
            if tq[k] is not None:
                terms.append((1.0, tq[k], j, True))
            if tq[j] is not None:
                terms.append((1.0, tq[j], k, True))
            terms += [(-1.0, tq[i], (i, j, k), False) for i in range(p) if tq[i] is not None]
        out[col] = terms
    return out


def _finite_or_zero(A):
    return np.where(np.isfinite(A), A, 0.0)


def _mag(lo, hi):
    return np.maximum(np.abs(lo), np.abs(hi))


def _abs(lo, hi):
    """|y| for intervals: (mig, mag)."""
    mig = np.where(lo >= 0, lo, np.where(hi <= 0, -hi, 0.0))
    bad = ~(np.isfinite(lo) & np.isfinite(hi))
    return np.where(bad, -_INF, mig), np.where(bad, _INF, _mag(lo, hi))
