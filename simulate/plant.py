"""The simulated plant and the initial state of every run.

The simulated plant may differ from the design's (payload at the tip,
scaled link masses); the controller always keeps the nominal design, and
the computed-torque baseline keeps the nominal model.
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np

from dracon.design.dynamics import derive, spd_solve
from dracon.design.robot import Body

__all__ = ["perturbed_chain", "simulated_plant", "initial_state", "ParametricPlant", "RegularizedPlant",
           "COULOMB_LAW", "without_coulomb", "coulomb_torque"]

# The simulated plant's Coulomb friction (the design and the verifier keep F_c sign(q')).
COULOMB_LAW = "F_c q' / max(|q'|, eps): F_c sign(q') for |q'| >= eps, linear through 0 inside"


def without_coulomb(chain):
    """The chain with every joint's Coulomb friction set to 0 (armature, viscous kept)."""
    return chain.with_drives([replace(j.drive, coulomb=0.0) for j in chain.joints])


def coulomb_torque(chain, dq, eps):
    """(n, 1) SX: the regularized Coulomb friction F_c,i dq_i / max(|dq_i|, eps) (:data:`COULOMB_LAW`).

    sign(q') makes the plant's right-hand side jump at q' = 0, where a
    sticking joint chatters across it: cvodes' step size collapses
    ("too much work"). Outside |q'| < eps this is F_c sign(q') exactly;
    inside it is a viscous law of slope F_c / eps, so a joint that the
    Coulomb law would hold at rest creeps at |q'| < eps instead.
    """
    out = []
    for k, j in enumerate(chain.joints):
        fc = j.drive.coulomb
        out.append(fc * dq[k] / ca.fmax(ca.fabs(dq[k]), eps) if fc != 0 else ca.SX(0))
    return ca.vertcat(*out)


class RegularizedPlant:
    """The simulated plant with Coulomb friction regularized (:data:`COULOMB_LAW`).

    ``fd(q, dq, tau) = fd_0(q, dq, tau - f_c(dq))`` with fd_0 the forward
    dynamics of the chain without Coulomb friction: M q'' + c + g + B q' +
    f_c(q') = tau.

    Parameters
    ----------
    chain : SerialChain
    eps : float
        rad/s (> 0).

    Attributes
    ----------
    fd : casadi.Function
    chain : SerialChain
        The chain with its Coulomb friction (as given).
    eps : float
    """

    def __init__(self, chain, eps):
        self.chain, self.eps = chain, float(eps)
        base = derive(without_coulomb(chain))
        q, dq, tau = (ca.SX.sym(k, chain.n) for k in ("q", "dq", "tau"))
        ddq = base.fd(q, dq, tau - coulomb_torque(chain, dq, self.eps))
        self.fd = ca.Function("fd", [q, dq, tau], [ddq], ["q", "dq", "tau"], ["ddq"])

    @property
    def n(self):
        return self.chain.n


def perturbed_chain(chain, payload=0.0, mass_scale=1.0):
    """The chain with scaled body masses and a point mass at the tip.

    Parameters
    ----------
    chain : SerialChain
    payload : float
        kg at the origin of the last body frame (the tip of a planar chain,
        the flange of a DH chain).
    mass_scale : float or (n,) array_like
        Factor on each joint body's mass and inertia tensor (its centre of
        mass is unchanged).

    Returns
    -------
    SerialChain
    """
    scale = np.broadcast_to(np.asarray(mass_scale, float), (chain.n,))
    joints = []
    for k, j in enumerate(chain.joints):
        b = j.body
        if scale[k] != 1.0:
            b = Body(b.mass * scale[k], b.com, b.inertia * scale[k])
        if k == chain.n - 1 and payload > 0:
            b = Body.combine([b, Body(payload, np.zeros(3), np.zeros((3, 3)))])
        joints.append(replace(j, body=b))
    note = f"perturbed: mass_scale {scale.tolist()}, payload {payload:g} kg at the tip"
    return replace(chain, joints=tuple(joints), source=f"{chain.source} [{note}]".strip())


def simulated_plant(design_result, opts):
    """Dynamics: the design's own model, or the one perturbed by ``opts``.

    Parameters
    ----------
    design_result : DesignResult
    opts : SimOptions
        Its ``payload`` and ``mass_scale``.

    Returns
    -------
    Dynamics or RegularizedPlant
        ``design_result.dynamics`` itself when the options are neutral and
        the chain has no Coulomb friction; with Coulomb friction, a
        :class:`RegularizedPlant` (``opts.coulomb_eps``).
    """
    n = design_result.design.n
    chain = design_result.dynamics.chain
    neutral = opts.payload == 0.0 and np.all(opts.vector("mass_scale", n) == 1.0)
    if not neutral:
        chain = perturbed_chain(chain, opts.payload, opts.vector("mass_scale", n))
    if any(j.drive.coulomb != 0 for j in chain.joints):
        return RegularizedPlant(chain, opts.coulomb_eps)
    return design_result.dynamics if neutral else derive(chain)


def initial_state(design, opts, w0=None):
    """x(0) = [q, dq, q_m, dq_m, w] of a continuous run ((5n,) array).

    The plant starts at x_d(0) plus the options' offsets, the reference model
    at x_d(0), the integral signal at ``w0`` ((n,) array, N m; default 0:
    :func:`dracon.design.law.initial_integral` gives the design's).
    """
    n = design.n
    q0 = np.array([j.trajectory.evaluate([0.0])[0][0] for j in design.joints])
    dq0 = np.array([j.trajectory.evaluate([0.0])[1][0] for j in design.joints])
    xq = q0 + opts.vector("q_offset", n)
    xdq = dq0 + opts.vector("dq_offset", n)
    w = np.zeros(n) if w0 is None else np.asarray(w0, float).reshape(n)
    return np.concatenate([xq, xdq, q0, dq0, w])


def _inertia_and_load(dyn, q, dq):
    """M(q) and h = c + g + f of ``dyn`` on the symbols q, dq (SX)."""
    return dyn.M(q), dyn.c(q, dq) + dyn.g(q) + dyn.friction(dq)


class ParametricPlant:
    """The chain's forward dynamics with the payload and mass scales as parameters.

    M, c and g are linear in each body's mass and inertia (its centre of
    mass fixed) and in a point payload, so with theta = [payload, s_1 .. s_n]

        M(q; theta) = M_0(q) + payload (M_p - M_0) + sum_k (s_k - 1) (M_k - M_0)

    where M_0 is the chain's, M_p the chain's with 1 kg at the tip and M_k
    the chain's with body k scaled by 2 (derived once each, n + 2
    derivations); the same for h = c + g + f (friction is not scaled and
    cancels from the differences). One derivation serves every perturbed
    plant of a Monte-Carlo study: ``fd(q, dq, tau, theta)`` equals
    ``derive(perturbed_chain(chain, payload, s)).fd`` up to round-off.

    Parameters
    ----------
    chain : SerialChain
    coulomb_eps : float, optional
        Regularize Coulomb friction (:data:`COULOMB_LAW`); None keeps
        F_c sign(q').

    Attributes
    ----------
    fd : casadi.Function
        ``fd(q, dq, tau, theta) -> ddq``; theta is (n + 1,).
    n : int
    """

    def __init__(self, chain, coulomb_eps=None):
        n = self.n = chain.n
        q, dq, tau = ca.SX.sym("q", n), ca.SX.sym("dq", n), ca.SX.sym("tau", n)
        theta = ca.SX.sym("theta", n + 1)
        full = chain
        if coulomb_eps is not None:
            chain = without_coulomb(chain)  # added back regularized below

        M0, h0 = _inertia_and_load(derive(chain), q, dq)
        Mp, hp = _inertia_and_load(derive(perturbed_chain(chain, payload=1.0)), q, dq)
        M, h = M0 + theta[0] * (Mp - M0), h0 + theta[0] * (hp - h0)
        for k in range(n):
            s = np.ones(n)
            s[k] = 2.0
            Mk, hk = _inertia_and_load(derive(perturbed_chain(chain, mass_scale=s)), q, dq)
            M, h = M + (theta[k + 1] - 1.0) * (Mk - M0), h + (theta[k + 1] - 1.0) * (hk - h0)
        if coulomb_eps is not None:
            h = h + coulomb_torque(full, dq, coulomb_eps)
        M = 0.5 * (M + M.T)
        ddq = spd_solve(M, ca.SX.eye(n)) @ (tau - h)
        self.fd = ca.Function("fd_theta", [q, dq, tau, theta], [ddq], ["q", "dq", "tau", "theta"], ["ddq"])

    @staticmethod
    def theta(payload=0.0, mass_scale=1.0, n=None):
        """(n + 1,) array [payload, s_1 .. s_n]."""
        s = np.broadcast_to(np.asarray(mass_scale, float), (n,) if n is not None else np.shape(mass_scale))
        return np.concatenate([[float(payload)], s])
