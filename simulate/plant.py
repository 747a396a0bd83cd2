"""The simulated plant and the initial state of every run.

The simulated plant may differ from the design's (payload at the tip,
scaled link masses); the controller always keeps the nominal design, and
the computed-torque baseline keeps the nominal model.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from dracon.design.dynamics import derive
from dracon.design.robot import Body

__all__ = ["perturbed_chain", "simulated_plant", "initial_state"]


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
