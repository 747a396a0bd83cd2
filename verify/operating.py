"""The operating set over which bounds are verified, and its quantities.

The operating set (docs/method.md s.5) is the design's joint-position box, its
joint-velocity box, and the reference input r over its trajectory. Every
workspace quantity is a scalar CasADi function of one stacked vector

    X = [q (n), dq (n), r (n)],

so one optimizer and one interval branch and bound serve them all.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from dracon.design.trajectory import reference_input_range
from dracon.errors import DesignError

from .trig_model import CompactModel, compact_model

__all__ = ["OperatingSet", "reference_range", "operating_set", "Quantities", "quantities", "COMPACT_MAX_JOINTS", "restrict"]

# Chains up to this many joints are certified on the compact graph (widened
# by its certified difference to the derived one). Measured on planar-3-link:
# the derived graph gives every Ebar within 0.7 % in about 1 s each, while
# the certified difference of the compact E (0.05 after 20000 cells) and D
# (5, against |D| about 2) would swamp the compact graph's tighter brackets;
# on the paper's arm the differences are 2e-7 (E) and 2e-3 relative (D).
COMPACT_MAX_JOINTS = 2


def reference_range(traj, ref):
    """Exact range of r(t) = (q_d'' - a2 q_d' - a1 q_d) / beta_m over t >= 0, widened by 1e-9.

    :func:`dracon.design.trajectory.reference_input_range` (from the
    trajectory's PPoly, the same pieces the simulation integrates).

    Parameters
    ----------
    traj : Trapezoid or Quintic
    ref : ReferenceModel

    Returns
    -------
    (float, float)
    """
    return reference_input_range(traj, ref)


@dataclass(frozen=True)
class OperatingSet:
    """Box of X = [q, dq, r].

    Attributes
    ----------
    lo, hi : (3n,) arrays
    n : int
    """

    lo: np.ndarray
    hi: np.ndarray
    n: int

    def part(self, name):
        """(lo, hi) of ``"q"``, ``"dq"`` or ``"r"``: (n,) arrays."""
        k = {"q": 0, "dq": 1, "r": 2}[name]
        s = slice(k * self.n, (k + 1) * self.n)
        return self.lo[s], self.hi[s]


def operating_set(design):
    """The operating set of a validated design.

    Parameters
    ----------
    design : Design

    Returns
    -------
    OperatingSet

    Raises
    ------
    DesignError
        For an empty, inverted or non-finite box.
    """
    q_lo, q_hi = design.q_box
    dq_lo, dq_hi = design.dq_box
    rr = np.array([reference_range(j.trajectory, j.reference) for j in design.joints])
    lo = np.r_[q_lo, dq_lo, rr[:, 0]]
    hi = np.r_[q_hi, dq_hi, rr[:, 1]]
    bad = [i for i in range(lo.size) if not (np.isfinite(lo[i]) and np.isfinite(hi[i]) and lo[i] <= hi[i])]
    if bad:
        raise DesignError([f"operating set: component {i}: [{lo[i]}, {hi[i]}] is empty or not finite" for i in bad])
    return OperatingSet(lo, hi, design.n)


@dataclass(frozen=True)
class Quantities:
    """CasADi functions of X for every workspace quantity of docs/method.md s.5.

    Attributes
    ----------
    X : casadi.SX
        (3n, 1) symbol.
    E : casadi.SX
        (n, n) E(q) for the design's beta.
    D : casadi.SX
        (n, 1) D(q, dq).
    k : casadi.SX
        (n, 1) K_xj x_j + K_bj r_j (signed).
    M : casadi.SX
        (n, n) M(q).
    compact : CompactModel or None
        The compact graph E, D and M were taken from (None: the derived
        graph). Bounds on a compact graph are widened by its certified
        difference to the derived one (:mod:`dracon.verify.trig_model`).
    """

    X: ca.SX
    E: ca.SX
    D: ca.SX
    k: ca.SX
    M: ca.SX
    compact: object = None


def quantities(result, compact=True):
    """Build the workspace quantities of a design result.

    Parameters
    ----------
    result : DesignResult
    compact : bool or CompactModel
        Use the compact (trigsimp-ed, run-time checked) expressions of
        :func:`dracon.verify.trig_model.compact_model` for E, D and M when the
        chain has at most :data:`COMPACT_MAX_JOINTS` joints; else the derived ones.
        A CompactModel (built for the design's beta) is used as given.

    Returns
    -------
    Quantities
    """
    dyn = result.dynamics
    n = dyn.n
    X = ca.SX.sym("X", 3 * n)
    q, dq, r = X[:n], X[n : 2 * n], X[2 * n :]
    # The compact model has no friction term: chains with friction use the derived D.
    if isinstance(compact, CompactModel):
        cm = compact
    else:
        cm = compact_model(result, max_joints=COMPACT_MAX_JOINTS) if compact and not dyn.has_friction else None
    if cm is not None:
        # Same function, trig identities cancelled: far tighter enclosures.
        E, D, M = ca.substitute([cm.E, cm.D, cm.M], [cm.q, cm.dq], [q, dq])
    else:
        beta = ca.DM(np.asarray(result.beta, float))
        E = dyn.E(q, beta)
        D = dyn.D(q, dq, beta)
        M = dyn.M(q)
    kx = ca.vertcat(*[ca.dot(ca.DM(g.K_x), ca.vertcat(q[j], dq[j])) for j, g in enumerate(result.joints)])
    kb = ca.vertcat(*[g.K_b * r[j] for j, g in enumerate(result.joints)])
    return Quantities(X, E, D, kx + kb, M, cm)


def restrict(expr, X, lo, hi):
    """Keep only the components of X that ``expr`` depends on."""
    dep = np.array(ca.which_depends(expr, X, 1, False), bool)
    if not dep.any():
        dep[0] = True
    idx = np.flatnonzero(dep)
    Xr = ca.SX.sym("x", idx.size)
    sub = ca.substitute(expr, X[idx.tolist()], Xr)
    mid = 0.5 * (lo + hi)
    return Xr, sub, idx, mid
