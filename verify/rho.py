"""The bound rho in its three forms (docs/method.md s.5), and boundary-layer facts (s.6).

The forms are evaluated in arb (outward rounding, doubles entered exactly)
and rounded to doubles on the safe side. Every form needs sups over the operating set. They are passed in as
numbers, so each form can be evaluated twice: with the attained values an
optimizer found (lower bounds of the sups: a rho computed from them is
*necessary* for that form, never sufficient) and with certified upper bounds
(a rho from them is *sufficient*).

- Scalar form (3-10), one rho for every joint, infinity norm:
  rho = (1 - ||E||)^-1 [||D|| + ||E|| (||K_x x|| + ||K_b r||)], needs ||E|| < 1.
- Elementwise joint-wise form: rho = (I - Ebar)^-1 (d + Ebar k), needs the
  spectral radius of Ebar < 1.
- Pointwise joint-wise form: rho works iff for all X in the set and all i,
  |D_i(X)| + sum_j |E_ij(q)| (|k_j(X)| + rho_j) <= rho_i. The least rho on a
  finite set of points is a linear program; an infeasible LP on any finite
  subset proves that no finite rho exists by this form. Its feasible set has
  a least element (below), found exactly by policy iteration
  (:func:`least_rho`, n x n solves) or by a general LP solver
  (:func:`pointwise_lp`, HiGHS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from flint import arb, arb_mat
from scipy.optimize import linprog

from .closed_form import down, to_arb, up
from .trig_model import compact_model

__all__ = [
    "scalar_form",
    "elementwise_form",
    "spectral_radius_bounds",
    "pointwise_lhs",
    "lp_terms_function",
    "lp_terms",
    "LPTerms",
    "pointwise_lp",
    "least_rho",
    "PointwiseLP",
    "boundary_layer",
    "BoundaryLayer",
]


def scalar_form(E_inf, D_inf, Kx_inf, Kb_inf, n, upward=True):
    """rho of (3-10) with infinity norms, the same for every joint.

    Computed in arb (outward rounded, every double entered exactly) and
    rounded to the double on the safe side: up for a sufficient rho (from
    certified upper bounds), down for a necessary one (from attained
    values).

    Parameters
    ----------
    E_inf : float
        sup over the set of ||E(q)||_inf (max row sum of |E_ij|).
    D_inf : float
        sup ||D||_inf = max_i sup |D_i|.
    Kx_inf, Kb_inf : float
        sup ||K_x x||_inf and sup ||K_b r||_inf.
    n : int
    upward : bool
        Round the result up (True) or down (False).

    Returns
    -------
    list of float or None
        (n,) rho, or None when E_inf >= 1 (no finite rho by this form).
    """
    if not E_inf < 1.0:
        return None
    if not all(math.isfinite(v) for v in (E_inf, D_inf, Kx_inf, Kb_inf)):
        return None
    e = arb(float(E_inf))
    rho = (arb(float(D_inf)) + e * (arb(float(Kx_inf)) + arb(float(Kb_inf)))) / (1 - e)  # (3-10)
    return [up(rho) if upward else down(rho)] * n


def spectral_radius_bounds(A):
    """Certified bounds on the spectral radius of a nonnegative matrix.

    Collatz-Wielandt: for A >= 0 and any x > 0, min_i (A x)_i / x_i <= r(A)
    <= max_i (A x)_i / x_i (the upper one is ||X^-1 A X||_inf, X = diag(x),
    an induced norm). With x the float Perron vector both ends are within
    rounding of r(A); they are evaluated in arb and rounded outward.

    Parameters
    ----------
    A : (n, n) array
        Nonnegative, finite.

    Returns
    -------
    (float, float)
        lower <= r(A) <= upper.
    """
    A = np.asarray(A, float)
    w, V = np.linalg.eig(A)
    v = np.abs(np.real(V[:, int(np.argmax(np.abs(w)))]))
    # Any positive x gives valid bounds; the floor keeps x > 0 where the
    # float eigenvector has a zero (a reducible A), at the cost of tightness.
    x = np.maximum(v, 1e-12 * max(float(v.max()), 1e-300))
    Aa, xa = to_arb(A), [arb(float(t)) for t in x]
    ratios = [sum((Aa[i, j] * xa[j] for j in range(A.shape[0])), arb(0)) / xa[i] for i in range(A.shape[0])]
    return max(down(r) for r in ratios), max(up(r) for r in ratios)


def elementwise_form(Ebar, d, k, upward=True):
    """Least rho with rho >= d + Ebar (k + rho), elementwise.

    In arb: the condition r(Ebar) < 1 by :func:`spectral_radius_bounds`,
    then the interval solve of (I - Ebar) rho = d + Ebar k. With
    ``upward`` the returned rho is rounded up and checked, in arb, to
    satisfy rho >= d + Ebar (k + rho) (it is sufficient); otherwise rounded
    down (a necessary rho from attained values).

    Parameters
    ----------
    Ebar : (n, n) array
        sup |E_ij|, entry by entry.
    d : (n,) array
        sup |D_i|.
    k : (n,) array
        sup |K_xj x_j + K_bj r_j|.
    upward : bool

    Returns
    -------
    rho : list of float or None
        None when the spectral radius of Ebar is not certainly < 1.
    radius : float
        Spectral radius of Ebar: an upper bound (``upward``) or a lower
        bound.
    """
    Ebar, d, k = (np.asarray(a, float) for a in (Ebar, d, k))
    if not (np.all(np.isfinite(Ebar)) and np.all(np.isfinite(d)) and np.all(np.isfinite(k))):
        return None, math.inf if upward else math.nan
    lo_r, hi_r = spectral_radius_bounds(Ebar)
    radius = hi_r if upward else lo_r
    if not radius < 1.0:
        return None, radius
    n = d.size
    Ea = to_arb(Ebar)
    rhs = [arb(float(d[i])) + sum((Ea[i, j] * arb(float(k[j])) for j in range(n)), arb(0)) for i in range(n)]
    IE = arb_mat([[(1 if i == j else 0) - Ea[i, j] for j in range(n)] for i in range(n)])
    try:
        sol = IE.solve(arb_mat([[r] for r in rhs]))
    except ZeroDivisionError:
        return None, radius
    if not upward:
        return [down(sol[i, 0]) for i in range(n)], radius
    # Rounding the solution up can leave (I - Ebar) rho a hair below the
    # right side; a relative lift c >= 1 restores it when d + Ebar k > 0.
    for c in ("1", "1.000000000000001", "1.00000000000001", "1.0000000000001", "1.000000000001", "1.000000001"):
        rho = [up(arb(c) * sol[i, 0]) for i in range(n)]
        ra = [arb(x) for x in rho]
        if all(ra[i] >= rhs[i] + sum((Ea[i, j] * ra[j] for j in range(n)), arb(0)) for i in range(n)):
            return rho, radius
    return None, radius


def pointwise_lhs(q, rho):
    """CasADi (n, 1) expression of the pointwise form's left sides over rho_i.

    ratio_i(X) = (|D_i| + sum_j |E_ij| (|k_j| + rho_j)) / rho_i; rho works iff
    max_i sup_X ratio_i <= 1.

    Parameters
    ----------
    q : Quantities
    rho : (n,) array_like

    Returns
    -------
    casadi.SX
    """
    rho = np.asarray(rho, float)
    n = rho.size
    out = []
    for i in range(n):
        s = ca.fabs(q.D[i])
        for j in range(n):
            s = s + ca.fabs(q.E[i, j]) * (ca.fabs(q.k[j]) + rho[j])
        out.append(s / rho[i])
    return ca.vertcat(*out)


@dataclass(frozen=True)
class PointwiseLP:
    """The least rho of the pointwise form on a finite set of points.

    Attributes
    ----------
    feasible : bool
    rho : (n,) array or None
    witness : (m,) array or None
        When infeasible: points proving it (any rho fails at one of them).
    """

    feasible: bool
    rho: np.ndarray | None
    witness: np.ndarray | None = None


def lp_terms_function(result):
    """casadi.Function ``ab(X, beta) -> (a, vec(B))`` of the pointwise form.

    At a point X the pointwise left sides are a_i(X) + sum_j B_ij(X) rho_j
    with a_i = |D_i| + sum_j |E_ij| |k_j| and B_ij = |E_ij|, where E, D and
    k = K_x x + K_b r depend on beta (K_xj = [a_mj1, a_mj2] / beta_j,
    K_bj = beta_mj / beta_j), so beta is an input.

    Parameters
    ----------
    result : DesignResult

    Returns
    -------
    casadi.Function
    """
    dyn = result.dynamics
    n = dyn.n
    X = ca.SX.sym("X", 3 * n)
    b = ca.SX.sym("beta", n)
    q, dq, r = X[:n], X[n : 2 * n], X[2 * n :]
    # The compact model has no friction term: chains with friction use the derived D.
    cm = None if dyn.has_friction else compact_model(result, symbolic_beta=True)
    if cm is not None:
        E, D = ca.substitute([cm.E, cm.D], [cm.q, cm.dq, cm.beta], [q, dq, b])
    else:
        E = dyn.E(q, b)
        D = dyn.D(q, dq, b)
    k = ca.vertcat(*[(jd.reference.a1 * q[j] + jd.reference.a2 * dq[j] + jd.reference.beta_m * r[j]) / b[j]
                     for j, jd in enumerate(result.design.joints)])
    a = ca.vertcat(*[ca.fabs(D[i]) + sum(ca.fabs(E[i, j]) * ca.fabs(k[j]) for j in range(n)) for i in range(n)])
    B = ca.vertcat(*[ca.fabs(E[i, j]) for j in range(n) for i in range(n)])  # column-major vec
    return ca.Function("ab", [X, b], [a, B], ["X", "beta"], ["a", "B"])


# casadi operations whose IEEE double result numpy reproduces exactly
# (one correctly rounded operation each, or none).
_EXACT_OPS = {
    ca.OP_ADD: np.add, ca.OP_SUB: np.subtract, ca.OP_MUL: np.multiply, ca.OP_DIV: np.divide,
    ca.OP_NEG: np.negative, ca.OP_FABS: np.abs, ca.OP_SQ: np.square, ca.OP_TWICE: lambda x: x + x,
    ca.OP_INV: lambda x: 1.0 / x, ca.OP_FMIN: np.fmin, ca.OP_FMAX: np.fmax, ca.OP_ASSIGN: lambda x: x,
}


class LPTerms:
    """a and B of the pointwise form at fixed points, for any beta.

    ``ab``'s graph is split (``casadi.extract_parametric``) into the parts
    that depend on the point only, evaluated once by casadi at all the
    points, and the rest, a few dozen operations on them and beta. When
    the rest consists of arithmetic numpy reproduces exactly (+, -, *, /,
    negation, absolute value, ...), each beta costs that many array
    operations, the same IEEE operations in the same order as ``ab``,
    hence the same doubles; the first call compares the two bit for bit
    and keeps to ``ab`` (mapped once over the points) if they differ.

    Parameters
    ----------
    ab : casadi.Function
        From :func:`lp_terms_function`.
    points : (k, 3n) array
    split : bool
        Try the split (False: always ``ab``).
    """

    def __init__(self, ab, points, split=True):
        self.points = np.asarray(points, float)
        self._ab, self._mapped = ab, None
        self._program = _split_program(ab, self.points) if split else None
        self.checked = self._program is None

    @property
    def uses_parts(self):
        """bool: whether calls are answered from the point-only parts."""
        return self._program is not None

    def exact(self, beta):
        """a (k, n) and B (k, n, n) at ``beta`` (n,) from ``ab`` itself."""
        if self._mapped is None:
            self._mapped = self._ab.map(self.points.shape[0])
        m = self.points.shape[0]
        beta = np.asarray(beta, float)
        n = beta.size
        a, B = self._mapped(self.points.T, np.tile(beta[:, None], (1, m)))
        return np.array(a).T, np.array(B).T.reshape(m, n, n, order="F")

    def fast(self, beta):
        """a and B at ``beta`` from the point-only parts (requires :attr:`uses_parts`)."""
        beta = np.asarray(beta, float)
        m, n = self.points.shape[0], beta.size
        a, B = _run_program(self._program, beta, m)
        return a, B.reshape(m, n, n, order="F")

    def __call__(self, beta):
        """a (k, n) and B (k, n, n) at ``beta`` (n,)."""
        if self._program is None:
            return self.exact(beta)
        if not self.checked:
            a, B = self.exact(beta)
            fa, fB = self.fast(beta)
            self.checked = True
            if not (np.array_equal(a, fa) and np.array_equal(B, fB)):
                self._program = None
            return a, B
        return self.fast(beta)


def _split_program(ab, points):
    """(instructions, (point-only values, points), output rows, sizes) of ``ab`` past its
    point-only parts, or None."""
    n = ab.size1_in(1)
    X, b = ca.SX.sym("X", ab.size1_in(0)), ca.SX.sym("beta", n)
    try:
        ret, syms, par = ca.extract_parametric(ab(X, b), X)
        if not par:
            return None
        P = ca.vertcat(*[ca.vec(p) for p in par])
        # X stays an input: its elements can occur bare in the rest (x / beta).
        outer = ca.Function("rest", [ca.vertcat(*[ca.vec(s) for s in syms]), X, b], ret)
    except (RuntimeError, NotImplementedError, TypeError):  # a graph casadi cannot split
        return None
    code = []
    for k in range(outer.n_instructions()):
        op, ins, outs = outer.instruction_id(k), outer.instruction_input(k), outer.instruction_output(k)
        if op == ca.OP_CONST:
            code.append((op, outs, outer.instruction_constant(k)))
        elif op in (ca.OP_INPUT, ca.OP_OUTPUT) or op in _EXACT_OPS:
            code.append((op, outs, ins))
        else:
            return None  # e.g. exp or sin of beta: libm's rounding, not numpy's, is ab's
    values = np.array(ca.Function("parts", [X], [P]).map(points.shape[0])(points.T))  # (n_par, k)
    values = (values, points.T)
    rows = [outer.sparsity_out(i).row() for i in range(outer.n_out())]
    sizes = [outer.size1_out(i) for i in range(outer.n_out())]
    return code, values, rows, sizes


def _run_program(program, beta, m):
    """Evaluate a program of :func:`_split_program` at ``beta``: (a (m, n), vec(B) (m, n*n))."""
    code, values, rows, sizes = program
    work = {}
    out = [np.zeros((m, size)) for size in sizes]
    for op, outs, arg in code:
        if op == ca.OP_INPUT:
            work[outs[0]] = beta[arg[1]] if arg[0] == 2 else values[arg[0]][arg[1]]
        elif op == ca.OP_OUTPUT:
            out[outs[0]][:, rows[outs[0]][outs[1]]] = work[arg[0]]
        elif op == ca.OP_CONST:
            work[outs[0]] = arg
        else:
            work[outs[0]] = _EXACT_OPS[op](*[work[w] for w in arg])
    return out[0], out[1]


def lp_terms(ab, points, beta):
    """a (k, n) and B (k, n, n) of the pointwise form at (k, 3n) points."""
    return LPTerms(ab, points, split=False)(beta)


def pointwise_lp(a, B, weights=None, scale=1.0):
    """Least rho (sum weighted) with a_k + B_k rho <= scale * rho at every point k.

    Parameters
    ----------
    a : (k, n) array
    B : (k, n, n) array
    weights : (n,) array, optional
        Objective weights (default ones).
    scale : float
        1 for the pointwise form itself; 1 / (1 + margin) asks every ratio
        of the form to stay below 1 / (1 + margin).

    Returns
    -------
    PointwiseLP
    """
    k, n = a.shape
    c = np.ones(n) if weights is None else np.asarray(weights, float)
    # Solve for rho / amax so that the solver's absolute feasibility tolerance
    # (1e-7 in HiGHS) is small against the data whatever its units.
    amax = float(np.max(a))
    if not np.isfinite(amax) or amax <= 0:
        return PointwiseLP(False, None)
    # (B_k - scale I) rho <= -a_k
    A_ub = (B - scale * np.eye(n)[None]).reshape(k * n, n)
    b_ub = -(a / amax).reshape(k * n)
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=[(0, None)] * n, method="highs")
    if res.status != 0:
        return PointwiseLP(False, None)
    rho = res.x * amax
    # Re-check in the original units; a rho_i of 0 would make the form's
    # ratio undefined and is never a design.
    viol = np.max(a + np.einsum("kij,j->ki", B, rho) - scale * rho[None, :])
    if np.any(rho <= 0) or viol > 1e-9 * amax:
        return PointwiseLP(False, None)
    return PointwiseLP(True, rho)


def least_rho(a, B, scale=1.0, max_iter=50):
    """Least rho with a_k + B_k rho <= scale * rho at every point k, by policy iteration.

    The LP of :func:`pointwise_lp` without an LP solver. With a >= 0 and
    B >= 0 the map T(rho)_i = max_k (a_k + B_k rho)_i / scale is monotone,
    so the feasible set {rho >= T(rho)} is closed under the entrywise min
    and has a least element rho*: the LP's unique optimum for any positive
    weights. A policy picks one point k_i per row i; its rho_pi solves the
    n x n system (scale I - B_pi) rho = a_pi. With a_pi > 0, a solution
    rho_pi > 0 shows r(B_pi) < scale (B_pi rho < scale rho), so
    (scale I - B_pi)^-1 >= 0 and every feasible rho, which satisfies
    (scale I - B_pi) rho >= a_pi, is >= rho_pi (in floats: rho_pi > 0 and
    (scale I - B_pi) rho_pi > 0 recomputed); a solution with an entry <= 0
    shows that no feasible rho exists (a feasible one would make the
    inverse nonnegative with a positive diagonal, hence rho_pi > 0), trusted
    where the condition number of the system is below 1e10. Each
    improvement step (row i moves to the point with the largest left side
    at rho_pi) raises rho_pi; when no row improves, rho_pi is feasible and
    hence rho*. Two or three solves are typical.

    Parameters
    ----------
    a : (k, n) array
        Nonnegative.
    B : (k, n, n) array
        Nonnegative.
    scale : float
        As in :func:`pointwise_lp`.
    max_iter : int

    Returns
    -------
    PointwiseLP or None
        Feasible with rho*, or infeasible (proved as above); None when the
        iteration cannot decide (a row whose a_pi is 0, an ill-conditioned
        or non-finite solve, a residual above what :func:`pointwise_lp`
        accepts, or no convergence): ask :func:`pointwise_lp`.
    """
    k, n = a.shape
    amax = float(np.max(a))
    if not np.isfinite(amax) or amax <= 0:
        return PointwiseLP(False, None)
    if not np.all(np.isfinite(B)):
        return None
    rows = np.arange(n)
    policy = np.argmax(a, axis=0)
    sI = scale * np.eye(n)
    for _ in range(max_iter):
        a_pi = a[policy, rows]
        if not np.all(a_pi > 0):
            return None
        G = sI - B[policy, rows, :]
        try:
            rho = np.linalg.solve(G, a_pi)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(rho)):
            return None
        # rho > 0 with G rho > 0, evaluated afresh, shows r(B_pi) < scale
        # whatever the solve's rounding (Collatz-Wielandt).
        if not (np.all(rho > 0) and np.all(G @ rho > 0)):
            # A sign of rho is trusted only away from singular G (r(B_pi)
            # near scale); otherwise the LP solver decides.
            if np.all(rho > 0) or not np.linalg.cond(G) < 1e10:
                return None
            return PointwiseLP(False, None)
        lhs = a + B @ rho  # (k, n): left sides at rho_pi
        best = np.argmax(lhs, axis=0)
        # A relative threshold far above rounding keeps ties from cycling.
        better = lhs[best, rows] > lhs[policy, rows] * (1.0 + 1e-12)
        if not np.any(better):
            # The same acceptance as pointwise_lp, in the original units.
            if np.max(lhs - scale * rho[None, :]) > 1e-9 * amax:
                return None
            return PointwiseLP(True, rho)
        policy = np.where(better, best, policy)
    return None


@dataclass(frozen=True)
class BoundaryLayer:
    """Facts of the boundary layer |s_i| <= delta_i for one joint (docs/method.md s.6).

    Attributes
    ----------
    ultimate_bound : float
        sqrt(rho delta lambda_max(P) / (2 lambda_min(Q) lambda_min(P))): the
        bound on ||e_i|| that V' <= -e^T Q e + rho delta / 2 gives (no w).
    gain : (2,) array
        Inside the layer psi = (rho / delta) s = gain @ e.
    e_reach : float
        Smallest ||e_i|| at which |s_i| can reach delta_i:
        delta / ||b_i^T P_i||.
    """

    ultimate_bound: float
    gain: np.ndarray
    e_reach: float


def boundary_layer(g, rho, delta):
    """Boundary-layer facts for one joint.

    Parameters
    ----------
    g : JointGains
    rho, delta : float

    Returns
    -------
    BoundaryLayer
    """
    wP = np.linalg.eigvalsh(g.P)
    wQ = np.linalg.eigvalsh(g.Q)
    ub = np.sqrt(rho * delta * wP[-1] / (2.0 * wQ[0] * wP[0]))
    bP = g.b @ g.P
    return BoundaryLayer(float(ub), (rho / delta) * bP, float(delta / np.linalg.norm(bP)))
