"""Closed-loop simulation of a design (docs/method.md s.3, s.4, s.6): the whole stage.

The derived plant M(q) q'' + c + g = tau is closed with

- the robust law (3-5): u_i = K_xi x_i + K_bi r_i + psi_i,
- the same law with the integral signal (3-13), (3-15): + w_i, w_i' = alpha_i s_i,
- a sampled-data version of (3-13): the controller runs every h seconds,
  holds tau (zero-order hold), and updates w_{k+1} = w_k + h alpha_i s_i,k,
- two baselines on the same plant and trajectory: decentralized PD with the
  same K_x and K_b feedforward (no psi, no w), and computed torque with the
  design's (nominal) model and the reference poles (Kp = -a_m1, Kd = -a_m2).

The law is the design's Function (:mod:`dracon.design.law`); joint i's law
reads only joint i's signals; tau = u (the paper's T_i = u_i).

Time and the trajectory. The reference input r_i comes from the desired
trajectory, r_i = (q_di'' - a_mi2 q_di' - a_mi1 q_di) / beta_mi, and the
reference model state x_m is integrated alongside the plant from
x_m(0) = x_d(0), so x_m = x_d up to the integrator's error (reported as a
check). A trapezoid's acceleration jumps at the ramp ends, so the span is cut
at every breakpoint of every joint's trajectory (its PPoly) and cvodes is
restarted on each segment. After its duration a trajectory holds its final
position: t_end past the duration is allowed and simulates settling.

The simulated plant may differ from the design's (payload at the tip,
scaled link masses); the controller always keeps the nominal design, and the
computed-torque baseline keeps the nominal model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .claims import response_claims
from .closed_loop import ClosedLoop, run_law
from .metrics import joint_metrics
from .options import SimOptions
from .plant import COULOMB_LAW, simulated_plant
from .result import SimulationResult
from .run import Law
from .sampled import run_sampled

__all__ = ["simulate", "SimulationChecks", "ToleranceCheck", "RunDifference", "TIGHT_RTOL", "TIGHT_ATOL"]

# Tolerances of the tighter cross-check run.
TIGHT_RTOL, TIGHT_ATOL = 1e-12, 1e-13


@dataclass(frozen=True)
class RunDifference:
    """Largest |difference| of one run to its re-run at the tight tolerances."""

    q: float
    dq: float
    w: float
    tau: float

    def to_dict(self):
        return {"q": self.q, "dq": self.dq, "w": self.w, "tau": self.tau}


@dataclass(frozen=True)
class ToleranceCheck:
    """The adaptive runs against re-runs at rtol 1e-12, atol 1e-13.

    Attributes
    ----------
    rtol, atol, tight_rtol, tight_atol : float
    max_abs_diff : float
        Over q and dq of every re-run run.
    per_run : dict of str to RunDifference
    """

    rtol: float
    atol: float
    tight_rtol: float
    tight_atol: float
    max_abs_diff: float
    per_run: dict

    def to_dict(self):
        return {"rtol": self.rtol, "atol": self.atol, "tight_rtol": self.tight_rtol,
                "tight_atol": self.tight_atol, "max_abs_diff": self.max_abs_diff,
                "per_run": {k: v.to_dict() for k, v in self.per_run.items()}}


@dataclass(frozen=True)
class SimulationChecks:
    """What checks the simulation itself, and the source's claims.

    Attributes
    ----------
    reference_model_max_abs_diff : float
        max |x_m - x_d| over every run (x_m is integrated from x_d(0)).
    tolerance : ToleranceCheck or None
        None when not asked (``SimOptions.check`` false).
    claims : tuple of ClaimCheck
    """

    reference_model_max_abs_diff: float
    tolerance: ToleranceCheck | None
    claims: tuple

    def to_dict(self):
        out = {"reference_model_max_abs_diff": self.reference_model_max_abs_diff}
        if self.tolerance is not None:
            out["tolerance"] = self.tolerance.to_dict()
        out["claims"] = [c.to_dict() for c in self.claims]
        return out


def _runs(dr, opts, plant, loop):
    runs = {
        "adaptive": run_law(dr, Law("decentralized", True, False), opts, plant=plant, loop=loop,
                            name="adaptive", label="(3-5): K_x x + K_b r + psi"),
        "adaptive_integral": run_law(dr, Law("decentralized", True, True), opts, plant=plant, loop=loop,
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
    return runs


def _max_abs(a):
    return float(np.max(np.abs(a)))


def _tolerance_check(dr, opts, runs, loop):
    """Both adaptive runs again at rtol 1e-12, atol 1e-13: the largest differences."""
    diffs = {}
    for name in ("adaptive", "adaptive_integral"):
        r = runs[name]
        tight = run_law(dr, r.law, opts, loop=loop, rtol=TIGHT_RTOL, atol=TIGHT_ATOL)
        diffs[name] = RunDifference(_max_abs(tight.q - r.q), _max_abs(tight.dq - r.dq),
                                    _max_abs(tight.w - r.w), _max_abs(tight.tau - r.tau))
    return ToleranceCheck(float(opts.rtol), float(opts.atol), TIGHT_RTOL, TIGHT_ATOL,
                          max(max(v.q, v.dq) for v in diffs.values()), diffs)


def _plant_info(opts, n, chain):
    scale = opts.vector("mass_scale", n).tolist()
    nominal = opts.payload == 0.0 and all(s == 1.0 for s in scale)
    coulomb = any(j.drive.coulomb != 0 for j in chain.joints)
    return {
        "nominal": nominal,
        "payload_kg": opts.payload,
        "mass_scale": scale,
        "description": ("the design's model" if nominal else
                        f"link masses x {scale}, {opts.payload:g} kg payload at the tip"),
        "controller": "nominal design (gains, and the model of the computed-torque baseline)",
        "coulomb_regularization": ({"law": COULOMB_LAW, "eps": float(opts.coulomb_eps)} if coulomb else None),
    }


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
    plant = simulated_plant(dr, opts)
    # One loop (and its cached integrators) serves (3-5) and (3-13) and their check.
    loop = ClosedLoop(dr, plant, "decentralized", psi=True, torque_limit=d.drive.limits(d.robot))
    runs = _runs(dr, opts, plant, loop)
    # x_m is integrated from x_d(0): it must equal x_d up to the integrator's error.
    ref_diff = max(max(_max_abs(r.qm - r.qd), _max_abs(r.dqm - r.dqd)) for r in runs.values())
    tolerance = _tolerance_check(dr, opts, runs, loop) if opts.check else None
    metrics = {name: joint_metrics(r, dr) for name, r in runs.items()}
    checks = SimulationChecks(ref_diff, tolerance, response_claims(d, metrics))
    return SimulationResult(d.name, dr, opts, runs, metrics, checks,
                            _plant_info(opts, d.n, dr.dynamics.chain))
