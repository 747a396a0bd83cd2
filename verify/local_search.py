"""Workspace sups by multi-start local optimization (attained values).

``sup_local`` maximizes a scalar CasADi expression of X over a box with
IPOPT (CasADi ``nlpsol``), started from the best points of a quasi-random
sample. The value it returns is the function evaluated exactly (in floats)
at the returned point, which lies in the box: it is attained, so it is a
lower bound on the sup. Certified upper bounds come from
:mod:`dracon.verify.certify.arb_engine`.

Non-smooth expressions (|.|, max) are searched through a smooth surrogate
(``smooth``), but the reported value is always the exact expression's.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from dracon.design.split import sample_box

__all__ = ["LocalSup", "sup_local", "smooth_abs"]

_IPOPT = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    # An objective that overflows at a trial point is IPOPT's to handle
    # (it backtracks); CasADi's "nlp_f failed: Inf detected" is noise.
    "show_eval_warnings": False,
    "ipopt.tol": 1e-10,
    "ipopt.max_iter": 200,
}


def smooth_abs(x, eps):
    """sqrt(x^2 + eps^2): a smooth stand-in for |x| used only for searching."""
    return ca.sqrt(x * x + eps * eps)


@dataclass(frozen=True)
class LocalSup:
    """An attained value of a sup.

    Attributes
    ----------
    value : float
        f(witness), exact evaluation in floating point.
    witness : (m,) array
        The point of the box where ``value`` is attained.
    starts : int
        Local solves run.
    """

    value: float
    witness: np.ndarray
    starts: int


def sup_local(X, expr, lo, hi, smooth=None, n_samples=512, n_starts=6, seed=0, extra_points=()):
    """Attained sup of ``expr`` over ``lo <= X <= hi``.

    Parameters
    ----------
    X : casadi.SX
        (m, 1) variables.
    expr : casadi.SX
        Scalar expression of X (the quantity).
    lo, hi : (m,) array_like
    smooth : casadi.SX, optional
        Smooth surrogate of ``expr`` that IPOPT maximizes instead.
    n_samples, n_starts, seed : int
    extra_points : sequence of (m,) arrays
        Further candidate points (e.g. witnesses of other checks).

    Returns
    -------
    LocalSup
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    f = ca.Function("f", [X], [expr])
    pts = sample_box(lo, hi, n_samples, seed)
    if len(extra_points):
        pts = np.vstack([pts, np.atleast_2d(np.asarray(extra_points, float))])
    vals = np.array(f.map(pts.shape[0])(pts.T)).ravel()
    vals = np.where(np.isfinite(vals), vals, -np.inf)
    order = np.argsort(-vals)
    best_v, best_x = float(vals[order[0]]), pts[order[0]].copy()
    free = hi > lo
    if not np.any(free) or n_starts <= 0:
        return LocalSup(best_v, best_x, 0)
    obj = smooth if smooth is not None else expr
    solver = ca.nlpsol("sup", "ipopt", {"x": X, "f": -obj}, _IPOPT)
    runs = 0
    # Distinct starts: skip near-duplicates of starts already used.
    used = []
    scale = np.where(free, hi - lo, 1.0)
    for k in order:
        if runs >= n_starts:
            break
        x0 = pts[k]
        if any(np.max(np.abs(x0 - u) / scale) < 1e-3 for u in used):
            continue
        used.append(x0)
        sol = solver(x0=x0, lbx=lo, ubx=hi)
        runs += 1
        xs = np.clip(np.array(sol["x"]).ravel(), lo, hi)
        v = float(f(xs))
        if np.isfinite(v) and v > best_v:
            best_v, best_x = v, xs
    return LocalSup(best_v, best_x, runs)
