"""Design helper: a per-joint beta and a rho that satisfy the pointwise form.

For a given beta the least rho of the pointwise form (docs/method.md s.5) on a
finite set S of operating points is a linear program (:func:`pointwise_lp`).
The helper

1. minimizes, over log beta (Nelder-Mead), the torque the design may ask
   for, sum_i (k_i + rho_i), with rho from the LP on S (k_i = sup
   |K_xi x_i + K_bi r_i| grows as 1/beta_i, rho falls as beta grows: the
   trade-off the paper's beta = 0.001 misses);
2. exchanges points: at the chosen beta it searches the whole operating set
   for the configuration where the LP's rho fails worst, adds it to S and
   solves again, until the optimizer finds no violation above 1e-6;
3. asks for a real margin: every ratio of the pointwise form must stay below
   1 / (1 + margin) on the points (a contraction margin, which also shapes
   the choice of beta; scaling rho afterwards would not give one when the
   E-part of the ratio is near 1), to be certified by interval branch and
   bound in :mod:`dracon.verify.checks`.

When the LP is infeasible on S for every beta tried, the helper says so: an
infeasible LP on a finite subset proves that the pointwise form has no
finite rho at that beta.

Solvers: the beta search (thousands of LPs) solves each by policy iteration
(:func:`dracon.verify.rho.least_rho`, exact up to rounding, HiGHS where it
cannot decide) on a and B evaluated from their point-only parts
(:class:`dracon.verify.rho.LPTerms`, the same doubles as the casadi
function); the exchange and the reported rho and rho_least use HiGHS
(:func:`pointwise_lp`), as :mod:`dracon.verify.checks` does. HiGHS solves the
scaled LP to its feasibility tolerance 1e-7, so its rho can sit up to about
1e-9 (relative) off the exact least rho, and some of its answers violate a
constraint by more than the 1e-9 (times max a) that :func:`pointwise_lp`
accepts, which then calls the LP infeasible: on the paper's arm 207 of the
search's 1579 LPs until this change, all feasible. The search's path, and
so beta, can therefore differ from a search on HiGHS in the last digits
(the paper's arm: beta by 1.4e-11 relative).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from dracon.design.split import sample_box
from dracon.results import Result, jsonable

from .closed_form import linear_abs_sup
from .rho import LPTerms, least_rho, lp_terms_function, pointwise_lp
from .local_search import sup_local

__all__ = ["Proposal", "propose", "rho_on_points", "solve_pointwise", "infeasible_hint", "jacobi_radius"]


@dataclass(frozen=True, repr=False)
class Proposal(Result):
    """Outcome of the design helper.

    Attributes
    ----------
    feasible : bool
    beta : (n,) array
        Best beta found (also when infeasible: the one tried last).
    rho : (n,) array or None
        Least rho on the final point set with every ratio <= 1 / (1 + margin).
    rho_least : (n,) array or None
        Least rho on the final point set without margin, at the same beta.
    k : (n,) array
        sup |K_xi x_i + K_bi r_i| at beta (certified, linear).
    torque_bound : (n,) array or None
        k + rho: a bound on |u_i - w_i| the design may command.
    margin : float
    points : int
        Size of the final point set.
    message : str
    written : str or None
        Where ``dracon propose --write`` wrote the design (None: not written).
    """

    feasible: bool
    beta: np.ndarray
    rho: np.ndarray | None
    rho_least: np.ndarray | None
    k: np.ndarray
    torque_bound: np.ndarray | None
    margin: float
    points: int
    message: str
    written: str | None = None

    def headline(self):
        beta = "[" + ", ".join(f"{b:.4g}" for b in self.beta) + "]"
        if not self.feasible:
            return f"infeasible, last beta = {beta}"
        rho = "[" + ", ".join(f"{r:.4g}" for r in self.rho) + "]"
        return f"feasible, beta = {beta}, rho = {rho}, margin {self.margin:g}, {self.points} points"

    def to_dict(self):
        """dict: the JSON form of ``dracon propose --json`` (plain values)."""
        return jsonable({
            "feasible": self.feasible,
            "beta": self.beta,
            "rho": self.rho,
            "rho_least": self.rho_least,
            "k": self.k,
            "torque_bound": self.torque_bound,
            "margin": self.margin,
            "points": self.points,
            "message": self.message,
            **({"written": self.written} if self.written is not None else {}),
        })

    def summary(self):
        """str: one ``key: value`` line per field, as ``dracon propose`` prints."""
        return "\n".join(f"{key}: {val}" for key, val in self.to_dict().items())


def _k_sup(result, opset, beta):
    n = opset.n
    q_lo, q_hi = opset.part("q")
    dq_lo, dq_hi = opset.part("dq")
    r_lo, r_hi = opset.part("r")
    out = []
    for j, jd in enumerate(result.design.joints):
        ref = jd.reference
        coef = np.array([ref.a1, ref.a2, ref.beta_m]) / beta[j]
        out.append(linear_abs_sup(coef, [q_lo[j], dq_lo[j], r_lo[j]], [q_hi[j], dq_hi[j], r_hi[j]])[0])
    return np.array(out)


def rho_on_points(result, opset, beta, margin=0.05, m=256, seed=0):
    """The least rho of the pointwise form on sampled points at a fixed beta (no exchange).

    A cheap estimate for a search over reference models (the tuner's): one
    LP on ``m`` quasi-random points of the operating set, every ratio
    <= 1 / (1 + margin). It is a value the points need, not a certified
    bound; :func:`propose` with ``beta`` given adds the exchange.

    Parameters
    ----------
    result : DesignResult
        Its reference models shape k = K_x x + K_b r.
    opset : OperatingSet
    beta : (n,) array_like
    margin : float
    m, seed : int

    Returns
    -------
    (n,) array or None
        None when the LP is infeasible at this beta (no finite rho).
    """
    ab = lp_terms_function(result)
    S = sample_box(opset.lo, opset.hi, m, seed)
    a, B = LPTerms(ab, S, split=False)(np.asarray(beta, float))
    lp = pointwise_lp(a, B, scale=1.0 / (1.0 + margin))
    return lp.rho if lp.feasible else None


def solve_pointwise(a, B, scale=1.0):
    """The pointwise form's least rho on points: :func:`least_rho`, else the LP solver.

    Parameters
    ----------
    a : (k, n) array
    B : (k, n, n) array
    scale : float

    Returns
    -------
    PointwiseLP
        From policy iteration where it decides (exact up to rounding),
        otherwise from :func:`pointwise_lp` (HiGHS).
    """
    lp = least_rho(a, B, scale=scale)
    return pointwise_lp(a, B, scale=scale) if lp is None else lp


def jacobi_radius(M):
    """Spectral radius of |diag(A)^-1 offdiag(A)| for A = M^-1 (the Jacobi radius of M^-1).

    It decides whether any beta can work at this q: for E = beta^-1 M^-1 - I
    with a positive diagonal beta, a spectral radius of |E| below 1 makes
    I - |E| an M-matrix; its diagonal 1 - |beta_i^-1 a_ii - 1| is at most
    beta_i^-1 a_ii, so beta^-1 (diag(A) - |offdiag(A)|) and hence
    diag(A) - |offdiag(A)| are M-matrices too, i.e. the Jacobi radius is
    below 1. So a Jacobi radius >= 1 means the radius of |E(q)| is >= 1 for
    every beta; below 1, beta_i = a_ii attains it at this q.

    Parameters
    ----------
    M : (n, n) array
        Inertia matrix at one configuration.

    Returns
    -------
    float
    """
    A = np.linalg.inv(np.asarray(M, float))
    d = np.diag(A)
    J = np.abs(A - np.diag(d)) / d[:, None]
    return float(np.max(np.abs(np.linalg.eigvals(J))))


def infeasible_hint(result, radius, beta, beta_bounds, x):
    """What to change when no beta gives a finite rho (the text of a Proposal's message).

    Parameters
    ----------
    result : DesignResult
    radius : float
        Least spectral radius of |E(q)| reached (the worst point's).
    beta : (n,) array
    beta_bounds : (float, float)
        The search's bounds on each beta.
    x : (3n,) array
        The worst point X = [q, dq, r].

    Returns
    -------
    str
    """
    d = result.design
    n = d.n
    q = np.asarray(x, float)[:n]
    q0 = np.array([jd.trajectory.evaluate([0.0])[0][0] for jd in d.joints])
    j_x, j_0 = (jacobi_radius(np.array(result.dynamics.M(v)).reshape(n, n)) for v in (q, q0))
    parts = [f"hint: the Jacobi radius of M^-1(q) (spectral radius of |diag(M^-1)^-1 offdiag(M^-1)|) is "
             f"{j_x:.4g} at q = {np.round(q, 4).tolist()} and {j_0:.4g} at the trajectory's start q_d(0) = "
             f"{np.round(q0, 4).tolist()}; where it is >= 1 no diagonal beta brings the spectral radius of "
             f"|E(q)| = |beta^-1 M^-1(q) - I| below 1 (dracon.verify.propose.jacobi_radius), and the "
             f"pointwise form needs it below 1/(1 + margin)"]
    at_bound = [jd.name for jd, b in zip(d.joints, beta)
                if b >= 0.999 * beta_bounds[1] or b <= 1.001 * beta_bounds[0]]
    if at_bound:
        parts.append(f"beta of joint(s) {', '.join(at_bound)} ran to the search's bound "
                     f"[{beta_bounds[0]:.3g}, {beta_bounds[1]:.3g}] (as beta grows |E| tends to I, radius 1 "
                     f"from above)")
    if j_0 >= 1.0:
        parts.append("the move itself starts where the inertia coupling is too strong, so no box containing "
                     "it can pass: the decentralized split of this arm cannot be certified by the pointwise "
                     "form; to change: the arm's mass distribution (lighter distal links or payload) or "
                     "fewer coupled joints in one design")
    else:
        parts.append("to change: shrink the position box to exclude the configurations where the Jacobi "
                     "radius of M^-1 is >= 1 (a box around the trajectory is enough for a given move), or "
                     "lighten the distal links, or lower --margin")
    return "; ".join(parts)


def propose(result, opset, margin=0.05, seed=0, max_exchange=30, progress=None, beta=None, starts=5):
    """Propose beta and rho that satisfy the pointwise form of docs/method.md s.5.

    Parameters
    ----------
    result : DesignResult
        Supplies the model, reference models and boxes (its beta is ignored).
    opset : OperatingSet
    margin : float
        Every ratio of the pointwise form must be <= 1 / (1 + margin).
    seed : int
    max_exchange : int
    progress : callable(str), optional
    beta : (n,) array_like, optional
        Keep this beta (no beta search): only rho is found, by point
        exchange (the tuner's use, where beta is chosen once).
    starts : int
        Starts of the beta search: the equal beta minimizing sup ||E||_2 and
        ``starts - 1`` spread around it (>= 1).

    Returns
    -------
    Proposal
    """
    ab = lp_terms_function(result)
    S = sample_box(opset.lo, opset.hi, 256, seed)
    if beta is not None:
        return _exchange(result, opset, ab, np.asarray(beta, float), margin, seed, max_exchange, progress, S)
    scale = 1.0 / (1.0 + margin)
    search = _BetaSearch(result, opset, LPTerms(ab, S), scale)
    best, starts = _search_beta(search, seed, progress, starts)
    beta = np.exp(best.x)
    if best.fun >= 1e30:
        # The numbers that show it: at each beta tried, some operating point
        # has spectral radius of |E(q)| >= 1/(1+margin), which rules out every
        # finite rho (the pointwise condition needs it below that everywhere).
        worst = []
        for s in starts + [best.x]:
            _, B = search.terms(np.exp(s))
            radii = np.max(np.abs(np.linalg.eigvals(B)), axis=1)
            top = int(np.argmax(radii))
            worst.append((radii[top], np.exp(s), S[top]))
        r, b, x = min(worst, key=lambda w: w[0])
        # The Proposal's beta is the best one tried (least radius), the one the message names.
        return Proposal(False, b, None, None, _k_sup(result, opset, b), None, margin, len(S),
                        f"no beta tried gives a finite rho by the pointwise form: the LP is infeasible on "
                        f"the sampled operating points for every one; the best beta tried (the beta above), "
                        f"{np.round(b, 6).tolist()}, still has spectral radius of |E(q)| = {r:.6g} "
                        f"(>= {scale:.4g} needed below) at X = {np.round(x, 6).tolist()}; "
                        + infeasible_hint(result, r, b, (np.exp(search.lb_lo), np.exp(search.lb_hi)), x))
    return _exchange(result, opset, ab, beta, margin, seed, max_exchange, progress, S)


class _BetaSearch:
    """The two objectives of the beta search over log beta, on a fixed point set.

    Log beta is kept within three decades of the equal beta minimizing
    sup ||E||_2 (outside: 1e30).

    Parameters
    ----------
    result : DesignResult
    opset : OperatingSet
    terms : LPTerms
        The pointwise form's a and B at the sampled points.
    scale : float
        1 / (1 + margin).
    """

    def __init__(self, result, opset, terms, scale):
        self.result, self.opset, self.terms, self.scale = result, opset, terms, scale
        b0 = np.log(result.beta_optimal.scalar)
        self.lb_lo, self.lb_hi = b0 - np.log(1e3), b0 + np.log(1e3)

    def outside(self, logb):
        return bool(np.any(logb < self.lb_lo) or np.any(logb > self.lb_hi))

    def cost(self, logb):
        """sum_i (k_i + rho_i) at beta = exp(logb); 1e30 where no finite rho exists on the points."""
        if self.outside(logb):
            return 1e30
        beta = np.exp(logb)
        a, B = self.terms(beta)
        lp = solve_pointwise(a, B, scale=self.scale)
        if not lp.feasible:
            return 1e30
        return float(np.sum(_k_sup(self.result, self.opset, beta) + lp.rho))

    def perron(self, logb):
        """The largest spectral radius of |E(q)| over the points at beta = exp(logb)."""
        if self.outside(logb):
            return 1e30
        _, B = self.terms(np.exp(logb))
        return float(np.max(np.abs(np.linalg.eigvals(B))))


def _search_beta(search, seed, progress, n_starts=5):
    """Phases 1 and 2 of :func:`propose`: (best Nelder-Mead result, starts)."""
    n = search.opset.n
    # Start from the equal beta that minimizes sup ||E||_2 and a few spread ones.
    b0 = search.result.beta_optimal.scalar
    starts = [np.full(n, np.log(b0))]
    rng = np.random.default_rng(seed)
    starts += [np.log(b0) + rng.normal(0.0, 1.0, n) for _ in range(4)][:max(n_starts, 1) - 1]
    # Phase 1: where the LP is infeasible the cost is flat, so first drive the
    # largest spectral radius of |E(q)| over the points below 1/(1 + margin)
    # (necessary for a finite rho) from each start.
    for idx, s in enumerate(starts):
        if search.cost(s) < 1e30:
            continue
        res = minimize(search.perron, s, method="Nelder-Mead",
                       options={"xatol": 1e-4, "fatol": 1e-6, "maxiter": 800})
        starts[idx] = res.x
        if progress:
            progress(f"beta search, phase 1: max spectral radius of |E| {res.fun:.6g}")
    best = None
    for s in starts:
        res = minimize(search.cost, s, method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 1e-6, "maxiter": 600})
        if best is None or res.fun < best.fun:
            best = res
        if progress:
            progress(f"beta search: start {len(starts)}, cost {res.fun:.6g}")
    return best, starts


def _exchange(result, opset, ab, beta, margin, seed, max_exchange, progress, S):
    """Phase 2 of :func:`propose`: the LP's rho at ``beta``, adding worst points of the whole set."""
    n = opset.n
    scale = 1.0 / (1.0 + margin)
    # Exchange: add the worst point of the whole set until none is found.
    X = ca.SX.sym("X", 3 * n)
    a, B = LPTerms(ab, S, split=False)(beta)
    if not pointwise_lp(a, B, scale=scale).feasible:
        return Proposal(False, beta, None, None, _k_sup(result, opset, beta), None, margin, len(S),
                        f"the pointwise form has no finite rho at beta = {np.round(beta, 6).tolist()}: the "
                        f"LP is infeasible on {len(S)} sampled operating points")
    for it in range(max_exchange):
        a, B = LPTerms(ab, S, split=False)(beta)
        lp = pointwise_lp(a, B, scale=scale)
        if not lp.feasible:
            return Proposal(False, beta, None, None, _k_sup(result, opset, beta), None, margin, len(S),
                            f"the LP became infeasible after adding worst-case points (exchange round {it})")
        rho = lp.rho
        worst, worst_x = 0.0, None
        a_x, B_x = ab(X, ca.DM(beta))
        lhs = a_x + ca.reshape(B_x, n, n) @ ca.DM(rho)
        for i in range(n):
            # The kinks of |.| are left to IPOPT: sup_local keeps the best of its
            # samples and local solves, evaluated exactly.
            s = sup_local(X, lhs[i] / rho[i], opset.lo, opset.hi, n_samples=256, n_starts=4, seed=seed + it)
            if s.value > worst:
                worst, worst_x = s.value, s.witness
        if progress:
            progress(f"exchange {it}: {len(S)} points, worst ratio {worst:.9f}")
        if worst <= scale * (1.0 + 1e-6):
            break
        S = np.vstack([S, worst_x])
    kk = _k_sup(result, opset, beta)
    a, B = LPTerms(ab, S, split=False)(beta)
    least = pointwise_lp(a, B)
    return Proposal(True, beta, rho, least.rho if least.feasible else None, kk, kk + rho, margin, len(S),
                    f"pointwise form feasible on {len(S)} points with every ratio <= 1/(1 + {margin:g})")
