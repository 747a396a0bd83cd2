"""Widening certified bounds by the certified difference between two graphs of a model.

The bounds of :mod:`dracon.verify.checks` on a compact graph (see
:mod:`dracon.verify.trig_model`) hold for the derived model once widened by
what the certified sup of |compact - derived| can change in each of them
(:class:`CompactSlack`); every widening is computed in arb and rounded
outward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from flint import arb

from .closed_form import down, up

__all__ = ["CompactSlack", "widen", "widen_down"]


def widen(b, slack):
    """``b`` with its certified upper end raised by ``slack`` (outward rounded)."""
    if not slack:
        return b
    return replace(b, upper=up(arb(float(b.upper)) + arb(float(slack))) if math.isfinite(b.upper) else b.upper)


def widen_down(b, slack):
    """An inf's Bound with its certified lower end lowered by ``slack``."""
    if not slack or not math.isfinite(b.lower):
        return b
    return replace(b, lower=down(arb(float(b.lower)) - arb(float(slack))))


@dataclass(frozen=True)
class CompactSlack:
    """Certified sups of |compact - derived| and what they add to each bound.

    Attributes
    ----------
    E, M : float
        sup over the set of max_ij |E_c - E_d|, max_ij |M_c - M_d|.
    D : tuple of float
        (n,) sup |D_c,i - D_d,i|.
    n : int
    """

    E: float
    M: float
    D: tuple
    n: int

    def entry(self):
        return self.E

    def row(self, weights=None):
        """Added to a row sum of |E_ij| w_j / w_i (max over i); plain row sum without weights."""
        if not self.E:
            return 0.0
        w = np.ones(self.n) if weights is None else np.asarray(weights, float)
        e = arb(float(self.E))
        return max(up(e * sum((arb(float(w[j])) / arb(float(w[i])) for j in range(self.n)), arb(0)))
                   for i in range(self.n))

    def norm2(self):
        """Added to ||E||_2 (and ||E||_F): ||Delta||_2 <= ||Delta||_F <= n max |Delta_ij|."""
        return up(arb(float(self.E)) * self.n) if self.E else 0.0

    def eig(self, scale=1.0):
        """Added to an eigenvalue of S M S (S = diag, max S^2 = ``scale``), by Weyl."""
        return up(arb(float(self.M)) * self.n * arb(float(scale))) if self.M else 0.0

    def ratio(self, rho, k):
        """Added to max_i ratio_i of the pointwise form at ``rho`` (k: sup |k_j|)."""
        if not (self.E or any(self.D)):
            return 0.0
        e, n = arb(float(self.E)), self.n
        return max(up((arb(float(self.D[i])) + e * sum((arb(float(k[j])) + arb(float(rho[j])) for j in range(n)),
                                                         arb(0))) / arb(float(rho[i]))) for i in range(n))

    def note(self):
        return ("E, D and M were enclosed on their compact (trigsimp-ed) graph and every bound widened by the "
                f"certified sup of |compact - derived| over the whole set (E {self.E:.3g}, M {self.M:.3g}, D "
                f"{', '.join(f'{x:.3g}' for x in self.D)}), so the certified ends hold for the derived model "
                "(dracon.verify.trig_model); attained values are the compact graph's")
