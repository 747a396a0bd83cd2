"""The sampled-data run of (3-13): control every h seconds, zero-order hold.

At t_k = k h the controller reads x(t_k), uses the exact reference model
state x_m(t_k) = x_d(t_k) (equal by construction, x_m(0) = x_d(0)) and
r(t_k), computes tau_k = u_k and holds it on [t_k, t_{k+1}); the integral
signal advances by w_{k+1} = w_k + h alpha_i s_i,k. Both come from the
design's sampled-data step Function (:func:`dracon.design.law.arm_step`):
the law is written once, in ``design/law.py``. The plant is integrated by
cvodes between samples.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import casadi as ca
import numpy as np

from dracon.design.law import arm_step
from dracon.design.trajectory import desired

from .options import SimOptions, SimulationError
from .plant import initial_state, simulated_plant
from .run import Law, Run

__all__ = ["run_sampled", "sample_inputs"]


def sample_inputs(design_result, tk):
    """The desired sample x_d(t_k) and reference input r(t_k) the controller reads.

    Parameters
    ----------
    design_result : DesignResult
    tk : (N,) array
        Sample times, s.

    Returns
    -------
    qd, dqd, r : (N, n) arrays
    """
    qd, dqd, ddqd = desired([j.trajectory for j in design_result.design.joints], tk)
    r = np.column_stack([g.reference.reference_input(qd[:, i], dqd[:, i], ddqd[:, i])
                         for i, g in enumerate(design_result.joints)])
    return qd, dqd, r


def _step_function(step, plant, n, h, rtol, atol):
    """One period as an MX Function: [q, dq, w], [q_d, dq_d, r] -> next [q, dq, w]."""
    xp = ca.SX.sym("x", 2 * n)
    tp = ca.SX.sym("tau", n)
    F = ca.integrator("plant", "cvodes",
                      {"x": xp, "p": tp, "ode": ca.vertcat(xp[n:], plant.fd(xp[:n], xp[n:], tp))},
                      0.0, [h], {"abstol": atol, "reltol": rtol, "max_num_steps": 100000})
    X = ca.MX.sym("X", 3 * n)  # [q, dq, w]
    D = ca.MX.sym("D", 3 * n)  # [q_d, dq_d, r] at t_k
    u, _, _, w_next = step(X[:n], X[n:2 * n], D[:n], D[n:2 * n], D[2 * n:], X[2 * n:])
    xnext = F(x0=X[:2 * n], p=u)["xf"]  # tau = u held over the period
    return ca.Function("period", [X, D], [ca.vertcat(xnext, w_next)], ["X", "D"], ["X_next"])


def run_sampled(design_result, period, options=None, *, plant=None, psi=True, integral=True):
    """Sampled-data (3-13): control every ``period`` s, zero-order hold.

    Samples run up to the last t_k <= t_end.

    Parameters
    ----------
    design_result : DesignResult
    period : float
        h, s.
    options : SimOptions, optional
    plant : Dynamics, optional
    psi, integral : bool
        Use psi and w (without w, w is held at w(0) = 0).

    Returns
    -------
    Run
        ``tau`` is the torque held from each t_k.

    Raises
    ------
    SimulationError
        The integrator failed or the loop diverged.
    """
    dr = design_result
    d = dr.design
    opts = replace(options or SimOptions(), period=period).resolved(d)
    h = opts.period
    plant = simulated_plant(dr, opts) if plant is None else plant
    n = d.n
    N = int(math.floor(opts.t_end / h + 1e-9))
    tk = h * np.arange(N + 1)
    qd, dqd, r = sample_inputs(dr, tk)
    step = arm_step(dr, h, psi=psi, integral=integral)
    period_fn = _step_function(step, plant, n, h, opts.rtol, opts.atol)
    X0 = np.concatenate([initial_state(d, opts)[:2 * n], np.zeros(n)])
    Dall = np.hstack([qd, dqd, r]).T  # (3n, N+1)
    t0 = time.perf_counter()
    try:
        Xs = period_fn.mapaccum("steps", N)(X0, Dall[:, :N]).full() if N else np.zeros((3 * n, 0))
    except RuntimeError as exc:
        raise SimulationError(f"sampled-data run (h = {h:g} s) failed: {exc}") from None
    wall = time.perf_counter() - t0
    if not np.all(np.isfinite(Xs)):
        raise SimulationError(f"the sampled-data loop (h = {h:g} s) diverged")
    Xs = np.hstack([X0[:, None], Xs])  # (3n, N+1)
    q, dq, w = Xs[:n].T, Xs[n:2 * n].T, Xs[2 * n:].T
    # The law's outputs at every sample, from the same step Function.
    tau, s, psi_v, _ = (np.asarray(v.full()).reshape(n, N + 1).T
                        for v in step.map(N + 1)(q.T, dq.T, qd.T, dqd.T, r.T, w.T))
    info = {"integrator": "cvodes between samples", "rtol": float(opts.rtol), "atol": float(opts.atol),
            "period": float(h), "samples": N + 1, "wall_time_s": float(wall)}
    law = Law("decentralized", psi, integral)
    name = "adaptive_integral_sampled" if integral else "adaptive_sampled"
    label = f"(3-13) sampled, h = {h:g} s, zero-order hold" if integral else f"(3-5) sampled, h = {h:g} s"
    return Run(name, label, law, tk, q, dq, qd, dqd, qd, dqd, w, tau, s, psi_v, info)
