"""The continuous closed loops: plant, control law, trajectory segments (docs/method.md s.3, s.4).

The state of every continuous loop is x = [q, dq, q_m, dq_m, w] ((5n,)):
plant, reference model (3-1) and integral signal (3-15). The right-hand
side is one CasADi SX function of local time on a segment, the state and
parameters p = [w_on, segment start, (t_s, c_0..c_5) per joint]: on each
segment every joint's desired trajectory is one polynomial q_d(t) = sum_k
c_k (t - t_s)^k (:func:`dracon.design.trajectory.segments`, built on the
trajectory's PPoly), so cvodes, restarted at every breakpoint, never steps
across the trapezoid's acceleration jumps.

The decentralized law is the design's per-joint law Functions
(:func:`dracon.design.law.joint_laws`, the ones ``arm_law`` stacks), called
on the loop's SX symbols (which inlines them): the law is written once, in ``design/law.py``. Without the
integral signal it is the same law with w held at 0 (w(0) = 0 and w'
multiplied by the run's w_on flag); without psi it is the Function built
with ``psi=False``. With it, w starts at the design's w0
(:func:`dracon.design.law.initial_integral`, 0 unless the design gives one).
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from dracon.design.law import initial_integral, joint_laws
from dracon.design.trajectory import DEGREE, segments

from .options import SimOptions, SimulationError, solver_quiet, solver_reason
from .plant import initial_state, simulated_plant
from .run import Run

__all__ = ["ClosedLoop", "run_law", "local_grid", "call_into"]

_OUTPUTS = ("tau", "s", "psi", "qd", "dqd", "demand")


def _poly(c, tau):
    """q, dq, ddq of sum_k c_k tau^k (SX or float)."""
    q = sum(c[k] * tau**k for k in range(DEGREE + 1))
    dq = sum(k * c[k] * tau ** (k - 1) for k in range(1, DEGREE + 1))
    ddq = sum(k * (k - 1) * c[k] * tau ** (k - 2) for k in range(2, DEGREE + 1))
    return q, dq, ddq


def _reference(design_result, p, t_abs, qm, dqm):
    """Desired trajectory, reference input and reference model (3-1) on a segment (SX)."""
    qd, dqd, ddqd, r, dqm_dot = ([] for _ in range(5))
    for i, g in enumerate(design_result.joints):
        base = 2 + (DEGREE + 2) * i
        q, dq, ddq = _poly([p[base + 1 + k] for k in range(DEGREE + 1)], t_abs - p[base])
        ref = g.reference
        ri = (ddq - ref.a2 * dq - ref.a1 * q) / ref.beta_m
        qd.append(q)
        dqd.append(dq)
        ddqd.append(ddq)
        r.append(ri)
        dqm_dot.append(ref.a1 * qm[i] + ref.a2 * dqm[i] + ref.beta_m * ri)  # (3-1)
    V = ca.vertcat
    return V(*qd), V(*dqd), V(*ddqd), V(*r), V(*dqm_dot)


def _law(design_result, psi, *signals):
    """u, s, psi, w_dot ((n,) SX each): joint i's law Function on joint i's signals.

    The same per-joint Functions :func:`dracon.design.law.arm_law` stacks
    (calling them here, on SX, inlines them; skipping the stacked Function
    saves its construction in every loop built).
    """
    outs = [f(*(x[i] for x in signals)) for i, f in enumerate(joint_laws(design_result, psi=psi))]
    return tuple(ca.vertcat(*(o[k] for o in outs)) for k in range(4))


def _pd_baseline(design_result, q, dq, qd, dqd, r):
    """PD baseline in error form, written independently of (3-5) (a test checks they agree)."""
    u = []
    for i, g in enumerate(design_result.joints):
        kp, kd = -g.K_x[0], -g.K_x[1]
        ff = g.K_b * r[i] + g.K_x[0] * qd[i] + g.K_x[1] * dqd[i]
        u.append(kp * (qd[i] - q[i]) + kd * (dqd[i] - dq[i]) + ff)
    return ca.vertcat(*u)


def _computed_torque(design_result, q, dq, qd, dqd, ddqd):
    """Computed torque with the nominal model and the reference poles."""
    nom = design_result.dynamics
    kp = ca.DM([-g.reference.a1 for g in design_result.joints])
    kd = ca.DM([-g.reference.a2 for g in design_result.joints])
    return nom.M(q) @ (ddqd + kd * (dqd - dq) + kp * (qd - q)) + nom.c(q, dq) + nom.g(q)


class ClosedLoop:
    """The closed-loop ODE of one law on one plant.

    State x = [q, dq, q_m, dq_m, w] ((5n,)), local time t on a segment,
    parameters p = [w_on, segment start, (t_s, c_0..c_5) per joint]
    ((2 + 7n,)). One loop serves the law with and without the integral
    signal (``w_on``); psi on or off is fixed when it is built.

    Parameters
    ----------
    design_result : DesignResult
    plant : Dynamics
        The simulated plant (its forward dynamics ``fd``).
    kind : str
        A :class:`Law` kind.
    psi : bool
        Decentralized only: build the law with the robust term.
    torque_limit : (n,) array, optional
        The plant saturates joint i's torque at +-torque_limit[i] (N m),
        whatever the law asks for (its ``demand``); None: no limit.
    """

    CHUNK = 512  # samples per evaluation of the output map

    def __init__(self, design_result, plant, kind, psi=True, torque_limit=None):
        dr = design_result
        n = dr.design.n
        self.n, self.kind, self.psi = n, kind, bool(psi)
        self.torque_limit = None if torque_limit is None else np.asarray(torque_limit, float)
        tl = ca.SX.sym("t", 1)
        x = ca.SX.sym("x", 5 * n)
        p = ca.SX.sym("p", 2 + (DEGREE + 2) * n)
        q, dq, qm, dqm, w = (x[k * n:(k + 1) * n] for k in range(5))
        w_on = p[0]
        qd, dqd, ddqd, r, dqm_dot = _reference(dr, p, p[1] + tl, qm, dqm)
        # The law's s and psi are recorded for every kind (as signals of the run).
        u, s, psi_v, w_dot = _law(dr, self.psi, q, dq, qm, dqm, r, w)
        if kind == "decentralized":
            tau, w_dot = u, w_on * w_dot  # (3-5) / (3-13); w' = 0 keeps w at w(0) = 0
        else:
            w_dot = ca.SX.zeros(n)
            if kind == "pd":
                tau = _pd_baseline(dr, q, dq, qd, dqd, r)
            elif kind == "computed_torque":
                tau = _computed_torque(dr, q, dq, qd, dqd, ddqd)
            else:
                tau = ca.SX.zeros(n)
        demand = tau
        if self.torque_limit is not None:
            L = ca.DM(self.torque_limit)
            tau = ca.fmin(ca.fmax(demand, -L), L)
        ode = ca.vertcat(dq, plant.fd(q, dq, tau), dqm, dqm_dot, w_dot)
        names = ["t", "x", "p"]
        self.rhs = ca.Function("rhs", [tl, x, p], [ode], names, ["xdot"])
        self.out = ca.Function("out", [tl, x, p], [tau, s, psi_v, qd, dqd, demand], names, list(_OUTPUTS))
        self.dae = {"t": tl, "x": x, "p": p, "ode": ode}
        self._integrators = {}
        self._map = None

    def matches(self, law, torque_limit=None):
        """bool: this loop integrates ``law`` (with this torque limit)."""
        same_limit = (self.torque_limit is None and torque_limit is None) or (
            self.torque_limit is not None and torque_limit is not None
            and np.array_equal(self.torque_limit, torque_limit))
        return same_limit and self.kind == law.kind and (law.kind != "decentralized" or self.psi == law.psi)

    def parameters(self, law, segment):
        """(2 + 7n,) array p of ``law`` on a :class:`~dracon.design.trajectory.Segment`."""
        p = [float(law.integral), segment.start]
        for ts, c in segment.pieces:
            p += [ts, *c]
        return np.array(p)

    def outputs(self, tl, X, P):
        """``out`` at N samples: dict of (N, n) arrays (tau, s, psi, qd, dqd).

        Evaluated through one map of fixed size, built once and applied chunk
        by chunk: building a map of all N samples costs ~1 us per sample,
        more than evaluating it.
        """
        N, n, m = X.shape[0], self.n, self.CHUNK
        if self._map is None:
            self._map = self.out.map(m, "serial")
        outs = {k: np.empty((N, n)) for k in _OUTPUTS}
        for a in range(0, N, m):
            b = min(a + m, N)
            pad = m - (b - a)
            args = {"t": tl[a:b], "x": X[a:b], "p": P[a:b]}
            if pad:
                args = {k: np.concatenate([v, np.repeat(v[-1:], pad, axis=0)]) for k, v in args.items()}
            res = {k: np.empty((m, n)) for k in _OUTPUTS}
            call_into(self._map, args, res)
            for k in _OUTPUTS:
                outs[k][a:b] = res[k][: b - a]
        return outs

    def integrator(self, grid, rtol, atol):
        """cvodes over [0, grid[-1]] with outputs at ``grid`` (cached)."""
        key = (np.asarray(grid, float).tobytes(), rtol, atol)
        if key not in self._integrators:
            self._integrators[key] = ca.integrator(
                "F", "cvodes", self.dae, 0.0, list(map(float, grid)),
                {"abstol": atol, "reltol": rtol, "max_num_steps": 100000})
        return self._integrators[key]


def local_grid(length, dt):
    """Output times of a segment of ``length`` s, step ``dt``, ending exactly at ``length``.

    Returns
    -------
    (k,) array
        dt, 2 dt, ..., length (local times after the segment's start).
    """
    k = int(math.floor(length / dt + 1e-9))
    g = dt * np.arange(1, k + 1)
    if k == 0 or length - g[-1] > 1e-9 * max(dt, length):
        g = np.append(g, length)
    else:
        g[-1] = length
    return g


class _ScipyRhs:
    """The loop's right-hand side as a scipy callable for one parameter vector."""

    def __init__(self, rhs, p):
        self.rhs, self.p = rhs, ca.DM(p)

    def __call__(self, tl, x):
        return self.rhs(tl, x, self.p).full().ravel()


def _scipy_segment(rhs, x, p, grid, method, rtol, atol, seg):
    from scipy.integrate import solve_ivp

    sol = solve_ivp(_ScipyRhs(rhs, p), (0.0, grid[-1]), x, method=method, t_eval=grid, rtol=rtol, atol=atol)
    if not sol.success:
        raise SimulationError(f"scipy {method} failed on [{seg.start:g}, {seg.end:g}] s: {sol.message}")
    return sol.y, sol.nfev


def _integrate(loop, law, segs, grids, x0, method, rtol, atol):
    """States, parameters, local and absolute times at every output sample."""
    n = loop.n
    N = 1 + sum(len(g) for g in grids)
    # Column k of the (5n, N) state is row k here: the memory layout CasADi's
    # column-major buffers write into directly.
    X = np.empty((N, 5 * n))
    P = np.empty((N, len(loop.parameters(law, segs[0]))))
    tl, t = np.zeros(N), np.zeros(N)
    X[0] = x0
    P[0] = loop.parameters(law, segs[0])
    fevals = 0  # scipy's right-hand side evaluations (cvodes' buffer calls keep no statistics)
    k = 1
    for seg, grid in zip(segs, grids):
        p = loop.parameters(law, seg)
        sl = slice(k, k + len(grid))
        if method == "cvodes":
            try:
                with solver_quiet():
                    call_into(loop.integrator(grid, rtol, atol), {"x0": X[k - 1].copy(), "p": p}, {"xf": X[sl]})
            except RuntimeError as exc:
                raise SimulationError(f"cvodes failed on [{seg.start:g}, {seg.end:g}] s: {solver_reason(exc)}") from None
        else:
            Y, nfev = _scipy_segment(loop.rhs, X[k - 1], p, grid, method, rtol, atol, seg)
            X[sl] = Y.T
            fevals += nfev
        if not np.all(np.isfinite(X[sl])):
            raise SimulationError(f"the closed loop diverged on [{seg.start:g}, {seg.end:g}] s")
        P[sl], tl[sl], t[sl] = p, grid, seg.start + grid
        k += len(grid)
    return X, P, tl, t, fevals


def run_law(design_result, law, options=None, *, plant=None, method="cvodes",
            rtol=None, atol=None, name=None, label=None, loop=None, torque_limit="design"):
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
    name, label : str, optional
    loop : ClosedLoop, optional
        A loop built for this law and plant, reused with its cached
        integrators (built here when not given).
    torque_limit : (n,) array, optional
        Saturation of the plant's torque, N m. Default: the design's
        ``[drive]`` torque limit (None: unlimited).

    Returns
    -------
    Run

    Raises
    ------
    ValueError
        A ``loop`` built for another law.
    SimulationError
        The integrator failed or the loop diverged.
    """
    d = design_result.design
    opts = (options or SimOptions()).resolved(d)
    rtol = float(opts.rtol if rtol is None else rtol)
    atol = float(opts.atol if atol is None else atol)
    if isinstance(torque_limit, str) and torque_limit == "design":
        torque_limit = d.drive.limits(d.robot)
    if loop is None:
        plant = simulated_plant(design_result, opts) if plant is None else plant
        loop = ClosedLoop(design_result, plant, law.kind, law.psi, torque_limit)
    elif not loop.matches(law, torque_limit):
        raise ValueError(f"run_law: the loop was built for {loop.kind} (psi {loop.psi}, torque limit "
                         f"{loop.torque_limit}), not for {law} (torque limit {torque_limit})")
    segs = segments([j.trajectory for j in d.joints], opts.t_end)
    grids = [local_grid(s.end - s.start, opts.output_step) for s in segs]
    t0 = time.perf_counter()
    # w(0): the design's w0 for (3-13); (3-5) and the baselines hold w = 0.
    w0 = initial_integral(design_result) if law.kind == "decentralized" and law.integral else None
    X, P, tl, t, fevals = _integrate(loop, law, segs, grids, initial_state(d, opts, w0), method, rtol, atol)
    wall = time.perf_counter() - t0
    # Algebraic outputs (tau, s, psi, q_d, dq_d) at every sample, in one call.
    outs = loop.outputs(tl, X, P)
    n = d.n
    q, dq, qm, dqm, w = (X[:, j * n:(j + 1) * n] for j in range(5))
    info = {"integrator": method, "rtol": rtol, "atol": atol,
            "rhs_evaluations": None if method == "cvodes" else int(fevals),
            "wall_time_s": float(wall), "segments": [[float(s.start), float(s.end)] for s in segs]}
    lim = loop.torque_limit
    extra = {} if lim is None else {"tau_demand": outs["demand"], "torque_limit": lim,
                                     "saturated": np.abs(outs["demand"]) > lim}
    return Run(name or law.kind, label or law.kind, law, t, q, dq, qm, dqm, outs["qd"], outs["dqd"],
               w, outs["tau"], outs["s"], outs["psi"], info, **extra)


def call_into(F, args, results):
    """Evaluate a CasADi Function through its buffer API, writing outputs in place.

    Parameters
    ----------
    F : casadi.Function
    args, results : dict of str to numpy array
        Input / output names to float64 arrays whose C-order memory is the
        column-major layout of the CasADi matrix (a (cols, rows) C array for
        a (rows, cols) matrix); ``results`` must be C-contiguous.

    Returns
    -------
    dict
        ``results``, filled.
    """
    buf, ev = F.buffer()
    keep = []
    for name, a in args.items():
        a = np.ascontiguousarray(a, dtype=float)
        keep.append(a)
        buf.set_arg(F.index_in(name), memoryview(a))
    for name, r in results.items():
        if not (r.flags.c_contiguous and r.dtype == np.float64):
            raise ValueError(f"result buffer {name} must be C-contiguous float64")
        buf.set_res(F.index_out(name), memoryview(r))
    ev()
    return results
