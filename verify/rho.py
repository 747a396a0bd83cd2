"""The bound rho in its three forms (METHOD.md s.5), and boundary-layer facts (s.6).

Every form needs sups over the operating set. They are passed in as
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
  subset proves that no finite rho exists by this form.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.optimize import linprog

from .trig_model import compact_model

__all__ = [
    "scalar_form",
    "elementwise_form",
    "pointwise_lhs",
    "lp_terms_function",
    "lp_terms",
    "pointwise_lp",
    "PointwiseLP",
    "boundary_layer",
    "BoundaryLayer",
]


def scalar_form(E_inf, D_inf, Kx_inf, Kb_inf, n):
    """rho of (3-10) with infinity norms, the same for every joint.

    Parameters
    ----------
    E_inf : float
        sup over the set of ||E(q)||_inf (max row sum of |E_ij|).
    D_inf : float
        sup ||D||_inf = max_i sup |D_i|.
    Kx_inf, Kb_inf : float
        sup ||K_x x||_inf and sup ||K_b r||_inf.
    n : int

    Returns
    -------
    list of float or None
        (n,) rho, or None when E_inf >= 1 (no finite rho by this form).
    """
    if not E_inf < 1.0:
        return None
    rho = (D_inf + E_inf * (Kx_inf + Kb_inf)) / (1.0 - E_inf)
    return [float(rho)] * n


def elementwise_form(Ebar, d, k):
    """Least rho with rho >= d + Ebar (k + rho), elementwise.

    Parameters
    ----------
    Ebar : (n, n) array
        sup |E_ij|, entry by entry.
    d : (n,) array
        sup |D_i|.
    k : (n,) array
        sup |K_xj x_j + K_bj r_j|.

    Returns
    -------
    rho : list of float or None
        None when the spectral radius of Ebar is >= 1.
    radius : float
        Spectral radius of Ebar.
    """
    Ebar, d, k = (np.asarray(a, float) for a in (Ebar, d, k))
    radius = float(np.max(np.abs(np.linalg.eigvals(Ebar))))
    if not radius < 1.0:
        return None, radius
    rho = np.linalg.solve(np.eye(len(d)) - Ebar, d + Ebar @ k)
    return rho.tolist(), radius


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


def lp_terms(ab, points, beta):
    """a (k, n) and B (k, n, n) of the pointwise form at (k, 3n) points."""
    m = points.shape[0]
    beta = np.asarray(beta, float)
    n = beta.size
    a, B = ab.map(m)(points.T, np.tile(beta[:, None], (1, m)))
    return np.array(a).T, np.array(B).T.reshape(m, n, n, order="F")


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


@dataclass(frozen=True)
class BoundaryLayer:
    """Facts of the boundary layer |s_i| <= delta_i for one joint (METHOD.md s.6).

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
