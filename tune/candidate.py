"""A candidate of the tuner: knobs per joint, and the design they make.

The knobs are what a control engineer turns, each per joint:

- ``w``, ``zeta``: the reference model's bandwidth and damping, poles of
  A_m at -zeta w +- w sqrt(zeta^2 - 1), i.e. a1 = -w^2, a2 = -2 zeta w and
  beta_m = w^2 (unit static gain, so r is about q_d) (3-1);
- Q = diag(w^2, 1) in (3-4), which puts s_i = b_i^T P_i e_i along
  e_i' + lambda e_i with lambda near zeta w for every w, so the boundary
  layer and the integral act on a combination of errors scaled to the
  bandwidth instead of on the velocity error alone (Q = 2 I at w = 120
  gives p12 / p22 = 0.017);
- ``layer``: inside the boundary layer psi_i = (rho_i / delta_i) s_i is a
  linear feedback on that combination; ``layer`` is its velocity gain
  relative to the reference model's, (rho / delta) beta p22 = layer *
  2 zeta w / beta, which fixes delta_i once rho_i is known (3-6);
- ``integral``: the integral signal w_i' = alpha_i s_i (3-15) gives the
  integral gain alpha beta p22 lambda on e_i; ``integral`` is that gain over
  w^3 / beta (the stiffness w^2 / beta times w), which fixes alpha_i.

beta and rho come from the design helper (:mod:`dracon.verify.propose`):
beta once for the whole search, rho per reference model.

Inside the boundary layer the law (3-13) is a PID on e_i plus the
feedforward ddq_d / beta (``K_x x + K_b r = (ddq_d + w^2 e_q + 2 zeta w
e_dq) / beta``): :func:`loop_gains` gives its velocity, position and
integral gains (c, k, k_i), and :func:`knobs_of_gains` the knobs that make
given ones. The four knobs per joint reach every (c, k, k_i) in more than
one way (the shape of Q too: Q = diag(kappa w^2, 1) with kappa = 0.3, 1 or
3 and the same (c, k, k_i) gave the same errors and, with exact velocity,
the same peaks on the paper's arm at 10 kg), so the search's last stage
steps in (c, k, k_i), along the front's ridge, instead of in the knobs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from dracon.design.gains import ReferenceModel, joint_gains

__all__ = ["Knobs", "reference_of", "q_of", "layer_delta", "integral_alpha", "candidate_result", "loop_gains",
           "knobs_of_gains"]


@dataclass(frozen=True)
class Knobs:
    """The tuner's knobs, one tuple entry per joint.

    Attributes
    ----------
    w : tuple of float
        Reference bandwidth, rad/s (> 0).
    zeta : tuple of float
        Reference damping (> 0).
    layer : tuple of float
        Boundary-layer velocity gain over the reference model's (> 0).
    integral : tuple of float
        Integral gain over w^3 / beta (> 0).
    """

    w: tuple
    zeta: tuple
    layer: tuple
    integral: tuple

    def __post_init__(self):
        for name in ("w", "zeta", "layer", "integral"):
            object.__setattr__(self, name, tuple(float(x) for x in getattr(self, name)))

    @property
    def n(self):
        return len(self.w)

    def key(self):
        """A hashable, rounded identity (for de-duplication)."""
        return tuple(tuple(round(float(x), 9) for x in v) for v in (self.w, self.zeta, self.layer, self.integral))

    def scaled(self, **factors):
        """Knobs with fields multiplied: ``scaled(w=(1.2, 1.0))`` or ``scaled(zeta=1.4)``."""
        out = {}
        for name in ("w", "zeta", "layer", "integral"):
            f = np.broadcast_to(np.asarray(factors.get(name, 1.0), float), (self.n,))
            out[name] = tuple(float(x) * float(y) for x, y in zip(getattr(self, name), f))
        return Knobs(**out)

    def to_dict(self):
        return {"w": list(self.w), "zeta": list(self.zeta), "layer": list(self.layer),
                "integral": list(self.integral)}


def reference_of(w, zeta):
    """ReferenceModel with poles of s^2 + 2 zeta w s + w^2 and unit static gain (3-1)."""
    return ReferenceModel(-w * w, -2.0 * zeta * w, w * w)


def q_of(w):
    """(2, 2) array Q = diag(w^2, 1) of (3-4)."""
    return np.diag([w * w, 1.0])


def layer_delta(gains, rho, layer, w, zeta):
    """delta_i making psi's in-layer velocity gain ``layer`` times 2 zeta w / beta.

    Parameters
    ----------
    gains : JointGains
    rho, layer, w, zeta : float

    Returns
    -------
    float
        (rho / delta) beta p22 = layer 2 zeta w / beta  =>  delta = rho beta^2 p22 / (2 layer zeta w).
    """
    b, p22 = gains.beta, float(gains.P[1, 1])
    return float(rho * b * b * p22 / (2.0 * layer * zeta * w))


def integral_alpha(gains, integral, w):
    """alpha_i giving the integral gain alpha beta p22 lambda = integral * w^3 / beta.

    lambda = p12 / p22 is the slope of s along e (s = beta p22 (e' + lambda e)).

    Parameters
    ----------
    gains : JointGains
    integral, w : float

    Returns
    -------
    float
    """
    b, p12 = gains.beta, float(gains.P[0, 1])
    return float(integral * w**3 / (b * b * p12))


def candidate_result(base, beta, knobs, rho):
    """The DesignResult of a candidate, reusing ``base``'s derived model.

    The model, its eigenvalue range and the optimal beta do not depend on
    the knobs; the matching value is ``base``'s when beta is unchanged.
    Only the gains (3-2) to (3-4) are recomputed.

    Parameters
    ----------
    base : DesignResult
        Its ``matching`` must be for ``beta`` (see :func:`with_beta`).
    beta : (n,) array
    knobs : Knobs
    rho : (n,) array
        Per joint.

    Returns
    -------
    DesignResult
    """
    d = base.design
    beta = np.asarray(beta, float)
    joints, gains = [], []
    for i, jd in enumerate(d.joints):
        w, z = knobs.w[i], knobs.zeta[i]
        ref, Q = reference_of(w, z), q_of(w)
        g = joint_gains(float(beta[i]), ref, Q)
        delta = layer_delta(g, float(rho[i]), knobs.layer[i], w, z)
        alpha = integral_alpha(g, knobs.integral[i], w)
        joints.append(replace(jd, reference=ref, Q=Q, rho=float(rho[i]), delta=delta, alpha=alpha))
        gains.append(g)
    design = replace(d, joints=tuple(joints), beta=beta.copy())
    return replace(base, design=design, beta=beta.copy(), joints=tuple(gains))


def loop_gains(knobs, beta):
    """Per joint, the in-layer PID gains (c, k, k_i) of the law the knobs make.

    With Q = diag(w^2, 1), P has p12 = 1/2 and p22 = 1 / (2 zeta w), so
    s = beta p22 (e_dq + lambda e_q) with lambda = zeta w; on e_i the law is
    ``c e_dq + k e_q + k_i int e_q`` (w contributes alpha beta p22 e_q and
    alpha beta p12 int e_q):

    - c = (1 + layer) 2 zeta w / beta (every term multiplying the velocity
      estimate, so c times its noise is the noise in u);
    - k = w^2 / beta + layer (2 zeta w / beta) lambda + k_i / lambda;
    - k_i = integral w^3 / beta.

    Parameters
    ----------
    knobs : Knobs
    beta : (n,) array

    Returns
    -------
    tuple of (float, float, float)
    """
    out = []
    for w, z, lay, integ, b in zip(knobs.w, knobs.zeta, knobs.layer, knobs.integral, np.asarray(beta, float)):
        c_ref, lam, ki = 2.0 * z * w / b, z * w, integ * w**3 / b
        out.append((float(c_ref * (1.0 + lay)), float(w * w / b + lay * c_ref * lam + ki / lam), float(ki)))
    return tuple(out)


def knobs_of_gains(gains, layer, beta):
    """Knobs making the PID gains ``gains`` with the given boundary-layer gains (inverse of :func:`loop_gains`).

    Parameters
    ----------
    gains : sequence of (c, k, k_i)
        Per joint, all > 0.
    layer : sequence of float
        Per joint, the boundary-layer gain (> 0): how c splits between the
        reference model's damping and psi.
    beta : (n,) array

    Returns
    -------
    Knobs or None
        None when no reference model makes them at that layer gain (w^2 <= 0:
        k below what psi and w already give).
    """
    w_, z_, integ = [], [], []
    for (c, k, ki), lay, b in zip(gains, layer, np.asarray(beta, float)):
        lam = c * b / (2.0 * (1.0 + lay))  # zeta w
        w2 = b * (k - lay * c / (1.0 + lay) * lam - ki / lam)
        if not (w2 > 0.0 and math.isfinite(w2)):
            return None
        w = math.sqrt(w2)
        w_.append(w)
        z_.append(lam / w)
        integ.append(ki * b / w**3)
    return Knobs(tuple(w_), tuple(z_), tuple(layer), tuple(integ))
