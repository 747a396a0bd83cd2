"""Closed-loop simulation of a design (METHOD.md s.3, s.4, s.6).

The derived plant M(q) q'' + c + g = tau is closed with

- the robust law (3-5): u_i = K_xi x_i + K_bi r_i + psi_i,
- the same law with the integral signal (3-13), (3-15): + w_i, w_i' = alpha_i s_i,
- a sampled-data version of (3-13): the controller runs every h seconds,
  holds tau (zero-order hold), and updates w_{k+1} = w_k + h alpha_i s_i,k,
- two baselines on the same plant and trajectory: decentralized PD with the
  same K_x and K_b feedforward (no psi, no w), and computed torque with the
  design's (nominal) model and the reference poles (Kp = -a_m1, Kd = -a_m2).

Per joint, with e_i = x_mi - x_i, s_i = b_i^T P_i e_i and the boundary layer
psi_i = rho_i s_i / max(|s_i|, delta_i) (3-6). Joint i's law reads only joint
i's signals. tau = u (the paper's T_i = u_i).

Time and the trajectory. The reference input r_i comes from the desired
trajectory, r_i = (q_di'' - a_mi2 q_di' - a_mi1 q_di) / beta_mi, and the
reference model state x_m is integrated alongside the plant from
x_m(0) = x_d(0), so x_m = x_d up to the integrator's error (reported as a
check). A trapezoid's acceleration jumps at the ramp ends, so the span is cut
at every breakpoint of every joint's trajectory and cvodes is restarted on
each segment, where the trajectory is one polynomial in t (passed to the
right-hand side as coefficients). After its duration a trajectory holds its
final position: t_end past the duration is allowed and simulates settling.

The simulated plant may differ from the design's (payload at the tip,
scaled link masses); the controller always keeps the nominal design, and the
computed-torque baseline keeps the nominal model.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from dracon.design.dynamics import derive
from dracon.errors import DesignError, DraconError

from .rho import boundary_layer
from .closed_loop import (Law, Run, _call_into, _local_grid, _Loop, _segments, desired,
                          perturbed_chain, trajectory_pieces)

__all__ = [
    "SimOptions",
    "Law",
    "Run",
    "SimulationResult",
    "SimulationError",
    "simulate",
    "run_law",
    "run_sampled",
    "perturbed_chain",
    "ultimate_bound",
    "joint_metrics",
    "trajectory_pieces",
]

# Limits that keep a run's memory and time bounded.
MAX_OUTPUT_SAMPLES = 2_000_000
MAX_SAMPLED_STEPS = 1_000_000
MAX_T_END = 1.0e5
# Tolerances of the tighter cross-check run.
TIGHT_RTOL, TIGHT_ATOL = 1e-12, 1e-13


class SimulationError(DraconError):
    """The integrator failed (e.g. the closed loop diverged)."""


# --------------------------------------------------------------------------
# Options


def _finite(v):
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def _per_joint(v):
    """Scalar or sequence -> tuple of values (unchecked)."""
    if isinstance(v, (list, tuple, np.ndarray)):
        return tuple(v.tolist() if isinstance(v, np.ndarray) else v)
    return v


@dataclass(frozen=True)
class SimOptions:
    """What to simulate and how.

    Parameters
    ----------
    t_end : float, optional
        Final time, s (> 0). Default: the longest trajectory duration plus
        ``settle`` (5 s for the paper's case). Past a trajectory's duration
        the trajectory holds its final position.
    settle : float
        Extra time after the trajectory when ``t_end`` is not given, s (>= 0).
    output_step : float
        Output grid spacing of the continuous runs, s (> 0); the grid restarts
        at every trajectory breakpoint, which is also an output time.
    period : float or None
        Sampling period h of the sampled-data run, s (> 0, <= t_end); None
        skips that run.
    q_offset, dq_offset : float or sequence of float
        Added to the plant's initial state x(0) = x_d(0) + offset (rad,
        rad/s; a number applies to every joint); the reference model starts
        at x_d(0).
    payload : float
        Extra point mass at the tip of the simulated plant, kg (>= 0).
    mass_scale : float or sequence of float
        Factor (> 0) on every mass of each joint's body (link and concentrated
        masses) and its inertia, in the simulated plant only.
    rtol, atol : float
        cvodes tolerances.
    baselines : bool
        Also run the PD and computed-torque baselines.
    check : bool
        Re-run the two adaptive controllers at rtol 1e-12, atol 1e-13 and
        report the largest difference.

    Raises
    ------
    DesignError
        With every invalid field, named ``simulate.<field>``.
    """

    t_end: float | None = None
    settle: float = 0.0
    output_step: float = 1e-3
    period: float | None = 1e-3
    q_offset: object = 0.0
    dq_offset: object = 0.0
    payload: float = 0.0
    mass_scale: object = 1.0
    rtol: float = 1e-8
    atol: float = 1e-10
    baselines: bool = True
    check: bool = True

    def __post_init__(self):
        for k in ("q_offset", "dq_offset", "mass_scale"):
            object.__setattr__(self, k, _per_joint(getattr(self, k)))
        problems = self.problems()
        if problems:
            raise DesignError(problems)

    def problems(self, n=None):
        """list of str: every invalid field (``n`` joints, when known)."""
        out = []

        def num(k, v, lo=None, strict=False, hi=None, allow_none=False):
            if v is None and allow_none:
                return
            if not _finite(v):
                out.append(f"simulate.{k}: must be a finite number, got {v!r}")
            elif lo is not None and (v <= lo if strict else v < lo):
                out.append(f"simulate.{k}: must be {'>' if strict else '>='} {lo:g}, got {v:g}")
            elif hi is not None and v > hi:
                out.append(f"simulate.{k}: must be <= {hi:g}, got {v:g}")

        num("t_end", self.t_end, 0.0, True, MAX_T_END, allow_none=True)
        num("settle", self.settle, 0.0, False, MAX_T_END)
        num("output_step", self.output_step, 0.0, True)
        num("period", self.period, 0.0, True, allow_none=True)
        num("payload", self.payload, 0.0, False, 1e6)
        num("rtol", self.rtol, 1e-14, False, 1e-2)
        num("atol", self.atol, 0.0, True, 1.0)
        for k, lo, strict in (("q_offset", None, False), ("dq_offset", None, False),
                              ("mass_scale", 0.0, True)):
            v = getattr(self, k)
            vals = v if isinstance(v, tuple) else (v,)
            if isinstance(v, tuple) and n is not None and len(v) != n:
                out.append(f"simulate.{k}: must be a number or {n} numbers, got {len(v)}")
            for j, x in enumerate(vals):
                name = f"{k}[{j}]" if isinstance(v, tuple) else k
                num(name, x, lo, strict, 1e6)
        for k in ("baselines", "check"):
            if not isinstance(getattr(self, k), bool):
                out.append(f"simulate.{k}: must be true or false, got {getattr(self, k)!r}")
        if out:
            return out
        if self.t_end is not None:
            if self.t_end / self.output_step > MAX_OUTPUT_SAMPLES:
                out.append(f"simulate.output_step: t_end / output_step = "
                           f"{self.t_end / self.output_step:.3g} exceeds {MAX_OUTPUT_SAMPLES}")
            if self.period is not None:
                if self.period > self.t_end:
                    out.append(f"simulate.period: must be <= t_end = {self.t_end:g}, got {self.period:g}")
                elif self.t_end / self.period > MAX_SAMPLED_STEPS:
                    out.append(f"simulate.period: t_end / period = {self.t_end / self.period:.3g} "
                               f"exceeds {MAX_SAMPLED_STEPS}")
        return out

    def resolved(self, design):
        """SimOptions with ``t_end`` filled in and checked against ``design``.

        Raises
        ------
        DesignError
        """
        opts = self
        source = design.source or None
        if self.t_end is None:
            dur = max(j.trajectory.duration for j in design.joints)
            try:
                opts = replace(self, t_end=float(dur + self.settle))
            except DesignError as exc:
                raise DesignError(exc.problems, source) from None
        problems = opts.problems(design.n)
        if problems:
            raise DesignError(problems, source)
        return opts

    def vector(self, name, n):
        """(n,) array of a per-joint option."""
        v = getattr(self, name)
        return np.array(v, float) if isinstance(v, tuple) else np.full(n, float(v))

    def to_dict(self):
        """dict: JSON form."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def _x0(design, opts):
    n = design.n
    q0 = np.array([j.trajectory.evaluate([0.0])[0][0] for j in design.joints])
    dq0 = np.array([j.trajectory.evaluate([0.0])[1][0] for j in design.joints])
    xq = q0 + opts.vector("q_offset", n)
    xdq = dq0 + opts.vector("dq_offset", n)
    return np.concatenate([xq, xdq, q0, dq0, np.zeros(n)])


def _p(law, a, per_joint):
    p = [*law.flags, a]
    for ts, c in per_joint:
        p += [ts, *c]
    return np.array(p)


def run_law(design_result, law, options=None, *, plant=None, method="cvodes",
            rtol=None, atol=None, name=None, label=None, _loop=None):
    """Simulate one continuous closed loop.

    Parameters
    ----------
    design_result : DesignResult
    law : Law
    options : SimOptions, optional
    plant : Dynamics, optional
        The simulated plant (default: built from ``options``' payload and
        mass_scale, i.e. the design's own model when they are neutral).
    method : str
        ``"cvodes"`` or a scipy ``solve_ivp`` method (``"RK45"``,
        ``"DOP853"``, ``"Radau"``, ...) on the same CasADi right-hand side.
    rtol, atol : float, optional
        Default: the options'.

    Returns
    -------
    Run
    """
    d = design_result.design
    opts = (options or SimOptions()).resolved(d)
    rtol = opts.rtol if rtol is None else rtol
    atol = opts.atol if atol is None else atol
    if plant is None:
        plant = _plant(design_result, opts)
    loop = _loop if _loop is not None else _Loop(design_result, plant, law.kind)
    n = d.n
    segs = _segments(d, opts.t_end)
    grids = [_local_grid(b - a, opts.output_step) for a, b, _ in segs]
    N = 1 + sum(len(g) for g in grids)
    # Column k of the (5n, N) state is row k here: the memory layout CasADi's
    # column-major buffers write into directly.
    X = np.empty((N, 5 * n))
    P = np.empty((N, 3 + 7 * n))
    tl = np.zeros(N)  # local time of each sample within its segment
    t = np.zeros(N)
    X[0] = _x0(d, opts)
    P[0] = _p(law, 0.0, segs[0][2])
    fevals = 0  # scipy's right-hand side evaluations (cvodes' buffer calls keep no statistics)
    k = 1
    t0 = time.perf_counter()
    for (a, b, pj), grid in zip(segs, grids):
        p = _p(law, a, pj)
        sl = slice(k, k + len(grid))
        if method == "cvodes":
            F = loop.integrator(grid, rtol, atol)
            try:
                _call_into(F, {"x0": X[k - 1].copy(), "p": p}, {"xf": X[sl]})
            except RuntimeError as exc:
                raise SimulationError(f"cvodes failed on [{a:g}, {b:g}] s: {exc}") from None
        else:
            Y, nfev = _scipy_segment(loop.rhs, X[k - 1], p, grid, method, rtol, atol, a, b)
            X[sl] = Y.T
            fevals += nfev
        if not np.all(np.isfinite(X[sl])):
            raise SimulationError(f"the closed loop diverged on [{a:g}, {b:g}] s")
        P[sl] = p
        tl[sl] = grid
        t[sl] = a + grid
        k += len(grid)
    wall = time.perf_counter() - t0
    # Algebraic outputs (tau, s, psi, q_d, dq_d) at every sample, in one call.
    outs = loop.outputs(tl, X, P)
    q, dq, qm, dqm, w = (X[:, j * n:(j + 1) * n] for j in range(5))
    info = {"integrator": method, "rtol": rtol, "atol": atol,
            "rhs_evaluations": None if method == "cvodes" else fevals,
            "wall_time_s": wall, "segments": [[a, b] for a, b, _ in segs]}
    return Run(name or law.kind, label or law.kind, law, t, q, dq, qm, dqm, outs["qd"], outs["dqd"],
               w, outs["tau"], outs["s"], outs["psi"], info)


def _scipy_segment(rhs, x, p, grid, method, rtol, atol, a, b):
    from scipy.integrate import solve_ivp

    pd = ca.DM(p)

    def f(tl, xx):
        return rhs(tl, xx, pd).full().ravel()

    sol = solve_ivp(f, (0.0, grid[-1]), x, method=method, t_eval=grid, rtol=rtol, atol=atol)
    if not sol.success:
        raise SimulationError(f"scipy {method} failed on [{a:g}, {b:g}] s: {sol.message}")
    return sol.y, sol.nfev


def _plant(design_result, opts):
    n = design_result.design.n
    if opts.payload == 0.0 and np.all(opts.vector("mass_scale", n) == 1.0):
        return design_result.dynamics
    return derive(perturbed_chain(design_result.dynamics.chain, opts.payload,
                                  opts.vector("mass_scale", n)))


def run_sampled(design_result, period, options=None, *, plant=None, psi=True, integral=True):
    """Sampled-data (3-13): control every ``period`` s, zero-order hold.

    At t_k = k h the controller reads x(t_k), uses the exact reference model
    state x_m(t_k) = x_d(t_k) (equal by construction, x_m(0) = x_d(0)) and
    r(t_k), computes tau_k = u_k and holds it on [t_k, t_{k+1}); the integral
    signal is updated as w_{k+1} = w_k + h alpha_i s_i,k. The plant is
    integrated by cvodes between samples. Samples run up to the last t_k
    <= t_end.

    Parameters
    ----------
    design_result : DesignResult
    period : float
        h, s.
    options : SimOptions, optional
    plant : Dynamics, optional
    psi, integral : bool
        Use psi and w.

    Returns
    -------
    Run
    """
    dr = design_result
    d = dr.design
    opts = replace(options or SimOptions(), period=period).resolved(d)
    h = opts.period
    if plant is None:
        plant = _plant(dr, opts)
    n = d.n
    N = int(math.floor(opts.t_end / h + 1e-9))
    tk = h * np.arange(N + 1)
    qd, dqd, ddqd = desired(d, tk)
    r = np.column_stack([g.reference.reference_input(qd[:, i], dqd[:, i], ddqd[:, i])
                         for i, g in enumerate(dr.joints)])
    # Plant between samples, tau held.
    xp = ca.SX.sym("x", 2 * n)
    tp = ca.SX.sym("tau", n)
    F = ca.integrator("plant", "cvodes",
                      {"x": xp, "p": tp, "ode": ca.vertcat(xp[n:], plant.fd(xp[:n], xp[n:], tp))},
                      0.0, [h], {"abstol": opts.atol, "reltol": opts.rtol, "max_num_steps": 100000})
    # The controller at one sample.
    X = ca.MX.sym("X", 3 * n)  # [q, dq, w]
    D = ca.MX.sym("D", 3 * n)  # [q_d, dq_d, r] at t_k
    q, dq, w = X[:n], X[n:2 * n], X[2 * n:]
    taus, ss, psis, wn = [], [], [], []
    for i, (g, jd) in enumerate(zip(dr.joints, d.joints)):
        e_q, e_dq = D[i] - q[i], D[n + i] - dq[i]
        s = g.beta * (g.P[1, 0] * e_q + g.P[1, 1] * e_dq)
        ps = jd.rho * s / ca.fmax(ca.fabs(s), jd.delta)
        u = g.K_x[0] * q[i] + g.K_x[1] * dq[i] + g.K_b * D[2 * n + i]
        u = u + (ps if psi else 0) + (w[i] if integral else 0)
        taus.append(u)
        ss.append(s)
        psis.append(ps)
        wn.append(w[i] + (h * jd.alpha * s if integral else 0))  # w_{k+1} = w_k + h alpha s_k
    tau = ca.vertcat(*taus)
    ctrl = ca.Function("ctrl", [X, D], [tau, ca.vertcat(*ss), ca.vertcat(*psis)],
                       ["X", "D"], ["tau", "s", "psi"])
    xnext = F(x0=X[:2 * n], p=tau)["xf"]
    step = ca.Function("step", [X, D], [ca.vertcat(xnext, *wn)], ["X", "D"], ["X_next"])
    x0 = _x0(d, opts)
    X0 = np.concatenate([x0[:2 * n], np.zeros(n)])
    Dall = np.hstack([qd, dqd, r]).T  # (3n, N+1)
    t0 = time.perf_counter()
    try:
        Xs = step.mapaccum("steps", N)(X0, Dall[:, :N]).full() if N else np.zeros((3 * n, 0))
    except RuntimeError as exc:
        raise SimulationError(f"sampled-data run (h = {h:g} s) failed: {exc}") from None
    wall = time.perf_counter() - t0
    if not np.all(np.isfinite(Xs)):
        raise SimulationError(f"the sampled-data loop (h = {h:g} s) diverged")
    Xs = np.hstack([X0[:, None], Xs])  # (3n, N+1)
    o = ctrl.map(N + 1)(Xs, Dall)
    tau_, s_, psi_ = (np.asarray(v.full()).reshape(n, N + 1).T for v in o)
    info = {"integrator": "cvodes between samples", "rtol": opts.rtol, "atol": opts.atol,
            "period": h, "samples": N + 1, "wall_time_s": wall}
    law = Law("decentralized", psi, integral)
    return Run("adaptive_integral_sampled" if integral else "adaptive_sampled",
               f"(3-13) sampled, h = {h:g} s, zero-order hold" if integral else f"(3-5) sampled, h = {h:g} s",
               law, tk, Xs[:n].T, Xs[n:2 * n].T, qd, dqd, qd, dqd, Xs[2 * n:].T, tau_, s_, psi_, info)


# --------------------------------------------------------------------------
# Metrics


def ultimate_bound(joint_gains, rho, delta):
    """Ultimate bound on ||e_i|| of (3-5) without w (METHOD.md s.6).

    Inside the boundary layer s_i (psi_i + eta_i) >= -rho_i delta_i / 4, so
    V_i' <= -e_i^T Q_i e_i + rho_i delta_i / 2 and eventually
    ||e_i||^2 <= rho_i delta_i lambda_max(P_i) / (2 lambda_min(Q_i) lambda_min(P_i)).
    It presumes |eta_i| <= rho_i along the motion (which this does not check).

    Parameters
    ----------
    joint_gains : JointGains
    rho, delta : float

    Returns
    -------
    float
        The bound on ||e_i||_2 (not squared).
    """
    return boundary_layer(joint_gains, rho, delta).ultimate_bound


def _trapz(y, t):
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t))) if len(t) > 1 else 0.0


def _sign_changes(x, tol):
    """Number of sign changes of x, ignoring |x| <= tol."""
    sg = np.sign(np.where(np.abs(x) > tol, x, 0.0))
    sg = sg[sg != 0]
    return int(np.count_nonzero(sg[1:] != sg[:-1]))


CHATTER_PER_S = 20.0  # full-magnitude reversals of psi per second flagged as chattering


def _full_reversals(psi, rho):
    """Sign changes of psi between samples where |psi| is at (99 % of) rho."""
    sat = np.sign(psi) * (np.abs(psi) >= 0.99 * rho)
    nz = sat[sat != 0]
    return int(np.count_nonzero(np.diff(nz) != 0))


def joint_metrics(run, design_result):
    """list of dict: per-joint metrics of ``run``."""
    t = run.t
    span = float(t[-1] - t[0])
    out = []
    for i, (g, jd) in enumerate(zip(design_result.joints, design_result.design.joints)):
        em_q, em_dq = run.qm[:, i] - run.q[:, i], run.dqm[:, i] - run.dq[:, i]
        ed_q, ed_dq = run.qd[:, i] - run.q[:, i], run.dqd[:, i] - run.dq[:, i]

        def stats(e):
            return {"max_abs": float(np.max(np.abs(e))),
                    "rms": math.sqrt(_trapz(e**2, t) / span) if span > 0 else float(abs(e[0])),
                    "final": float(e[-1])}

        inside = (np.abs(run.s[:, i]) <= jd.delta).astype(float)
        bound = ultimate_bound(g, jd.rho, jd.delta)
        norm_e = np.hypot(em_q, em_dq)
        above = np.nonzero(norm_e > bound)[0]
        if len(above) == 0:
            holds_from = float(t[0])
        elif above[-1] == len(t) - 1:
            holds_from = None
        else:
            holds_from = float(t[above[-1] + 1])
        # The design (rho, the matching condition) is only made for the operating box.
        pos_out = np.maximum(jd.position[0] - run.q[:, i], run.q[:, i] - jd.position[1]).clip(0)
        vel_out = np.maximum(jd.velocity[0] - run.dq[:, i], run.dq[:, i] - jd.velocity[1]).clip(0)
        outside = ((pos_out > 0) | (vel_out > 0)).astype(float)
        out.append({
            "joint": jd.name,
            "operating_box": {
                "position": jd.position.tolist(),
                "velocity": jd.velocity.tolist(),
                "max_position_excursion": float(pos_out.max()),
                "max_velocity_excursion": float(vel_out.max()),
                "fraction_outside": _trapz(outside, t) / span if span > 0 else float(outside[0]),
            },
            "position_error_vs_model": stats(em_q),
            "velocity_error_vs_model": stats(em_dq),
            "position_error_vs_desired": stats(ed_q),
            "velocity_error_vs_desired": stats(ed_dq),
            "peak_abs_torque": float(np.max(np.abs(run.tau[:, i]))),
            "max_abs_s": float(np.max(np.abs(run.s[:, i]))),
            "delta": jd.delta,
            "fraction_in_boundary_layer": _trapz(inside, t) / span if span > 0 else float(inside[0]),
            "final_w": float(run.w[-1, i]),
            # Chattering: reversals of psi at full magnitude, i.e. s crossing
            # the whole layer back and forth (RELIABILITY.md item 20). With a
            # layer wider than the sampling of s this stays 0.
            "psi_full_reversals_per_s": _full_reversals(run.psi[:, i], jd.rho) / span if span > 0 else 0.0,
            "chattering": bool(span > 0 and _full_reversals(run.psi[:, i], jd.rho) / span > CHATTER_PER_S),
            "velocity_sign_changes": _sign_changes(run.dq[:, i], 1e-6),
            "velocity_error_sign_changes": _sign_changes(em_dq, 1e-6),
            "ultimate_bound": {
                "bound_norm_e": bound,
                "max_norm_e": float(np.max(norm_e)),
                "holds_from": holds_from,
                "holds": holds_from is not None,
                "note": "METHOD.md s.6 bound for (3-5); presumes |eta_i| <= rho_i, not checked here",
            },
        })
    return out


# --------------------------------------------------------------------------
# The whole simulation step


@dataclass(frozen=True)
class SimulationResult:
    """Every run of :func:`simulate` and what was measured on it.

    Attributes
    ----------
    design_name : str
    design_result : DesignResult
    options : SimOptions
        Resolved (``t_end`` filled in).
    runs : dict of str to Run
        ``adaptive`` (3-5), ``adaptive_integral`` (3-13), and when asked
        ``adaptive_integral_sampled``, ``pd``, ``computed_torque``.
    metrics : dict of str to list of dict
        Per run, per joint (see :func:`joint_metrics`).
    checks : dict
        Tolerance cross-check and reference-model check.
    plant : dict
        How the simulated plant differs from the design's.
    """

    design_name: str
    design_result: object
    options: SimOptions
    runs: dict
    metrics: dict
    checks: dict
    plant: dict

    def to_dict(self):
        """dict: JSON form (non-finite numbers become null)."""
        d = self.design_result.design
        return _jsonable({
            "case": self.design_name,
            "source": d.source,
            "options": self.options.to_dict(),
            "plant": self.plant,
            "runs": {
                name: {"label": r.label, "law": {"kind": r.law.kind, "psi": r.law.psi,
                                                  "integral": r.law.integral},
                       "integrator": r.info, "joints": self.metrics[name]}
                for name, r in self.runs.items()
            },
            "checks": self.checks,
        })

    def summary(self):
        """str: readable summary."""
        lines = [f"simulation of {self.design_name}: 0 .. {self.options.t_end:g} s"
                 f"{'' if self.plant['nominal'] else ' on a perturbed plant: ' + self.plant['description']}"]
        lines.append(f"{'run':<27} {'joint':<10} {'max|e_q|':>10} {'rms e_q':>10} {'max|e_dq|':>10}"
                     f" {'final e_q':>10} {'peak|tau|':>10} {'in layer':>8}")
        for name, rows in self.metrics.items():
            for m in rows:
                lines.append(
                    f"{name:<27} {m['joint']:<10} {m['position_error_vs_desired']['max_abs']:>10.4g} "
                    f"{m['position_error_vs_desired']['rms']:>10.4g} "
                    f"{m['velocity_error_vs_desired']['max_abs']:>10.4g} "
                    f"{m['position_error_vs_desired']['final']:>10.4g} {m['peak_abs_torque']:>10.4g} "
                    f"{m['fraction_in_boundary_layer']:>8.1%}")
        lines.append("(errors are desired trajectory minus plant, rad and rad/s; torque N m)")
        tol = self.checks.get("tolerance")
        if tol:
            lines.append(f"integrator check: max |difference| to a run at rtol {tol['tight_rtol']:g} = "
                         f"{tol['max_abs_diff']:.3g}")
        lines.append(f"reference model vs desired trajectory: max |x_m - x_d| = "
                     f"{self.checks['reference_model_max_abs_diff']:.3g}")
        for m in self.metrics.get("adaptive", []):
            ub, box = m["ultimate_bound"], m["operating_box"]
            held = "holds" if ub["holds"] else "does not hold at t_end"
            lines.append(f"ultimate bound (3-5), joint {m['joint']}: ||e|| <= {ub['bound_norm_e']:.4g} "
                         f"(METHOD.md s.6), max ||e|| = {ub['max_norm_e']:.4g}: {held}")
            if box["fraction_outside"] > 0:
                lines.append(f"  joint {m['joint']} leaves the operating box the design is made for: "
                             f"by up to {box['max_position_excursion']:.3g} rad, "
                             f"{box['max_velocity_excursion']:.3g} rad/s, "
                             f"{box['fraction_outside']:.0%} of the time")
        for cl in self.checks.get("claims", []):
            verdict = "holds" if cl["holds"] else "DOES NOT HOLD"
            lines.append(f"claim {cl['claim']}: {verdict}: {cl['message']}")
        for name, per_joint in self.metrics.items():
            for m in per_joint:
                if m.get("chattering"):
                    lines.append(f"CHATTERING: run {name}, joint {m['joint']}: psi reverses at full "
                                 f"magnitude {m['psi_full_reversals_per_s']:.3g} times per second")
        return "\n".join(lines)


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, (np.floating, float)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    return o


def simulate(design_result, options=None):
    """Simulate a design's closed loops and measure them.

    Parameters
    ----------
    design_result : DesignResult
        From :func:`dracon.design.synthesis.compute_design`.
    options : SimOptions, optional

    Returns
    -------
    SimulationResult

    Raises
    ------
    DesignError
        Invalid options (every problem, ``simulate.<field>: ...``).
    SimulationError
        The integrator failed.
    """
    dr = design_result
    d = dr.design
    opts = (options or SimOptions()).resolved(d)
    plant = _plant(dr, opts)
    nominal = plant is dr.dynamics
    dec = _Loop(dr, plant, "decentralized")
    runs = {
        "adaptive": run_law(dr, Law("decentralized", True, False), opts, plant=plant, _loop=dec,
                            name="adaptive", label="(3-5): K_x x + K_b r + psi"),
        "adaptive_integral": run_law(dr, Law("decentralized", True, True), opts, plant=plant, _loop=dec,
                                     name="adaptive_integral",
                                     label="(3-13), (3-15): K_x x + K_b r + psi + w"),
    }
    if opts.period is not None:
        runs["adaptive_integral_sampled"] = run_sampled(dr, opts.period, opts, plant=plant)
    if opts.baselines:
        runs["pd"] = run_law(dr, Law("pd"), opts, plant=plant, name="pd",
                             label="PD baseline: same K_x, K_b r feedforward, no psi, no w")
        runs["computed_torque"] = run_law(
            dr, Law("computed_torque"), opts, plant=plant, name="computed_torque",
            label="computed torque, nominal model, Kp = -a_m1, Kd = -a_m2")
    # x_m is integrated from x_d(0): it must equal x_d up to the integrator's error.
    checks = {}
    checks["reference_model_max_abs_diff"] = float(max(
        max(np.max(np.abs(r.qm - r.qd)), np.max(np.abs(r.dqm - r.dqd))) for r in runs.values()))
    if opts.check:
        diffs = {}
        for name in ("adaptive", "adaptive_integral"):
            r = runs[name]
            tight = run_law(dr, r.law, opts, plant=plant, _loop=dec, rtol=TIGHT_RTOL, atol=TIGHT_ATOL)
            diffs[name] = {"q": float(np.max(np.abs(tight.q - r.q))),
                           "dq": float(np.max(np.abs(tight.dq - r.dq))),
                           "w": float(np.max(np.abs(tight.w - r.w))),
                           "tau": float(np.max(np.abs(tight.tau - r.tau)))}
        checks["tolerance"] = {
            "rtol": opts.rtol, "atol": opts.atol, "tight_rtol": TIGHT_RTOL, "tight_atol": TIGHT_ATOL,
            "max_abs_diff": max(max(v["q"], v["dq"]) for v in diffs.values()),
            "per_run": diffs,
        }
    metrics = {name: joint_metrics(r, dr) for name, r in runs.items()}
    plant_info = {
        "nominal": nominal,
        "payload_kg": opts.payload,
        "mass_scale": opts.vector("mass_scale", d.n).tolist(),
        "description": ("the design's model" if nominal else
                        f"link masses x {opts.vector('mass_scale', d.n).tolist()}, "
                        f"{opts.payload:g} kg payload at the tip"),
        "controller": "nominal design (gains, and the model of the computed-torque baseline)",
    }
    checks["claims"] = _claims(d, metrics)
    return SimulationResult(d.name, dr, opts, runs, metrics, checks, plant_info)


CONVERGED_FRACTION = 0.01  # |final position error| <= 1 % of the joint's move


def _claims(design, metrics):
    """Check the source's statements about the responses (Figures 2 to 7).

    ``positions_converge``: every joint's final position error (desired
    minus plant) under (3-5) is at most 1 % of its move. ``integral_faster``:
    with (3-13) every joint's RMS position error is below that of (3-5).
    """
    c = design.claims
    out = []
    src = f" ({c.source})" if c.source else ""
    if c.positions_converge is not None and "adaptive" in metrics:
        rows = []
        ok = True
        for m, jd in zip(metrics["adaptive"], design.joints):
            move = abs(jd.trajectory.qf - jd.trajectory.q0) or 1.0
            final = abs(m["position_error_vs_desired"]["final"])
            ok &= final <= CONVERGED_FRACTION * move
            rows.append(f"{m['joint']} {final:.3g} rad ({final / move:.1%} of the move)")
        out.append({"claim": "positions_converge", "stated": c.positions_converge, "measured": bool(ok),
                    "holds": bool(ok) == c.positions_converge,
                    "message": f"stated {c.positions_converge}{src}; final position error under (3-5): "
                               f"{', '.join(rows)}; criterion <= {CONVERGED_FRACTION:.0%} of the move"})
    if c.integral_faster is not None and {"adaptive", "adaptive_integral"} <= set(metrics):
        rows = []
        ok = True
        for a, b in zip(metrics["adaptive"], metrics["adaptive_integral"]):
            ra, rb = a["position_error_vs_desired"]["rms"], b["position_error_vs_desired"]["rms"]
            ok &= rb < ra
            rows.append(f"{a['joint']} {ra:.4g} -> {rb:.4g} rad ({(ra - rb) / ra:+.2%})")
        out.append({"claim": "integral_faster", "stated": c.integral_faster, "measured": bool(ok),
                    "holds": bool(ok) == c.integral_faster,
                    "message": f"stated {c.integral_faster}{src}; RMS position error (3-5) -> (3-13): "
                               f"{', '.join(rows)}"})
    return out
