"""The sampled-data run of (3-13): control every h seconds, zero-order hold, through the drive.

At t_k = k h the controller reads x(t_k) through the drive model
(:class:`~dracon.design.drive_model.DriveModel`: encoder quantization, a
velocity estimate; the ideal drive reads the true state), uses the exact reference model
state x_m(t_k) = x_d(t_k) (equal by construction, x_m(0) = x_d(0)) and
r(t_k), computes tau_k = u_k and holds it on [t_k, t_{k+1}); the integral
signal advances by w_{k+1} = w_k + h alpha_i s_i,k. Both come from the
design's sampled-data step Function (:func:`dracon.design.law.arm_step`):
the law is written once, in ``design/law.py``. The torque reaches the
plant delayed by the drive's whole samples, rate-limited and saturated. The
plant is integrated by cvodes between samples (:func:`run_sampled`), or by
a fixed-step RK4 on a plant whose payload and mass scales are parameters
(:class:`FixedStepSampled`, the Monte-Carlo studies' evaluator).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import casadi as ca
import numpy as np

from dracon.design.law import arm_step, initial_integral
from dracon.design.trajectory import desired

from .closed_loop import call_into
from .options import SimOptions, SimulationError, solver_quiet, solver_reason
from .plant import ParametricPlant, initial_state, simulated_plant
from .run import Law, Run

__all__ = ["run_sampled", "sample_inputs", "drive_readings", "FixedStepSampled", "RK4_MAX_SUBSTEP",
           "INLINE_LIMIT"]

# Substep of the fixed-step plant integration (s): the open-loop arm under a
# held torque is slow (its eigenvalues are those of gravity and coupling,
# a few rad/s), so RK4 at 0.5 ms is accurate to ~1e-12 per period
# (tests/test_robustness.py compares with cvodes).
RK4_MAX_SUBSTEP = 5e-4
INLINE_LIMIT = 3000  # instructions of the plant's fd up to which the run is one flat SX graph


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


class _Drive:
    """The drive of one sampled-data run as CasADi expressions (see :mod:`dracon.design.drive_model`).

    Its state is Z = [q_meas,k-1, v_k-1, c_k-d .. c_k-1, tau_k-1] ((n (3 + d),)):
    the last encoder reading, the last velocity estimate, the commands in
    flight and the last applied torque.
    """

    def __init__(self, drive, chain, n, h):
        self.model, self.n, self.h, self.d = drive, n, float(h), int(drive.delay)
        self.quantum = drive.quantum(n)
        self.limit = None if chain is None else drive.limits(chain)
        self.rate = drive.rate_limits(n)
        tc = drive.velocity_time_constant
        self.a = math.exp(-self.h / tc) if drive.velocity == "filter" else None  # held-input ZOH of 1/(T s + 1)
        self.size = n * (3 + self.d)

    def encoder(self, q):
        """q as read: rounded to the nearest count (|error| <= half a count)."""
        if self.quantum is None:
            return q
        dq = ca.DM(self.quantum) if not isinstance(q, np.ndarray) else self.quantum
        fl = ca.floor if not isinstance(q, np.ndarray) else np.floor
        return dq * fl(q / dq + 0.5)

    def measure(self, Z, q, dq):
        """(q_meas, v) the controller reads, from the true (q, dq) and the drive state."""
        n, qm = self.n, self.encoder(q)
        kind = self.model.velocity
        if kind == "exact":
            return qm, dq
        fd = (qm - Z[:n]) / self.h
        return qm, (fd if kind == "difference" else self.a * Z[n:2 * n] + (1.0 - self.a) * fd)

    def apply(self, Z, u):
        """(tau, saturated, queue): u delayed, rate-limited, saturated; the commands in flight next."""
        n, d = self.n, self.d
        inflight = Z[2 * n:2 * n + d * n]
        prev = Z[(2 + d) * n:]
        cmd = inflight[:n] if d else u
        if self.rate is not None:
            step = ca.DM(self.rate * self.h)
            cmd = prev + ca.fmin(ca.fmax(cmd - prev, -step), step)
        if self.limit is None:
            tau, sat = cmd, ca.DM.zeros(n)
        else:
            L = ca.DM(self.limit)
            tau, sat = ca.fmin(ca.fmax(cmd, -L), L), ca.fabs(cmd) > L
        # inflight[n:] of a 1-by-1 SX is not empty in CasADi: drop the oldest explicitly.
        queue = ca.vertcat(inflight[n:d * n] if d > 1 else ca.SX(0, 1), u) if d else ca.SX(0, 1)
        return tau, sat, queue

    def initial(self, q0, dq0, u_of):
        """Z(0): the drive as if it had run at x(0) before t = 0.

        The previous reading is that of q(0) - h q'(0), the filter holds
        q'(0), and the commands in flight and the last torque are the law's
        torque at the first reading (``u_of(q_meas, v) -> (n,) array``),
        saturated.
        """
        n = self.n
        prev = self.encoder(q0 - self.h * dq0)
        Z = np.concatenate([prev, dq0, np.zeros(n * (1 + self.d))])
        qm, v = self.measure(Z, q0, dq0)
        u0 = np.asarray(u_of(qm, np.asarray(v, float)), float).ravel()
        if self.limit is not None:
            u0 = np.clip(u0, -self.limit, self.limit)
        return np.concatenate([prev, dq0, np.tile(u0, self.d + 1)])


def drive_readings(drive, period, q, dq):
    """What a controller reads through ``drive`` along a sampled motion.

    The same expressions the sampled-data run evaluates (encoder, velocity
    estimate; the drive state starts as in :func:`run_sampled`).

    Parameters
    ----------
    drive : DriveModel
    period : float
        h, s.
    q, dq : (N, n) arrays
        True joint positions and velocities at t_k = k h.

    Returns
    -------
    q_meas, v : (N, n) arrays
    """
    q, dq = np.atleast_2d(np.asarray(q, float)), np.atleast_2d(np.asarray(dq, float))
    N, n = q.shape
    drv = _Drive(drive, None, n, period)
    Z = ca.SX.sym("Z", 2 * n)
    x = ca.SX.sym("x", 2 * n)
    qm, v = drv.measure(Z, x[:n], x[n:])
    vf = v if drive.velocity == "filter" else Z[n:]
    F = ca.Function("read", [Z, x], [ca.vertcat(qm, vf), ca.vertcat(qm, v)])
    Z0 = np.concatenate([drv.encoder(q[0] - drv.h * dq[0]), dq[0]])
    _, out = F.mapaccum("reads", N)(Z0, np.hstack([q, dq]).T)
    out = out.full()
    return out[:n].T, out[n:].T


def _control_function(step, drive, n):
    """SX Function (S, D) -> (tau, S_drive_next, rec): one sample of the controller and the drive.

    S = [q, dq, w, Z] (plant, integral signal, drive state), D = [q_d, dq_d,
    r] at t_k; rec = [u, s, psi, tau, saturated, q_meas, v, w_next] ((8n,)).
    """
    S = ca.SX.sym("S", 3 * n + drive.size)
    D = ca.SX.sym("D", 3 * n)
    q, dq, w, Z = S[:n], S[n:2 * n], S[2 * n:3 * n], S[3 * n:]
    qm, v = drive.measure(Z, q, dq)
    u, s, psi_v, w_next = step(qm, v, D[:n], D[n:2 * n], D[2 * n:], w)
    tau, sat, queue = drive.apply(Z, u)
    vf = v if drive.model.velocity == "filter" else Z[n:2 * n]
    Znext = ca.vertcat(qm, vf, queue, tau)
    rec = ca.vertcat(u, s, psi_v, tau, sat, qm, v, w_next)
    return ca.Function("control", [S, D], [tau, ca.vertcat(w_next, Znext), rec], ["S", "D"],
                       ["tau", "S_next", "rec"])


def _step_function(control, plant, n, h, rtol, atol):
    """One period as an MX Function: [q, dq, w, Z], [q_d, dq_d, r] -> next state, this sample's record."""
    xp = ca.SX.sym("x", 2 * n)
    tp = ca.SX.sym("tau", n)
    F = ca.integrator("plant", "cvodes",
                      {"x": xp, "p": tp, "ode": ca.vertcat(xp[n:], plant.fd(xp[:n], xp[n:], tp))},
                      0.0, [h], {"abstol": atol, "reltol": rtol, "max_num_steps": 100000})
    S = ca.MX.sym("S", control.size_in(0))
    D = ca.MX.sym("D", 3 * n)  # [q_d, dq_d, r] at t_k
    tau, rest, rec = control(S, D)
    xnext = F(x0=S[:2 * n], p=tau)["xf"]  # tau held over the period
    return ca.Function("period", [S, D], [ca.vertcat(xnext, rest), rec], ["S", "D"], ["S_next", "rec"])


def run_sampled(design_result, period, options=None, *, plant=None, psi=True, integral=True, drive=None):
    """Sampled-data (3-13): control every ``period`` s, zero-order hold, through the drive.

    Samples run up to the last t_k <= t_end. At t_k the controller reads the
    drive's measured q and q' (:class:`~dracon.design.drive_model.DriveModel`),
    and the torque it computes reaches the plant delayed, rate-limited and
    saturated, held until t_k+1.

    Parameters
    ----------
    design_result : DesignResult
    period : float
        h, s.
    options : SimOptions, optional
    plant : Dynamics, optional
    psi, integral : bool
        Use psi and w (w from the design's w(0); without w, w is held at 0).
    drive : DriveModel, optional
        Default: the design's ``[drive]`` (the ideal drive when absent).

    Returns
    -------
    Run
        ``tau`` is the torque applied from each t_k; with a non-ideal drive
        ``tau_demand`` (the law's u_k), ``q_meas`` and ``dq_meas`` (what the
        law read) and, with a torque limit, ``saturated``.

    Raises
    ------
    DesignError
        A drive that does not fit the robot.
    SimulationError
        The integrator failed or the loop diverged.
    """
    dr = design_result
    d = dr.design
    opts = replace(options or SimOptions(), period=period).resolved(d)
    h = opts.period
    drive_model = (d.drive if drive is None else drive).checked(d.robot)
    plant = simulated_plant(dr, opts) if plant is None else plant
    n = d.n
    N = int(math.floor(opts.t_end / h + 1e-9))
    tk = h * np.arange(N + 1)
    qd, dqd, r = sample_inputs(dr, tk)
    step = arm_step(dr, h, psi=psi, integral=integral)
    drv = _Drive(drive_model, d.robot, n, h)
    control = _control_function(step, drv, n)
    period_fn = _step_function(control, plant, n, h, opts.rtol, opts.atol)
    x0, w0 = initial_state(d, opts)[:2 * n], initial_integral(dr) if integral else np.zeros(n)  # (3-5): w = 0
    S0 = np.concatenate([x0, w0, drv.initial(x0[:n], x0[n:], _FirstTorque(step, qd[0], dqd[0], r[0], w0))])
    Dall = np.hstack([qd, dqd, r]).T  # (3n, N+1)
    t0 = time.perf_counter()
    try:
        if N:
            with solver_quiet():
                Ss, recs = (v.full() for v in period_fn.mapaccum("steps", N)(S0, Dall[:, :N]))
        else:
            Ss, recs = np.zeros((len(S0), 0)), np.zeros((8 * n, 0))
    except RuntimeError as exc:
        raise SimulationError(f"sampled-data run (h = {h:g} s) failed: {solver_reason(exc)}") from None
    wall = time.perf_counter() - t0
    if not np.all(np.isfinite(Ss)):
        raise SimulationError(f"the sampled-data loop (h = {h:g} s) diverged")
    Ss = np.hstack([S0[:, None], Ss])  # (3n + |Z|, N+1)
    # The last sample's record (its torque would act after t_end).
    recs = np.hstack([recs, control(Ss[:, -1], Dall[:, -1])[2].full()])
    q, dq, w = Ss[:n].T, Ss[n:2 * n].T, Ss[2 * n:3 * n].T
    u, s, psi_v, tau, sat, qm, v, _ = (recs[k * n:(k + 1) * n].T for k in range(8))
    info = {"integrator": "cvodes between samples", "rtol": float(opts.rtol), "atol": float(opts.atol),
            "period": float(h), "samples": N + 1, "wall_time_s": float(wall)}
    if not drive_model.ideal:
        info["drive"] = {**drive_model.to_dict(), "description": drive_model.describe()}
    law = Law("decentralized", psi, integral)
    name = "adaptive_integral_sampled" if integral else "adaptive_sampled"
    label = f"(3-13) sampled, h = {h:g} s, zero-order hold" if integral else f"(3-5) sampled, h = {h:g} s"
    if drive_model.ideal:
        return Run(name, label, law, tk, q, dq, qd, dqd, qd, dqd, w, tau, s, psi_v, info)
    return Run(name, label, law, tk, q, dq, qd, dqd, qd, dqd, w, tau, s, psi_v, info,
               tau_demand=u, saturated=None if drv.limit is None else sat > 0.5, torque_limit=drv.limit,
               q_meas=qm, dq_meas=v)


class _FirstTorque:
    """u(q_meas, v) of the law at t_0 (w = w(0)): the drive's torque before the first sample."""

    def __init__(self, step, qd0, dqd0, r0, w0):
        self.step, self.args, self.w0 = step, (qd0, dqd0, r0), np.asarray(w0, float)

    def __call__(self, qm, v):
        return self.step(qm, v, *self.args, self.w0)[0].full()


def _whole_run(period_fn, N, jit):
    """(S0, D (3n, N), theta) -> (states, records) over N periods; compiled when ``jit`` (and possible)."""
    S0 = ca.MX.sym("S0", period_fn.size_in(0))
    D = ca.MX.sym("D", period_fn.size_in(1)[0], N)
    theta = ca.MX.sym("theta", period_fn.size_in(2))
    out = period_fn.mapaccum("steps", N)(S0, D, ca.repmat(theta, 1, N))
    fn = ca.Function("run", [S0, D, theta], list(out), ["S0", "D", "theta"], ["S", "rec"])
    if jit:
        try:
            return _compiled(fn), True
        except (RuntimeError, OSError):
            pass  # no working C compiler: CasADi's virtual machine
    return fn, False


def _compiled(fn):
    """``fn`` generated as C, compiled by the system's compiler and loaded.

    CasADi's own JIT writes into the working directory under names that
    forked worker processes can share; here each compilation has its own
    temporary directory, removed once the library is loaded (the loaded
    code stays mapped).
    """
    import os
    import shutil
    import tempfile

    path = tempfile.mkdtemp(prefix="dracon-jit-")
    try:
        cg = ca.CodeGenerator("run.c")
        cg.add(fn)
        src = cg.generate(path + os.sep)
        imp = ca.Importer(src, "shell", {"flags": ["-O1"], "directory": path, "cleanup": False})
        return ca.external(fn.name(), imp)
    finally:
        shutil.rmtree(path, ignore_errors=True)



def _rk4(fd, x, tau, theta, n, h, m):
    """m RK4 steps of x' = [dq, fd(q, dq, tau, theta)] over h (tau held)."""
    dt = h / m

    def f(z):
        return ca.vertcat(z[n:], fd(z[:n], z[n:], tau, theta))

    for _ in range(m):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


class FixedStepSampled:
    """The sampled-data run with the plant's payload and mass scales as parameters.

    Built once (one derivation, one CasADi graph) and run for any
    perturbed plant: the Monte-Carlo studies' evaluator. The controller, the
    drive and the samples are those of :func:`run_sampled`; the plant is
    :class:`~dracon.simulate.plant.ParametricPlant` integrated by classical
    RK4 with ``substeps`` steps per period (default: steps of at most
    ``RK4_MAX_SUBSTEP``) instead of cvodes.

    Parameters
    ----------
    design_result : DesignResult
    period : float
        h, s.
    options : SimOptions, optional
        Its ``t_end``; payload, mass scale and offsets are given per run.
    drive : DriveModel, optional
        Default: the design's.
    substeps : int, optional
    jit : bool
        Compile the whole run to C (CasADi's JIT through the system's C
        compiler, about 1 s once, then ~10x faster runs); when the compiler
        is missing or fails, the run is evaluated by CasADi's virtual machine
        (``self.compiled`` says which).
    """

    def __init__(self, design_result, period, options=None, *, drive=None, substeps=None, jit=False):
        dr = self.design_result = design_result
        d = dr.design
        self.opts = replace(options or SimOptions(), period=period).resolved(d)
        h = self.h = self.opts.period
        self.drive_model = (d.drive if drive is None else drive).checked(d.robot)
        n = self.n = d.n
        self.m = int(substeps) if substeps is not None else max(1, math.ceil(h / RK4_MAX_SUBSTEP - 1e-9))
        N = self.N = int(math.floor(self.opts.t_end / h + 1e-9))
        self.t = h * np.arange(N + 1)
        self.qd, self.dqd, self.r = sample_inputs(dr, self.t)
        self.step = arm_step(dr, h)
        self.drive = _Drive(self.drive_model, d.robot, n, h)
        self.control = _control_function(self.step, self.drive, n)
        coulomb = any(j.drive.coulomb != 0 for j in d.robot.joints)
        fd = ParametricPlant(d.robot, self.opts.coulomb_eps if coulomb else None).fd
        # Small plants are inlined (one flat SX graph, the fastest to evaluate);
        # a large one stays one function called 4 m times per period, so that the
        # generated C holds it once (compiling 4 m inlined copies of a 6-joint
        # arm's dynamics takes minutes).
        sym = ca.SX if fd.n_instructions() <= INLINE_LIMIT else ca.MX
        S = sym.sym("S", self.control.size_in(0))
        D = sym.sym("D", 3 * n)
        theta = sym.sym("theta", n + 1)
        tau, rest, rec = self.control(S, D)
        xnext = _rk4(fd, S[:2 * n], tau, theta, n, h, self.m)
        period_fn = ca.Function("period", [S, D, theta], [ca.vertcat(xnext, rest), rec])
        self.steps, self.compiled = (_whole_run(period_fn, N, jit) if N else (None, False))
        self.D = np.hstack([self.qd, self.dqd, self.r]).T
        self.D_rows = np.ascontiguousarray(self.D[:, :-1].T)  # (N, 3n): the (3n, N) input's memory
        self.w0 = initial_integral(dr)
        self.first = _FirstTorque(self.step, self.qd[0], self.dqd[0], self.r[0], self.w0)

    def run(self, payload=0.0, mass_scale=1.0, q_offset=0.0, dq_offset=0.0):
        """One run on the plant with this payload (kg) and these mass scales, from x_d(0) + offsets.

        Returns
        -------
        Run
            As :func:`run_sampled`'s (``tau_demand``, ``saturated`` with a
            torque limit, ``q_meas``, ``dq_meas`` always recorded).

        Raises
        ------
        SimulationError
            The loop diverged.
        """
        n, h = self.n, self.h
        opts = replace(self.opts, q_offset=q_offset, dq_offset=dq_offset)
        x0 = initial_state(self.design_result.design, opts)[:2 * n]
        S0 = np.concatenate([x0, self.w0, self.drive.initial(x0[:n], x0[n:], self.first)])
        theta = ParametricPlant.theta(payload, mass_scale, n)
        # Through the buffer API: DM -> numpy conversion would cost as much as the run.
        Ss, recs = np.empty((self.N, len(S0))), np.empty((self.N, 8 * n))
        if self.N:
            call_into(self.steps, {"S0": S0, "D": self.D_rows, "theta": theta}, {"S": Ss, "rec": recs})
        Ss, recs = Ss.T, recs.T
        if not np.all(np.isfinite(Ss)):
            raise SimulationError(f"the sampled-data loop (h = {h:g} s) diverged")
        Ss = np.hstack([S0[:, None], Ss])
        recs = np.hstack([recs, self.control(Ss[:, -1], self.D[:, -1])[2].full()])
        q, dq, w = Ss[:n].T, Ss[n:2 * n].T, Ss[2 * n:3 * n].T
        u, s, psi_v, tau, sat, qm, v, _ = (recs[k * n:(k + 1) * n].T for k in range(8))
        info = {"integrator": f"RK4, {self.m} steps per period" + (" (compiled)" if self.compiled else ""),
                "period": float(h), "samples": self.N + 1,
                "drive": {**self.drive_model.to_dict(), "description": self.drive_model.describe()},
                "payload_kg": float(payload), "mass_scale": theta[1:].tolist()}
        lim = self.drive.limit
        return Run("adaptive_integral_sampled", f"(3-13) sampled, h = {h:g} s, RK4 plant",
                   Law("decentralized", True, True), self.t, q, dq, self.qd, self.dqd, self.qd, self.dqd,
                   w, tau, s, psi_v, info, tau_demand=u, saturated=None if lim is None else sat > 0.5,
                   torque_limit=lim, q_meas=qm, dq_meas=v)
