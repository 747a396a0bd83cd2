"""The per-joint control law (3-5), (3-6), (3-13), (3-15) as CasADi Functions.

This module is the only place the law is written. The continuous
simulation, the sampled-data simulation and the C generator all evaluate
the Functions built here (docs/method.md s.4):

    e_i   = x_mi - x_i                          (model minus plant)
    s_i   = b_i^T P_i e_i = beta_i (P_i[1,0] e_q + P_i[1,1] e_dq)
    psi_i = rho_i s_i / max(|s_i|, delta_i)     (3-6), boundary layer
    u_i   = K_xi x_i + K_bi r_i + psi_i + w_i   (3-5) / (3-13)
    w_i'  = alpha_i s_i                          (3-15)

Joint i's Function takes joint i's signals only (``q``, ``dq``, ``qm``,
``dqm``, ``r``, ``w``, all scalars), which is what "decentralized" means and
what the generated code can prove. (3-5) without the integral signal is the
same law with ``w = 0`` held (``w(0) = 0`` and ``w' = 0``).

The integral signal starts at w_i(0) = 0 (docs/method.md s.4) unless the
design gives a joint's ``w0`` (a number, or ``"holding"``: the nominal
model's holding torque g_i(q_d(0)), computed once offline); that is a
documented deviation from s.4 (the paper states only w_i').
:func:`initial_integral` resolves it for every consumer (both simulations,
the generated C's initial state).

The sampled-data step (:func:`joint_step`) holds u over a period h and
advances the integral signal by the explicit Euler step of (3-15),
``w_next = w + h alpha_i s_i``, computed from the law's own ``w_dot``.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from dracon.errors import DesignError

__all__ = ["JOINT_INPUTS", "JOINT_OUTPUTS", "STEP_OUTPUTS", "joint_law", "joint_step", "arm_law",
           "arm_step", "joint_laws", "initial_integral", "W0_HOLDING"]

W0_HOLDING = "holding"
"""str: the ``w0`` value meaning the nominal model's holding torque at the trajectory's start."""

JOINT_INPUTS = ("q", "dq", "qm", "dqm", "r", "w")
JOINT_OUTPUTS = ("u", "s", "psi", "w_dot")
STEP_OUTPUTS = ("u", "s", "psi", "w_next")


def _positive(name, v, strict=True):
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and (v > 0 if strict else v >= 0)
    return None if ok else f"{name}: must be a finite number {'>' if strict else '>='} 0, got {v!r}"


def joint_law(gains, rho, delta, alpha, *, psi=True, name="law"):
    """Joint i's law as one SX Function.

    Parameters
    ----------
    gains : JointGains
        beta_i, K_xi, K_bi, P_i of the joint (:func:`dracon.design.gains.joint_gains`).
    rho, delta, alpha : float
        Robust gain rho_i >= 0, boundary layer delta_i > 0, integral gain alpha_i >= 0.
    psi : bool
        Include the robust term psi_i (False gives the law with psi = 0, the
        PD-plus-feedforward part only; the output ``psi`` is still s_i's
        boundary-layer value times rho_i, for inspection).
    name : str
        Name of the Function (a C identifier when it is generated).

    Returns
    -------
    casadi.Function
        Inputs ``q, dq, qm, dqm, r, w`` (scalars: joint position and
        velocity, reference-model position and velocity, reference input,
        integral signal); outputs ``u, s, psi, w_dot`` (scalars).

    Raises
    ------
    DesignError
        For a non-finite or out-of-range rho, delta or alpha.
    """
    problems = [p for p in (_positive("rho", rho, strict=False), _positive("delta", delta),
                            _positive("alpha", alpha, strict=False)) if p]
    if problems:
        raise DesignError(problems)
    q, dq, qm, dqm, r, w = (ca.SX.sym(k) for k in JOINT_INPUTS)
    e_q, e_dq = qm - q, dqm - dq
    s = gains.beta * (float(gains.P[1, 0]) * e_q + float(gains.P[1, 1]) * e_dq)  # s_i = b_i^T P_i e_i
    psi_v = float(rho) * s / ca.fmax(ca.fabs(s), float(delta))  # (3-6) with the boundary layer
    u = float(gains.K_x[0]) * q + float(gains.K_x[1]) * dq + float(gains.K_b) * r + w  # (3-5) / (3-13)
    if psi:
        u = u + psi_v
    w_dot = float(alpha) * s  # (3-15)
    return ca.Function(name, [q, dq, qm, dqm, r, w], [u, s, psi_v, w_dot], list(JOINT_INPUTS),
                       list(JOINT_OUTPUTS))


def joint_step(law, period, *, integral=True, name="step"):
    """The sampled-data step of one joint: hold u over ``period``, advance w.

    Parameters
    ----------
    law : casadi.Function
        From :func:`joint_law`.
    period : float
        Sample period h > 0, s.
    integral : bool
        Advance w (False keeps w at its input value, (3-5) with w = 0).
    name : str

    Returns
    -------
    casadi.Function
        Inputs as the law's (``qm, dqm`` are the desired sample x_d(t_k),
        equal to the reference model's state); outputs ``u, s, psi,
        w_next`` with ``w_next = w + h w_dot``.
    """
    bad = _positive("period", period)
    if bad:
        raise DesignError([bad])
    args = [ca.SX.sym(k) for k in JOINT_INPUTS]
    out = law(*args)
    w_next = args[5] + float(period) * out[3] if integral else args[5]
    return ca.Function(name, args, [out[0], out[1], out[2], w_next], list(JOINT_INPUTS), list(STEP_OUTPUTS))


def joint_laws(design_result, *, psi=True):
    """tuple of casadi.Function: :func:`joint_law` for every joint of a design result."""
    d = design_result.design
    return tuple(joint_law(g, jd.rho, jd.delta, jd.alpha, psi=psi, name=f"law_{i}")
                 for i, (g, jd) in enumerate(zip(design_result.joints, d.joints)))


def _arm(laws, name, out_names):
    n = len(laws)
    sym = {k: ca.SX.sym(k, n) for k in JOINT_INPUTS}
    outs = [[] for _ in out_names]
    for i, f in enumerate(laws):
        res = f(*(sym[k][i] for k in JOINT_INPUTS))  # joint i's signals only
        for k in range(len(out_names)):
            outs[k].append(res[k])
    return ca.Function(name, [sym[k] for k in JOINT_INPUTS], [ca.vertcat(*o) for o in outs],
                       list(JOINT_INPUTS), list(out_names))


def arm_law(design_result, *, psi=True):
    """Every joint's law side by side (no coupling): one Function of (n,) vectors.

    Parameters
    ----------
    design_result : DesignResult
    psi : bool
        As in :func:`joint_law`.

    Returns
    -------
    casadi.Function
        Inputs ``q, dq, qm, dqm, r, w`` ((n,) each); outputs ``u, s, psi,
        w_dot`` ((n,) each), output i computed by joint i's Function.
    """
    return _arm(joint_laws(design_result, psi=psi), "arm_law", JOINT_OUTPUTS)


def arm_step(design_result, period, *, psi=True, integral=True):
    """Every joint's sampled-data step side by side: :func:`joint_step` of (n,) vectors."""
    steps = tuple(joint_step(f, period, integral=integral, name=f"step_{i}")
                  for i, f in enumerate(joint_laws(design_result, psi=psi)))
    return _arm(steps, "arm_step", STEP_OUTPUTS)


def initial_integral(design_result):
    """w(0) of every joint: the design's ``w0``, ``"holding"`` resolved ((n,) array, N m).

    ``"holding"`` is g_i(q_d(0)) of the design's own (nominal) derived model
    at the desired start: with the plant at rest there (x = x_m, r = q_d(0))
    the law's other terms vanish, so u_i(0) = w_i(0) holds the nominal arm.
    It is a constant of the design, computed once offline; each joint's law
    still reads only its own signals at run time.

    Parameters
    ----------
    design_result : DesignResult

    Returns
    -------
    (n,) array
        0 for every joint that gives no ``w0`` (docs/method.md s.4).
    """
    d = design_result.design
    w0 = np.zeros(d.n)
    holding = [i for i, jd in enumerate(d.joints) if isinstance(jd.w0, str)]
    if holding:
        q0 = np.array([float(jd.trajectory.evaluate([0.0])[0][0]) for jd in d.joints])
        g = np.asarray(design_result.dynamics.g(q0), float).ravel()
        w0[holding] = g[holding]
    for i, jd in enumerate(d.joints):
        if not isinstance(jd.w0, str):
            w0[i] = float(jd.w0)
    return w0
