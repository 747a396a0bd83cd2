"""What is measured on a run, per joint (docs/method.md s.6).

Each joint's metrics are one :class:`JointMetrics` (small frozen
dataclasses, plain floats); ``to_dict`` gives the JSON keys of
``dracon simulate --json``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dracon.verify.rho import boundary_layer

__all__ = ["ErrorStats", "BoxExcursion", "UltimateBoundCheck", "JointMetrics", "joint_metrics",
           "ultimate_bound", "CHATTER_PER_S", "ULTIMATE_BOUND_NOTE"]

CHATTER_PER_S = 20.0  # full-magnitude reversals of psi per second flagged as chattering
ULTIMATE_BOUND_NOTE = "docs/method.md s.6 bound for (3-5); presumes |eta_i| <= rho_i, not checked here"


def ultimate_bound(joint_gains, rho, delta):
    """Ultimate bound on ||e_i|| of (3-5) without w (docs/method.md s.6).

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
    return float(boundary_layer(joint_gains, rho, delta).ultimate_bound)


@dataclass(frozen=True)
class ErrorStats:
    """Max |e|, RMS (trapezoidal in time) and final value of one error signal."""

    max_abs: float
    rms: float
    final: float

    def to_dict(self):
        return {"max_abs": self.max_abs, "rms": self.rms, "final": self.final}


@dataclass(frozen=True)
class BoxExcursion:
    """How far and how long the plant leaves the joint's operating box (rad, rad/s)."""

    position: tuple
    velocity: tuple
    max_position_excursion: float
    max_velocity_excursion: float
    fraction_outside: float

    def to_dict(self):
        return {"position": list(self.position), "velocity": list(self.velocity),
                "max_position_excursion": self.max_position_excursion,
                "max_velocity_excursion": self.max_velocity_excursion,
                "fraction_outside": self.fraction_outside}


@dataclass(frozen=True)
class UltimateBoundCheck:
    """The docs/method.md s.6 bound on ||e|| against the run; ``holds_from`` None: not by t_end."""

    bound_norm_e: float
    max_norm_e: float
    holds_from: float | None
    note: str = ULTIMATE_BOUND_NOTE

    @property
    def holds(self):
        """bool: ||e|| is below the bound from some time on."""
        return self.holds_from is not None

    def to_dict(self):
        return {"bound_norm_e": self.bound_norm_e, "max_norm_e": self.max_norm_e,
                "holds_from": self.holds_from, "holds": self.holds, "note": self.note}


@dataclass(frozen=True)
class JointMetrics:
    """One joint's metrics of one run (errors: model or desired minus plant).

    Torque: ``peak_abs_torque`` is what reached the plant, ``peak_abs_demand``
    what the law asked for (equal without a limit or drive); ``torque_limit``
    the simulated plant's saturation (N m, None: none), ``effort_limit`` the
    robot's (URDF), ``time_saturated`` the time the plant's torque was
    clipped (s); ``demand_exceeds_limit`` the demand against the
    saturation, else against the effort limit (False when neither is known).
    """

    joint: str
    operating_box: BoxExcursion
    position_error_vs_model: ErrorStats
    velocity_error_vs_model: ErrorStats
    position_error_vs_desired: ErrorStats
    velocity_error_vs_desired: ErrorStats
    peak_abs_torque: float
    max_abs_s: float
    delta: float
    fraction_in_boundary_layer: float
    final_w: float
    psi_full_reversals_per_s: float
    chattering: bool
    velocity_sign_changes: int
    velocity_error_sign_changes: int
    ultimate_bound: UltimateBoundCheck
    peak_abs_demand: float
    torque_limit: float | None
    effort_limit: float | None
    time_saturated: float
    demand_exceeds_limit: bool

    def to_dict(self):
        """dict: the JSON keys of ``dracon simulate --json`` (in that order)."""
        out = {}
        for k in self.__dataclass_fields__:
            v = getattr(self, k)
            out[k] = v.to_dict() if hasattr(v, "to_dict") else v
        return out


def _trapz(y, t):
    # a diverged run (a rejected tune candidate) overflows to inf: that is its value, not a warning
    with np.errstate(over="ignore", invalid="ignore"):
        return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t))) if len(t) > 1 else 0.0


def _time_fraction(flag, t, span):
    """Fraction of [t_0, t_end] where ``flag`` (0 / 1 samples) is 1, trapezoidal."""
    return _trapz(flag.astype(float), t) / span if span > 0 else float(flag[0])


def _sign_changes(x, tol):
    """Number of sign changes of x, ignoring |x| <= tol."""
    sg = np.sign(np.where(np.abs(x) > tol, x, 0.0))
    sg = sg[sg != 0]
    return int(np.count_nonzero(sg[1:] != sg[:-1]))


def _full_reversals(psi, rho):
    """Sign changes of psi between samples where |psi| is at (99 % of) rho."""
    sat = np.sign(psi) * (np.abs(psi) >= 0.99 * rho)
    nz = sat[sat != 0]
    return int(np.count_nonzero(np.diff(nz) != 0))


def _stats(e, t, span):
    with np.errstate(over="ignore"):  # a diverged run's error squares to inf (its RMS is then inf)
        e2 = e**2
    rms = math.sqrt(_trapz(e2, t) / span) if span > 0 else float(abs(e[0]))
    return ErrorStats(float(np.max(np.abs(e))), rms, float(e[-1]))


def _box(q, dq, jd, t, span):
    # The design (rho, the matching condition) is only made for the operating box.
    pos_out = np.maximum(jd.position[0] - q, q - jd.position[1]).clip(0)
    vel_out = np.maximum(jd.velocity[0] - dq, dq - jd.velocity[1]).clip(0)
    return BoxExcursion(tuple(float(v) for v in jd.position), tuple(float(v) for v in jd.velocity),
                        float(pos_out.max()), float(vel_out.max()),
                        _time_fraction((pos_out > 0) | (vel_out > 0), t, span))


def _bound_check(norm_e, bound, t):
    above = np.nonzero(norm_e > bound)[0]
    if len(above) == 0:
        holds_from = float(t[0])
    elif above[-1] == len(t) - 1:
        holds_from = None
    else:
        holds_from = float(t[above[-1] + 1])
    return UltimateBoundCheck(bound, float(np.max(norm_e)), holds_from)


def _saturated_time(run, i, span):
    """Seconds joint i's torque is clipped: held samples x h (sampled), trapezoidal (continuous)."""
    if run.saturated is None:
        return 0.0
    flag = run.saturated[:, i]
    h = run.info.get("period")
    if h is not None:
        return float(np.count_nonzero(flag[:-1]) * h)  # the last sample's torque acts after t_end
    return _time_fraction(flag, run.t, span) * span if span > 0 else 0.0


def _torque(run, i, effort, span):
    demand = float(np.max(np.abs(run.demand[:, i])))
    lim = None if run.torque_limit is None else float(run.torque_limit[i])
    ref = lim if lim is not None else effort
    return {"peak_abs_demand": demand, "torque_limit": lim, "effort_limit": effort,
            "time_saturated": _saturated_time(run, i, span),
            "demand_exceeds_limit": bool(ref is not None and demand > ref)}


def _joint(run, i, g, jd, span, effort=None):
    t = run.t
    em_q, em_dq = run.qm[:, i] - run.q[:, i], run.dqm[:, i] - run.dq[:, i]
    ed_q, ed_dq = run.qd[:, i] - run.q[:, i], run.dqd[:, i] - run.dq[:, i]
    bound = ultimate_bound(g, jd.rho, jd.delta)
    # Chattering: reversals of psi at full magnitude, i.e. s crossing the
    # whole layer back and forth (RELIABILITY.md item 20). With a layer wider
    # than the sampling of s this stays 0.
    reversals = _full_reversals(run.psi[:, i], jd.rho) / span if span > 0 else 0.0
    return JointMetrics(
        joint=jd.name,
        operating_box=_box(run.q[:, i], run.dq[:, i], jd, t, span),
        position_error_vs_model=_stats(em_q, t, span),
        velocity_error_vs_model=_stats(em_dq, t, span),
        position_error_vs_desired=_stats(ed_q, t, span),
        velocity_error_vs_desired=_stats(ed_dq, t, span),
        peak_abs_torque=float(np.max(np.abs(run.tau[:, i]))),
        max_abs_s=float(np.max(np.abs(run.s[:, i]))),
        delta=float(jd.delta),
        fraction_in_boundary_layer=_time_fraction(np.abs(run.s[:, i]) <= jd.delta, t, span),
        final_w=float(run.w[-1, i]),
        psi_full_reversals_per_s=float(reversals),
        chattering=bool(span > 0 and reversals > CHATTER_PER_S),
        velocity_sign_changes=_sign_changes(run.dq[:, i], 1e-6),
        velocity_error_sign_changes=_sign_changes(em_dq, 1e-6),
        ultimate_bound=_bound_check(np.hypot(em_q, em_dq), bound, t),
        **_torque(run, i, effort, span),
    )


def joint_metrics(run, design_result):
    """Per-joint metrics of ``run``.

    Parameters
    ----------
    run : Run
    design_result : DesignResult

    Returns
    -------
    tuple of JointMetrics
        One per joint, in joint order.
    """
    span = float(run.t[-1] - run.t[0])
    d = design_result.design
    return tuple(_joint(run, i, g, jd, span, d.robot.joints[i].effort_limit)
                 for i, (g, jd) in enumerate(zip(design_result.joints, d.joints)))
