"""The closed-loop ODE: plant, control laws, trajectory pieces (METHOD.md s.3, s.4).

Used by :mod:`dracon.verify.simulate`. The state of every continuous loop is
x = [q, dq, q_m, dq_m, w] ((5n,)): plant, reference model (3-1) and integral
signal (3-15). The right-hand side is one CasADi SX function of local time on
a segment, the state and parameters p = [psi_on, w_on, segment start,
(t_s, c_0..c_5) per joint]: on each segment every joint's desired trajectory
is one polynomial q_d(t) = sum_k c_k (t - t_s)^k, so cvodes, restarted at
every breakpoint, never steps across the trapezoid's acceleration jumps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from dracon.design.robot import Body
from dracon.design.trajectory import Quintic, Trapezoid
from dracon.errors import DesignError

__all__ = ["Law", "Run", "desired", "perturbed_chain", "trajectory_pieces"]

_DEG = 5  # polynomial degree of a trajectory piece (quintic)


# --------------------------------------------------------------------------
# Plant and trajectory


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


def trajectory_pieces(traj):
    """A trajectory as polynomial pieces.

    Parameters
    ----------
    traj : Trapezoid or Quintic

    Returns
    -------
    list of (float, float, (6,) array)
        (start, end, c): on [start, end), q_d(t) = sum_k c_k (t - start)^k.
        The last piece ends at +inf (the final position is held).
    """
    if isinstance(traj, Trapezoid):
        T, ta = traj.duration, traj.accel_time
        if ta == 0.0:
            return [(0.0, math.inf, _coef(traj.q0))]
        sg = math.copysign(1.0, traj.qf - traj.q0)
        a = traj.acceleration
        v = a * ta
        out = [(0.0, ta, _coef(traj.q0, 0.0, sg * a / 2))]
        if T - 2 * ta > 0:
            out.append((ta, T - ta, _coef(traj.q0 + sg * a * ta**2 / 2, sg * v)))
        out.append((T - ta, T, _coef(traj.qf - sg * a * ta**2 / 2, sg * v, -sg * a / 2)))
        out.append((T, math.inf, _coef(traj.qf)))
        return out
    if isinstance(traj, Quintic):
        T, d = traj.duration, traj.qf - traj.q0
        return [(0.0, T, _coef(traj.q0, 0, 0, 10 * d / T**3, -15 * d / T**4, 6 * d / T**5)),
                (T, math.inf, _coef(traj.qf))]
    raise DesignError([f"simulate: trajectory of kind {type(traj).__name__} has no polynomial pieces"])


def _coef(*c):
    out = np.zeros(_DEG + 1)
    out[: len(c)] = c
    return out


def desired(design, t):
    """Desired positions, velocities, accelerations from the pieces.

    Right-continuous at the breakpoints (the value of the piece that starts
    there), which is what a sampled controller holds over the next period.

    Parameters
    ----------
    design : Design
    t : (N,) array_like

    Returns
    -------
    qd, dqd, ddqd : (N, n) arrays
    """
    t = np.asarray(t, float)
    out = np.zeros((3, len(t), design.n))
    for i, jd in enumerate(design.joints):
        for a, b, c in trajectory_pieces(jd.trajectory):
            m = (t >= a) & (t < b)
            if a == 0.0:
                m |= t < 0.0
            for k, v in enumerate(_poly(c, t[m] - a)):
                out[k, m, i] = v
    return out[0], out[1], out[2]


def _segments(design, t_end):
    """Breakpoints [0, ..., t_end] and, per segment, each joint's piece."""
    pieces = [trajectory_pieces(j.trajectory) for j in design.joints]
    cuts = sorted({p[0] for ps in pieces for p in ps if 0.0 < p[0] < t_end})
    edges = [0.0, *cuts, float(t_end)]
    segs = []
    for a, b in zip(edges[:-1], edges[1:]):
        per_joint = []
        for ps in pieces:
            pc = next(p for p in ps if p[0] <= a < p[1])
            per_joint.append((pc[0], pc[2]))
        segs.append((a, b, per_joint))
    return segs


def _poly(c, tau):
    """q, dq, ddq of sum_k c_k tau^k (SX or float)."""
    q = sum(c[k] * tau**k for k in range(_DEG + 1))
    dq = sum(k * c[k] * tau ** (k - 1) for k in range(1, _DEG + 1))
    ddq = sum(k * (k - 1) * c[k] * tau ** (k - 2) for k in range(2, _DEG + 1))
    return q, dq, ddq


# --------------------------------------------------------------------------
# Control laws


@dataclass(frozen=True)
class Law:
    """A control law of the closed loop.

    Parameters
    ----------
    kind : {"decentralized", "pd", "computed_torque", "zero"}
        ``decentralized`` is (3-5) / (3-13); ``pd`` is the PD baseline
        tau_i = kp_i (q_di - q_i) + kd_i (dq_di - dq_i) + ff_i with
        kp_i = -K_xi1, kd_i = -K_xi2, ff_i = K_bi r_i + K_xi x_di (written
        independently of (3-5), equal to it with psi and w off);
        ``computed_torque`` is tau = M(q) (q_d'' + Kd e' + Kp e) + c + g with
        the nominal model; ``zero`` is tau = 0.
    psi : bool
        Use the robust term psi (decentralized only).
    integral : bool
        Use the integral signal w (decentralized only).
    """

    kind: str = "decentralized"
    psi: bool = True
    integral: bool = False

    def __post_init__(self):
        if self.kind not in ("decentralized", "pd", "computed_torque", "zero"):
            raise DesignError([f"simulate.law: unknown kind {self.kind!r}"])

    @property
    def flags(self):
        return [float(self.psi), float(self.integral)]


class _Loop:
    """The closed-loop ODE of one law kind on one plant.

    State x = [q, dq, q_m, dq_m, w] ((5n,)), local time t on a segment,
    parameters p = [psi_on, w_on, segment start, (t_s, c_0..c_5) per joint].
    """

    def __init__(self, design_result, plant, kind):
        dr = design_result
        n = dr.design.n
        self.n, self.kind = n, kind
        tl = ca.SX.sym("t", 1)
        x = ca.SX.sym("x", 5 * n)
        p = ca.SX.sym("p", 3 + 7 * n)
        q, dq, qm, dqm, w = (x[k * n:(k + 1) * n] for k in range(5))
        psi_on, w_on, t_seg = p[0], p[1], p[2]
        t_abs = t_seg + tl
        qd, dqd, ddqd, r, s, psi, u, dqm_dot, w_dot = ([None] * n for _ in range(9))
        for i, (g, jd) in enumerate(zip(dr.joints, dr.design.joints)):
            base = 3 + 7 * i
            qd[i], dqd[i], ddqd[i] = _poly([p[base + 1 + k] for k in range(_DEG + 1)], t_abs - p[base])
            ref = g.reference
            r[i] = (ddqd[i] - ref.a2 * dqd[i] - ref.a1 * qd[i]) / ref.beta_m
            # e_i = x_mi - x_i; s_i = b_i^T P_i e_i with b_i = [0, beta_i] (3-6)
            e_q, e_dq = qm[i] - q[i], dqm[i] - dq[i]
            s[i] = g.beta * (g.P[1, 0] * e_q + g.P[1, 1] * e_dq)
            psi[i] = jd.rho * s[i] / ca.fmax(ca.fabs(s[i]), jd.delta)  # (3-6), boundary layer
            dqm_dot[i] = ref.a1 * qm[i] + ref.a2 * dqm[i] + ref.beta_m * r[i]  # (3-1)
            if kind == "decentralized":
                # (3-5) / (3-13), joint i's signals only
                u[i] = g.K_x[0] * q[i] + g.K_x[1] * dq[i] + g.K_b * r[i] + psi_on * psi[i] + w_on * w[i]
                w_dot[i] = w_on * jd.alpha * s[i]  # (3-15)
            elif kind == "pd":
                kp, kd = -g.K_x[0], -g.K_x[1]
                ff = g.K_b * r[i] + g.K_x[0] * qd[i] + g.K_x[1] * dqd[i]
                u[i] = kp * (qd[i] - q[i]) + kd * (dqd[i] - dq[i]) + ff
                w_dot[i] = ca.SX(0)
            else:
                w_dot[i] = ca.SX(0)
        V = ca.vertcat
        qd, dqd, ddqd, r, s, psi = V(*qd), V(*dqd), V(*ddqd), V(*r), V(*s), V(*psi)
        if kind == "computed_torque":
            nom = dr.dynamics
            kp = ca.DM([-g.reference.a1 for g in dr.joints])
            kd = ca.DM([-g.reference.a2 for g in dr.joints])
            tau = nom.M(q) @ (ddqd + kd * (dqd - dq) + kp * (qd - q)) + nom.c(q, dq) + nom.g(q)
        elif kind == "zero":
            tau = ca.SX.zeros(n)
        else:
            tau = V(*u)
        ode = V(dq, plant.fd(q, dq, tau), dqm, V(*dqm_dot), V(*w_dot))
        names = ["t", "x", "p"]
        self.rhs = ca.Function("rhs", [tl, x, p], [ode], names, ["xdot"])
        self.out = ca.Function("out", [tl, x, p], [tau, s, psi, qd, dqd],
                               names, ["tau", "s", "psi", "qd", "dqd"])
        self.dae = {"t": tl, "x": x, "p": p, "ode": ode}
        self._cache = {}
        self._maps = {}

    _CHUNK = 512

    def outputs(self, tl, X, P):
        """``out`` at N samples: dict of (N, n) arrays (tau, s, psi, qd, dqd).

        Evaluated through one map of fixed size, built once and applied chunk
        by chunk: building a map of all N samples costs ~1 us per sample,
        more than evaluating it.
        """
        N, n = X.shape[0], self.n
        m = self._CHUNK
        if m not in self._maps:
            self._maps[m] = self.out.map(m, "serial")
        F = self._maps[m]
        names = ("tau", "s", "psi", "qd", "dqd")
        outs = {k: np.empty((N, n)) for k in names}
        for a in range(0, N, m):
            b = min(a + m, N)
            pad = m - (b - a)
            args = {"t": tl[a:b], "x": X[a:b], "p": P[a:b]}
            if pad:
                args = {k: np.concatenate([v, np.repeat(v[-1:], pad, axis=0)]) for k, v in args.items()}
            res = {k: np.empty((m, n)) for k in names}
            _call_into(F, args, res)
            for k in names:
                outs[k][a:b] = res[k][: b - a]
        return outs

    def integrator(self, local_grid, rtol, atol):
        """cvodes over [0, local_grid[-1]] with outputs at local_grid (cached)."""
        key = (np.asarray(local_grid, float).tobytes(), rtol, atol)
        if key not in self._cache:
            self._cache[key] = ca.integrator(
                "F", "cvodes", self.dae, 0.0, list(map(float, local_grid)),
                {"abstol": atol, "reltol": rtol, "max_num_steps": 100000})
        return self._cache[key]


def _local_grid(length, dt):
    k = int(math.floor(length / dt + 1e-9))
    g = dt * np.arange(1, k + 1)
    if k == 0 or length - g[-1] > 1e-9 * max(dt, length):
        g = np.append(g, length)
    else:
        g[-1] = length
    return g


# --------------------------------------------------------------------------
# Runs


@dataclass(frozen=True)
class Run:
    """One simulated closed loop, sampled on its output grid.

    Attributes
    ----------
    name, label : str
    law : Law
    t : (N,) array
        s.
    q, dq : (N, n) arrays
        Plant state.
    qm, dqm : (N, n) arrays
        Reference model state (integrated; for the sampled run the exact
        x_m(t_k) = x_d(t_k)).
    qd, dqd : (N, n) arrays
        Desired trajectory.
    w, tau, s, psi : (N, n) arrays
        Integral signal, torque (for the sampled run the torque held from
        t_k), s_i = b_i^T P_i e_i and psi_i.
    info : dict
        Integrator, tolerances, right-hand side evaluations (scipy), wall time.
    """

    name: str
    label: str
    law: Law
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    qm: np.ndarray
    dqm: np.ndarray
    qd: np.ndarray
    dqd: np.ndarray
    w: np.ndarray
    tau: np.ndarray
    s: np.ndarray
    psi: np.ndarray
    info: dict = field(default_factory=dict)

    @property
    def state(self):
        """(N, 3n) array [q, dq, w]."""
        return np.hstack([self.q, self.dq, self.w])



def _call_into(F, args, results):
    """Evaluate ``F`` through its buffer API, writing outputs in place.

    ``args`` and ``results`` map input / output names to float64 numpy
    arrays whose C-order memory is the column-major layout of the CasADi
    matrix (an (cols, rows) C array for a (rows, cols) matrix).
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
