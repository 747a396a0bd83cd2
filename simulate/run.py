"""A control law of the closed loop (:class:`Law`) and one simulated run (:class:`Run`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dracon.errors import DesignError

__all__ = ["Law", "Run", "LAW_KINDS"]

LAW_KINDS = ("decentralized", "pd", "computed_torque", "zero")


@dataclass(frozen=True)
class Law:
    """A control law of the closed loop.

    Parameters
    ----------
    kind : {"decentralized", "pd", "computed_torque", "zero"}
        ``decentralized`` is (3-5) / (3-13), evaluated by the design's law
        Function (:func:`dracon.design.law.arm_law`); ``pd`` is the PD
        baseline tau_i = kp_i (q_di - q_i) + kd_i (dq_di - dq_i) + ff_i with
        kp_i = -K_xi1, kd_i = -K_xi2, ff_i = K_bi r_i + K_xi x_di (written
        independently of (3-5), equal to it with psi and w off);
        ``computed_torque`` is tau = M(q) (q_d'' + Kd e' + Kp e) + c + g with
        the nominal model; ``zero`` is tau = 0.
    psi : bool
        Use the robust term psi (decentralized only).
    integral : bool
        Use the integral signal w (decentralized only; off, w is held at 0).
    """

    kind: str = "decentralized"
    psi: bool = True
    integral: bool = False

    def __post_init__(self):
        if self.kind not in LAW_KINDS:
            raise DesignError([f"simulate.law: unknown kind {self.kind!r}"])

    def to_dict(self):
        """dict: kind, psi, integral."""
        return {"kind": self.kind, "psi": self.psi, "integral": self.integral}


@dataclass(frozen=True, repr=False)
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
    tau_demand : (N, n) array or None
        The law's torque before the drive (delay, rate limit, saturation);
        None: equal to ``tau``.
    saturated : (N, n) bool array or None
        Where the torque reaching the plant is clipped at its limit; None:
        no torque limit.
    torque_limit : (n,) array or None
        N m.
    q_meas, dq_meas : (N, n) arrays or None
        What the controller read (sampled run with a drive model); None:
        the true q, dq.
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
    tau_demand: np.ndarray | None = None
    saturated: np.ndarray | None = None
    torque_limit: np.ndarray | None = None
    q_meas: np.ndarray | None = None
    dq_meas: np.ndarray | None = None

    @property
    def demand(self):
        """(N, n) array: the law's torque before the drive (``tau`` when not recorded)."""
        return self.tau if self.tau_demand is None else self.tau_demand

    @property
    def state(self):
        """(N, 3n) array [q, dq, w]."""
        return np.hstack([self.q, self.dq, self.w])

    def __repr__(self):
        n = self.q.shape[1] if self.q.ndim == 2 else 0
        span = f"{float(self.t[0]):g} .. {float(self.t[-1]):g} s" if len(self.t) else "empty"
        return f"<Run {self.name}: {n} joints, {len(self.t)} samples, {span}>"
