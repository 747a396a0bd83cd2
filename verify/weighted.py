"""The beta^1/2-weighted 2-norm of E, in which matching is certified for any n.

For diagonal beta = B, E = B^-1 M^-1 - I = B^-1/2 (B^-1/2 M^-1 B^-1/2 - I)
B^1/2, so ||B^1/2 E B^-1/2||_2 = max |1/mu - 1| over the eigenvalues mu of
the symmetric B^1/2 M B^1/2. It is the norm induced by the vector norm
||B^1/2 x||_2, hence a norm the method's argument (|E u| <= ||E|| |u| in a
consistent vector norm, docs/method.md s.2) can use. :mod:`dracon.verify.checks`
certifies the range of mu by showing M - L C and U C' - M positive definite
(the centred test, or Sylvester's criterion where the structured inverse does
not apply) with diagonal C >= B^-1 >= C' (:func:`inverse_beta`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

__all__ = ["WEIGHTED_WHY", "WeightedInertia", "weighted_norm_at", "inverse_beta"]


WEIGHTED_WHY = ("the beta^1/2-weighted 2-norm ||B^1/2 E B^-1/2||_2 is the norm induced by the vector norm "
                 "||B^1/2 x||_2, so sup < 1 in it is (2-7a) in an induced norm, which is what the method's argument "
                 "(|E u| <= ||E|| |u| in a consistent vector norm) uses; it equals max |1/mu - 1| over the "
                 "eigenvalues mu of B^1/2 M B^1/2, certified for any n")


@dataclass(frozen=True)
class WeightedInertia:
    """B^1/2 M B^1/2 in the shape :func:`inertia_eigen_range` reads (n, q, M, M_expr)."""

    n: int
    q: object
    M: object
    M_expr: object


def weighted_norm_at(result, q):
    """||B^1/2 E(q) B^-1/2||_2 = max |1/mu - 1| over the eigenvalues mu of B^1/2 M(q) B^1/2 (floats).

    Parameters
    ----------
    result : DesignResult
    q : (n,) array_like

    Returns
    -------
    float
    """
    bh = np.sqrt(np.asarray(result.beta, float))
    mu = np.linalg.eigvalsh(bh[:, None] * np.array(result.dynamics.M(np.asarray(q, float))) * bh[None, :])
    return float(np.max(np.abs(1.0 / mu - 1.0)))


def inverse_beta(beta, sign):
    """(n,) doubles c_i >= 1/beta_i (sign > 0) or <= 1/beta_i (sign < 0), exactly."""
    out = []
    for b in beta:
        c = 1.0 / float(b)
        exact = Fraction(1) / Fraction(float(b))
        if sign > 0 and Fraction(c) < exact:
            c = math.nextafter(c, math.inf)
        elif sign < 0 and Fraction(c) > exact:
            c = math.nextafter(c, -math.inf)
        out.append(c)
    return np.array(out)
