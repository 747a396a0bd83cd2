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

__all__ = ["perturbed_chain", "simulated_plant", "initial_state", "ParametricPlant"]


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
    Dynamics
        ``design_result.dynamics`` itself when the options are neutral.
    """
    n = design_result.design.n
    if opts.payload == 0.0 and np.all(opts.vector("mass_scale", n) == 1.0):
        return design_result.dynamics
    return derive(perturbed_chain(design_result.dynamics.chain, opts.payload,
                                  opts.vector("mass_scale", n)))


def initial_state(design, opts):
    """x(0) = [q, dq, q_m, dq_m, w] of a continuous run ((5n,) array).

    The plant starts at x_d(0) plus the options' offsets, the reference model
    at x_d(0), the integral signal at 0.
    """
    n = design.n
    q0 = np.array([j.trajectory.evaluate([0.0])[0][0] for j in design.joints])
    dq0 = np.array([j.trajectory.evaluate([0.0])[1][0] for j in design.joints])
    xq = q0 + opts.vector("q_offset", n)
    xdq = dq0 + opts.vector("dq_offset", n)
    return np.concatenate([xq, xdq, q0, dq0, np.zeros(n)])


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

    Attributes
    ----------
    fd : casadi.Function
        ``fd(q, dq, tau, theta) -> ddq``; theta is (n + 1,).
    n : int
    """

    def __init__(self, chain):
        n = self.n = chain.n
        q, dq, tau = ca.SX.sym("q", n), ca.SX.sym("dq", n), ca.SX.sym("tau", n)
        theta = ca.SX.sym("theta", n + 1)

        M0, h0 = _inertia_and_load(derive(chain), q, dq)
        Mp, hp = _inertia_and_load(derive(perturbed_chain(chain, payload=1.0)), q, dq)
        M, h = M0 + theta[0] * (Mp - M0), h0 + theta[0] * (hp - h0)
        for k in range(n):
            s = np.ones(n)
            s[k] = 2.0
            Mk, hk = _inertia_and_load(derive(perturbed_chain(chain, mass_scale=s)), q, dq)
            M, h = M + (theta[k + 1] - 1.0) * (Mk - M0), h + (theta[k + 1] - 1.0) * (hk - h0)
        M = 0.5 * (M + M.T)
        ddq = spd_solve(M, ca.SX.eye(n)) @ (tau - h)
        self.fd = ca.Function("fd_theta", [q, dq, tau, theta], [ddq], ["q", "dq", "tau", "theta"], ["ddq"])

    @staticmethod
    def theta(payload=0.0, mass_scale=1.0, n=None):
        """(n + 1,) array [payload, s_1 .. s_n]."""
        s = np.broadcast_to(np.asarray(mass_scale, float), (n,) if n is not None else np.shape(mass_scale))
        return np.concatenate([[float(payload)], s])
