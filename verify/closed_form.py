"""Small certificates in outward-rounded ball arithmetic (python-flint arb).

Everything here is exact in the sense of RELIABILITY.md: inputs are doubles
(entered into arb exactly), every operation returns a ball that contains the
exact result, and a comparison counts only when arb says it is certain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from flint import arb, arb_mat

__all__ = ["up", "down", "to_arb", "leading_minors_positive", "LyapunovCertificate",
           "lyapunov_certificate", "linear_abs_sup"]


def up(x):
    """A double >= every point of the ball ``x`` (inf if unbounded)."""
    if not x.is_finite():
        return math.inf
    u = x.upper()
    f = float(u)
    if not arb(f) >= u:
        f = math.nextafter(f, math.inf)
    return f


def down(x):
    """A double <= every point of the ball ``x`` (-inf if unbounded)."""
    return -up(-x)


def to_arb(a):
    """arb_mat of a (k, m) float array (every double is exact)."""
    a = np.atleast_2d(np.asarray(a, float))
    return arb_mat([[arb(float(v)) for v in row] for row in a])


def leading_minors_positive(S):
    """True only if every leading principal minor of arb_mat S is certainly > 0."""
    n = S.nrows()
    for k in range(1, n + 1):
        sub = arb_mat([[S[i, j] for j in range(k)] for i in range(k)])
        if not sub.det() > 0:
            return False
    return True


@dataclass(frozen=True)
class LyapunovCertificate:
    """Certified facts about a computed P for A_m^T P + P A_m = -Q.

    Attributes
    ----------
    P_positive : bool
        P is certainly positive definite.
    decrease : bool
        A_m^T P + P A_m is certainly negative definite (so e^T P e decreases
        along e' = A_m e), whatever the rounding in P.
    residual_upper : float
        Certified upper bound of ||A_m^T P + P A_m + Q||_F / ||Q||_F.
    """

    P_positive: bool
    decrease: bool
    residual_upper: float

    @property
    def passed(self):
        return self.P_positive and self.decrease and self.residual_upper <= 1e-10


def lyapunov_certificate(A, P, Q):
    """Check a float P against (3-4) in ball arithmetic.

    Parameters
    ----------
    A, P, Q : (k, k) arrays

    Returns
    -------
    LyapunovCertificate
    """
    Aa, Pa, Qa = to_arb(A), to_arb(P), to_arb(Q)
    R = Aa.transpose() * Pa + Pa * Aa + Qa
    k = R.nrows()
    # A sum of squared balls around 0 can reach below 0 (its exact value
    # cannot), and arb's sqrt of such a ball is NaN: bound the norm by the
    # square root of the sum's upper end instead.
    rn = arb(sum((R[i, j] * R[i, j] for i in range(k) for j in range(k)), arb(0)).upper()).sqrt()
    qn = sum((Qa[i, j] * Qa[i, j] for i in range(k) for j in range(k)), arb(0)).sqrt()
    S = -(Aa.transpose() * Pa + Pa * Aa)
    return LyapunovCertificate(leading_minors_positive(Pa), leading_minors_positive(S), up(rn / qn))


def linear_abs_sup(coef, lo, hi):
    """Certified sup over a box of |coef . x| (exact for a linear function).

    Parameters
    ----------
    coef, lo, hi : (m,) arrays

    Returns
    -------
    (float, (m,) array)
        Upper bound (outward rounded) and a maximizing corner.
    """
    coef, lo, hi = (np.asarray(a, float) for a in (coef, lo, hi))
    best = None
    for sign in (1.0, -1.0):
        corner = np.where(sign * coef >= 0, hi, lo)
        val = abs(sum((arb(float(c)) * arb(float(x)) for c, x in zip(coef, corner)), arb(0)))
        if best is None or up(val) > best[0]:
            best = (up(val), corner)
    return best
