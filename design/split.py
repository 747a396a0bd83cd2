"""Decentralized split (2-3) to (2-8) and the workspace quantities it needs.

With beta = diag(beta_1..beta_n) > 0 the plant is, exactly (docs/method.md s.2),

    q'' = beta [tau + E(q) tau + D(q, q')],
    E = beta^-1 M^-1 - I,   D = -beta^-1 M^-1 (c + g),

and joint i is x_i' = A x_i + b_i (u_i + eta_i) with A = [[0, 1], [0, 0]],
b_i = [0, beta_i]^T. The matching condition (2-7a) is sup ||E(q)|| < 1 over
the workspace.

Workspace sups here come from multi-start local optimization (CasADi nlpsol
with IPOPT) seeded by a quasi-random sample: the value returned is attained
at the returned configuration, so it is a lower bound on the true sup (an
upper bound on the true inf). Certified enclosures are the business of
``dracon.verify``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.optimize import minimize

__all__ = [
    "subsystem",
    "EigenRange",
    "inertia_eigen_range",
    "NormSup",
    "sup_norm_E",
    "BetaOptimal",
    "optimal_beta",
    "sample_box",
]

_IPOPT = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    "ipopt.tol": 1e-12,
    "ipopt.max_iter": 300,
}


def subsystem(beta_i):
    """Joint i's nominal subsystem (2-5a), (2-5b).

    Parameters
    ----------
    beta_i : float

    Returns
    -------
    A : (2, 2) array
    b : (2,) array
    """
    return np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([0.0, float(beta_i)])


def sample_box(lo, hi, m=256, seed=0):
    """Quasi-random points covering a box, plus its centre and (n <= 6) corners.

    Parameters
    ----------
    lo, hi : (n,) array_like
    m : int
        Number of scrambled Sobol points (rounded up to a power of two).
    seed : int

    Returns
    -------
    (k, n) array
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    n = lo.size
    from scipy.stats import qmc  # here, not at the top: the CLI's start-up needs no scipy.stats (0.3 s)

    pts = qmc.Sobol(n, scramble=True, seed=seed).random_base2(int(np.ceil(np.log2(m))))
    out = [lo + pts * (hi - lo), ((lo + hi) / 2)[None, :]]
    if n <= 6:
        grid = np.array(np.meshgrid(*[[0.0, 1.0]] * n, indexing="ij")).reshape(n, -1).T
        out.append(lo + grid * (hi - lo))
    return np.vstack(out)


def _batch(fun, *args):
    """Evaluate a casadi.Function column-wise on (k, n) arrays; list of outputs."""
    k = args[0].shape[0]
    mapped = fun.map(k)
    res = mapped(*[np.asarray(a, float).T for a in args])
    return res


@dataclass(frozen=True, repr=False)
class EigenRange:
    """Range of the eigenvalues of M(q) over a joint-position box.

    Attributes
    ----------
    min, max : float
        Smallest lambda_min and largest lambda_max found (attained values).
    argmin, argmax : (n,) array
        Configurations where they are attained.
    method : str
    """

    min: float
    max: float
    argmin: np.ndarray
    argmax: np.ndarray
    method: str = "multi-start IPOPT on the Rayleigh quotient, Sobol-seeded"

    @property
    def condition(self):
        """lambda_max / lambda_min over the box."""
        return self.max / self.min

    def __repr__(self):
        return (f"<EigenRange [{self.min:.6g}, {self.max:.6g}], min at q = {_short(self.argmin)}, "
                f"max at q = {_short(self.argmax)}>")


def _multistart(f, x, g, lbx, ubx, starts, sign):
    """Minimize sign*f subject to g == 0 from several starts.

    Returns (f, x) at the best converged start (f unsigned), or (nan, None).
    """
    solver = ca.nlpsol("s", "ipopt", {"x": x, "f": sign * f, "g": g}, _IPOPT)
    ng = g.numel()
    best = (np.inf, None)
    for x0 in starts:
        sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=np.zeros(ng), ubg=np.zeros(ng))
        xs = np.array(sol["x"]).ravel()
        gv = np.array(sol["g"]).ravel()
        if not np.all(np.isfinite(xs)) or np.max(np.abs(gv), initial=0) > 1e-8:
            continue
        val = float(sol["f"])
        if val < best[0]:
            best = (val, xs)
    return (sign * best[0], best[1]) if best[1] is not None else (np.nan, None)


def inertia_eigen_range(dyn, q_lo, q_hi, n_samples=256, n_starts=8, seed=0):
    """Smallest and largest eigenvalue of M(q) over the box ``q_lo <= q <= q_hi``.

    lambda_min = min over (q, v), |v| = 1, of v^T M(q) v (and max for
    lambda_max): a smooth problem solved by IPOPT from the ``n_starts`` best
    of ``n_samples`` quasi-random configurations.

    Parameters
    ----------
    dyn : Dynamics
    q_lo, q_hi : (n,) array_like
    n_samples, n_starts, seed : int

    Returns
    -------
    EigenRange
    """
    n = dyn.n
    q_lo, q_hi = np.asarray(q_lo, float), np.asarray(q_hi, float)
    pts = sample_box(q_lo, q_hi, n_samples, seed)
    Ms = np.array(_batch(dyn.M, pts)).reshape(n, n, -1, order="F").transpose(2, 0, 1)
    Ms = 0.5 * (Ms + Ms.transpose(0, 2, 1))
    w, V = np.linalg.eigh(Ms)
    q, v = dyn.q, ca.SX.sym("v", n)
    rq = ca.bilin(dyn.M_expr, v, v)
    x = ca.vertcat(q, v)
    lbx = np.r_[q_lo, -2 * np.ones(n)]
    ubx = np.r_[q_hi, 2 * np.ones(n)]
    out = {}
    for which, col, sign in (("min", 0, 1.0), ("max", -1, -1.0)):
        vals = w[:, col]
        order = np.argsort(sign * vals)[:n_starts]
        starts = [np.r_[pts[k], V[k, :, col]] for k in order]
        val, xs = _multistart(rq, x, ca.vertcat(ca.dot(v, v) - 1), lbx, ubx, starts, sign)
        k0 = order[0]
        if xs is None or not sign * val < sign * vals[k0]:
            out[which] = (float(vals[k0]), pts[k0].copy())
        else:
            qs = np.clip(xs[:n], q_lo, q_hi)
            # Report the eigenvalue at the returned point, recomputed directly.
            lam = np.linalg.eigvalsh(np.array(dyn.M(qs)))[col]
            out[which] = (float(lam), qs)
    return EigenRange(out["min"][0], out["max"][0], out["min"][1], out["max"][1])


@dataclass(frozen=True, repr=False)
class NormSup:
    """sup over a box of ||E(q)||_2 for a given beta (attained value).

    Attributes
    ----------
    value : float
    argmax : (n,) array
    beta : (n,) array
    """

    value: float
    argmax: np.ndarray
    beta: np.ndarray

    @property
    def satisfied(self):
        """Matching condition (2-7a): sup ||E||_2 < 1."""
        return self.value < 1.0

    def __repr__(self):
        return (f"<NormSup sup ||E||_2 = {self.value:.6g} at q = {_short(self.argmax)} "
                f"for beta = {_short(self.beta)}>")


def _norm2_E(dyn, pts, beta):
    n = dyn.n
    bet = np.tile(np.asarray(beta, float), (pts.shape[0], 1))
    Es = np.array(_batch(dyn.E, pts, bet)).reshape(n, n, -1, order="F").transpose(2, 0, 1)
    return Es, np.linalg.norm(Es, 2, axis=(1, 2))


class _NormsAtPoints:
    """max ||E(q)||_2 over a fixed set of configurations, for many beta.

    E = beta^-1 M^-1 - I (2-4) is linear in 1/beta, so M^-1 is evaluated
    once per configuration and each beta costs a division and the singular
    values. M^-1 comes from the same LDL^T graph that ``dyn.E`` holds
    (:func:`~dracon.design.dynamics.spd_solve`), and E is formed with the
    floating-point operations CasADi's simplification leaves in ``dyn.E``:
    ``fl(m_ij / beta_i)``, but ``fl(fl(1/beta_i) / d)`` where
    ``m_ij = 1/d`` (``(1/beta) * (1/d)`` becomes ``(1/beta) / d``), minus 1
    on the diagonal. :meth:`exact` confirms it bit for bit against
    ``dyn.E``; where it does not, ``dyn.E`` itself is evaluated (the
    numbers never change, only the time).
    """

    def __init__(self, dyn, pts):
        from .dynamics import spd_solve

        n = dyn.n
        minv = spd_solve(dyn.M_expr, ca.SX.eye(n))
        entries, self.inv, self.sign = [], np.zeros((n, n), bool), np.ones((n, n))
        for i in range(n):
            for j in range(n):
                e = minv[i, j]
                if e.is_op(ca.OP_NEG) and e.dep(0).is_op(ca.OP_INV):
                    e, self.sign[i, j] = e.dep(0), -1.0
                if e.is_op(ca.OP_INV):
                    e, self.inv[i, j] = e.dep(0), True
                entries.append(e)
        # Column-major like every matrix output here, so reshape(order="F") reads it back.
        parts = ca.reshape(ca.vertcat(*[entries[i * n + j] for j in range(n) for i in range(n)]), n, n)
        self.dyn, self.pts = dyn, np.array(pts, float)
        self._fn = ca.Function("Minv_parts", [dyn.q], [parts])
        self.parts = self._eval(self.pts)

    def _eval(self, pts):
        n = self.dyn.n
        return np.array(_batch(self._fn, pts)).reshape(n, n, -1, order="F").transpose(2, 0, 1)

    def add(self, q):
        """Append one configuration (n,)."""
        q = np.asarray(q, float)[None, :]
        self.pts = np.vstack([self.pts, q])
        self.parts = np.concatenate([self.parts, self._eval(q)])

    def _E(self, beta):
        b = np.asarray(beta, float)[None, :, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            Es = np.where(self.inv, (1.0 / b) / self.parts, self.parts / b) * self.sign
        idx = np.arange(self.dyn.n)
        Es[:, idx, idx] -= 1.0
        return Es

    def exact(self, betas):
        """bool: E formed here equals ``dyn.E``'s bit for bit at every point, for each beta given."""
        return all(np.array_equal(self._E(b), _norm2_E(self.dyn, self.pts, b)[0]) for b in betas)

    def worst(self, beta):
        """float: max over the points of ||E(q)||_2 (the same value as ``_norm2_E``'s max)."""
        # np.linalg.norm(., 2, axis=(1, 2)) is exactly this: the largest singular value.
        return float(np.max(np.linalg.svd(self._E(beta), compute_uv=False), axis=-1).max())


def sup_norm_E(dyn, beta, q_lo, q_hi, n_samples=256, n_starts=8, seed=0):
    """sup over the box of ||E(q)||_2 with E = beta^-1 M^-1 - I.

    Solved as max over (q, u, v), |u| = |v| = 1, of u^T E(q) v by IPOPT from
    the best sampled configurations (their singular vectors as starts).

    Parameters
    ----------
    dyn : Dynamics
    beta : (n,) array_like
    q_lo, q_hi : (n,) array_like

    Returns
    -------
    NormSup
    """
    n = dyn.n
    beta = np.broadcast_to(np.asarray(beta, float), (n,)).copy()
    q_lo, q_hi = np.asarray(q_lo, float), np.asarray(q_hi, float)
    pts = sample_box(q_lo, q_hi, n_samples, seed)
    Es, norms = _norm2_E(dyn, pts, beta)
    order = np.argsort(-norms)[:n_starts]
    u, v = ca.SX.sym("u", n), ca.SX.sym("v", n)
    Eexpr = dyn.E(dyn.q, ca.DM(beta))
    f = ca.bilin(Eexpr, u, v)
    x = ca.vertcat(dyn.q, u, v)
    g = ca.vertcat(ca.dot(u, u) - 1, ca.dot(v, v) - 1)
    starts = []
    for k in order:
        U, _, Vt = np.linalg.svd(Es[k])
        starts.append(np.r_[pts[k], U[:, 0], Vt[0]])
    lbx = np.r_[q_lo, -2 * np.ones(2 * n)]
    ubx = np.r_[q_hi, 2 * np.ones(2 * n)]
    _, xs = _multistart(f, x, g, lbx, ubx, starts, -1.0)
    k0 = order[0]
    best_q, best = pts[k0].copy(), float(norms[k0])
    if xs is not None:
        qs = np.clip(xs[:n], q_lo, q_hi)
        nv = float(np.linalg.norm(np.array(dyn.E(qs, beta)), 2))
        if nv > best:
            best_q, best = qs, nv
    return NormSup(best, best_q, beta)


@dataclass(frozen=True, repr=False)
class BetaOptimal:
    """The beta minimizing sup ||E||_2 over the workspace.

    Attributes
    ----------
    scalar : float
        Best equal beta: (1/lambda_min + 1/lambda_max) / 2 (closed form).
    scalar_norm : float
        Its sup ||E||_2 = (k - 1) / (k + 1), k = lambda_max / lambda_min.
    diagonal : (n,) array
        Best per-joint beta found by an exchange (cutting-plane) method.
    diagonal_norm : float
        Its sup ||E||_2, re-optimized over the box at the final beta.
    """

    scalar: float
    scalar_norm: float
    diagonal: np.ndarray
    diagonal_norm: float

    def __repr__(self):
        return (f"<BetaOptimal scalar {self.scalar:.6g} (sup ||E||_2 = {self.scalar_norm:.6g}), "
                f"diagonal {_short(self.diagonal)} (sup ||E||_2 = {self.diagonal_norm:.6g})>")


def _short(a):
    """Text of a vector on one line, 4 significant digits."""
    return "[" + ", ".join(f"{float(x) + 0.0:.4g}" for x in np.ravel(a)) + "]"


def optimal_beta(dyn, q_lo, q_hi, eig=None, seed=0, max_rounds=8):
    """Scalar and per-joint beta minimizing sup over the box of ||E||_2.

    The scalar optimum is closed form (docs/method.md s.2). The diagonal one
    minimizes max over a finite set S of configurations by Nelder-Mead on
    log beta, then adds the configuration where the optimizer finds the true
    sup at that beta to S, until the sampled max and the sup agree to 1e-6.

    Parameters
    ----------
    dyn : Dynamics
    q_lo, q_hi : (n,) array_like
    eig : EigenRange, optional
        Reused if given.

    Returns
    -------
    BetaOptimal
    """
    if eig is None:
        eig = inertia_eigen_range(dyn, q_lo, q_hi, seed=seed)
    lmin, lmax = eig.min, eig.max
    b_s = 0.5 * (1.0 / lmin + 1.0 / lmax)
    k = lmax / lmin
    n = dyn.n
    S = sample_box(q_lo, q_hi, 64, seed + 1)
    S = np.vstack([S, eig.argmin, eig.argmax])
    logb = np.full(n, np.log(b_s))
    sup = sup_norm_E(dyn, np.exp(logb), q_lo, q_hi, seed=seed)
    best = (sup.value, logb)  # the scalar optimum is the starting incumbent

    fast = _NormsAtPoints(dyn, S)
    if not fast.exact([np.exp(logb), np.exp(logb) * np.linspace(0.5, 2.0, n)]):
        fast = None  # a model whose E is formed otherwise: evaluate dyn.E itself

    def worst(lb):
        if fast is not None:
            return fast.worst(np.exp(lb))
        return float(np.max(_norm2_E(dyn, S, np.exp(lb))[1]))

    for _ in range(max_rounds):
        res = minimize(worst, logb, method="Nelder-Mead",
                       options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": 4000})
        logb = res.x
        sup = sup_norm_E(dyn, np.exp(logb), q_lo, q_hi, seed=seed)
        if sup.value < best[0]:
            best = (sup.value, logb)
        if sup.value - worst(logb) <= 1e-6 * max(1.0, sup.value):
            break
        S = np.vstack([S, sup.argmax])
        if fast is not None:
            fast.add(sup.argmax)
    return BetaOptimal(b_s, (k - 1) / (k + 1), np.exp(best[1]), best[0])
