"""Design helper: a per-joint beta and a rho that satisfy the pointwise form.

For a given beta the least rho of the pointwise form (METHOD.md s.5) on a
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
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from dracon.design.split import sample_box
from dracon.results import Result, jsonable

from .closed_form import linear_abs_sup
from .rho import lp_terms, lp_terms_function, pointwise_lp
from .local_search import sup_local

__all__ = ["Proposal", "propose"]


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


class _BetaSearch:
    """The objectives of the beta search on a fixed point set S.

    Both are searched within three decades of the equal beta minimizing
    sup ||E||_2 (``1e30`` outside, and where the LP is infeasible).
    """

    def __init__(self, result, opset, ab, S, scale):
        self.result, self.opset, self.ab, self.S, self.scale = result, opset, ab, S, scale
        b0 = np.log(result.beta_optimal.scalar)
        self.lb_lo, self.lb_hi = b0 - np.log(1e3), b0 + np.log(1e3)

    def outside(self, logb):
        return np.any(logb < self.lb_lo) or np.any(logb > self.lb_hi)

    def cost(self, logb):
        """sum_i (k_i + rho_i), rho the LP's least rho with the margin."""
        if self.outside(logb):
            return 1e30
        beta = np.exp(logb)
        a, B = lp_terms(self.ab, self.S, beta)
        lp = pointwise_lp(a, B, scale=self.scale)
        if not lp.feasible:
            return 1e30
        return float(np.sum(_k_sup(self.result, self.opset, beta) + lp.rho))

    def perron(self, logb):
        """The largest spectral radius of |E(q)| over the points."""
        if self.outside(logb):
            return 1e30
        _, B = lp_terms(self.ab, self.S, np.exp(logb))
        return float(np.max(np.abs(np.linalg.eigvals(B))))


def _search_beta(search, n, seed, progress):
    """Nelder-Mead over log beta from the equal beta and four spread starts.

    Returns
    -------
    best : scipy OptimizeResult
    starts : list of (n,) arrays
        The starts (after phase 1).
    """
    b0 = search.result.beta_optimal.scalar
    starts = [np.full(n, np.log(b0))]
    rng = np.random.default_rng(seed)
    starts += [np.log(b0) + rng.normal(0.0, 1.0, n) for _ in range(4)]
    # Phase 1: where the LP is infeasible the cost is flat, so first drive the
    # largest spectral radius of |E(q)| over the points below 1/(1 + margin)
    # (necessary for a finite rho) from each start.
    for idx, s in enumerate(starts):
        if search.cost(s) < 1e30:
            continue
        res = minimize(search.perron, s, method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 1e-6, "maxiter": 800})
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


def _infeasible(search, beta, tried, margin):
    """The proposal when no beta tried gives a feasible LP, with the numbers
    that show it: at each beta tried some operating point has spectral radius
    of |E(q)| >= 1/(1+margin), which rules out every finite rho."""
    S, ab = search.S, search.ab
    worst = []
    for s in tried:
        _, B = lp_terms(ab, S, np.exp(s))
        radii = np.max(np.abs(np.linalg.eigvals(B)), axis=1)
        top = int(np.argmax(radii))
        worst.append((radii[top], np.exp(s), S[top]))
    r, b, x = min(worst, key=lambda w: w[0])
    return Proposal(False, beta, None, None, _k_sup(search.result, search.opset, beta), None, margin, len(S),
                    f"no beta tried gives a finite rho by the pointwise form: the LP is infeasible on "
                    f"the sampled operating points for every one; the best beta tried, {np.round(b, 6).tolist()}, "
                    f"still has spectral radius of |E(q)| = {r:.4g} (>= {search.scale:.4g} needed below) at "
                    f"X = {np.round(x, 6).tolist()}")


def _exchange(result, opset, ab, S, beta, scale, seed, max_exchange, progress):
    """Add the worst point of the whole set until none is found.

    Returns
    -------
    rho : (n,) array or None
        None if the LP became infeasible (then ``it`` says in which round).
    S : (k, 3n) array
        The final point set.
    it : int
    """
    n = opset.n
    X = ca.SX.sym("X", 3 * n)
    rho = None
    for it in range(max_exchange):
        a, B = lp_terms(ab, S, beta)
        lp = pointwise_lp(a, B, scale=scale)
        if not lp.feasible:
            return None, S, it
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
    return rho, S, max_exchange


def propose(result, opset, margin=0.05, seed=0, max_exchange=30, progress=None):
    """Propose beta and rho that satisfy the pointwise form of METHOD.md s.5.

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

    Returns
    -------
    Proposal
    """
    n = opset.n
    ab = lp_terms_function(result)
    S = sample_box(opset.lo, opset.hi, 256, seed)
    scale = 1.0 / (1.0 + margin)
    search = _BetaSearch(result, opset, ab, S, scale)
    best, starts = _search_beta(search, n, seed, progress)
    beta = np.exp(best.x)
    if best.fun >= 1e30:
        return _infeasible(search, beta, starts + [best.x], margin)
    rho, S, it = _exchange(result, opset, ab, S, beta, scale, seed, max_exchange, progress)
    if rho is None:
        return Proposal(False, beta, None, None, _k_sup(result, opset, beta), None, margin, len(S),
                        f"the LP became infeasible after adding worst-case points (exchange round {it})")
    kk = _k_sup(result, opset, beta)
    a, B = lp_terms(ab, S, beta)
    least = pointwise_lp(a, B)
    return Proposal(True, beta, rho, least.rho if least.feasible else None, kk, kk + rho, margin, len(S),
                    f"pointwise form feasible on {len(S)} points with every ratio <= 1/(1 + {margin:g})")
