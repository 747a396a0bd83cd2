"""How the tuner scores a candidate: sampled data over the payload range, and the certificate.

For every candidate the tuner runs the sampled-data loop (3-13) at the
specification's period (:func:`dracon.simulate.run_sampled`) on the plant
at one corner of the payload x mass-scale range, the heaviest first (it
binds when any corner does), the other corners only for candidates that
survive; it measures the largest tracking
error |q_d - q| of each joint, the peak torque and chattering (the
simulate metrics). Beside it the certificate's closure check
(:func:`dracon.verify.closure.closure`) is exact and cheap, so every
candidate carries its verdict, certified ultimate bound and the largest
delta that would close the loop.

One design derivation serves every candidate: :class:`Evaluator` keeps the
base DesignResult's derived model, the perturbed plants (one derivation per
corner) and rho per reference model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from dracon.design.config import MAX_MAGNITUDE
from dracon.design.split import sup_norm_E
from dracon.errors import DraconError
from dracon.results import Result, jsonable
from dracon.simulate import Law, SimOptions, SimulationError, joint_metrics, run_law, run_sampled
from dracon.simulate.plant import perturbed_chain
from dracon.design.dynamics import derive
from dracon.verify.closure import closure
from dracon.verify.operating import operating_set
from dracon.verify.propose import rho_on_points

from .candidate import candidate_result

__all__ = ["TuneSpec", "CornerRun", "Evaluation", "Evaluator", "with_beta", "corners", "file_limits"]


@dataclass(frozen=True)
class TuneSpec:
    """What the tuned design must do.

    Attributes
    ----------
    tolerance : float
        Largest |q_d - q| allowed on every joint, rad.
    period : float
        Sampling period of the drive, s.
    torque_limit : tuple of float or None
        Per joint, N m (None: no absolute limit).
    torque_ratio : float or None
        A limit relative to the computed-torque baseline: at each corner
        every joint's peak demand must stay within ``torque_ratio`` times the
        baseline's peak on the same move (None: no such limit).
    payload : (float, float)
        Tip payload range, kg.
    mass_scale : (float, float)
        Range of the factor on every link mass.
    torque_baseline : {"corner", "nominal"}
        Which baseline ``torque_ratio`` multiplies: the baseline on the same
        plant as each corner ("corner"), or the nominal plant's at every
        corner ("nominal": one absolute limit per joint, the strict reading
        of "2x the computed-torque baseline's peak on the paper's move").
    """

    tolerance: float
    period: float
    torque_limit: tuple | None
    payload: tuple
    mass_scale: tuple
    torque_ratio: float | None = None
    torque_baseline: str = "corner"

    def to_dict(self):
        return jsonable({"tolerance": self.tolerance, "period": self.period,
                         "torque_limit": self.torque_limit, "torque_ratio": self.torque_ratio,
                         "torque_baseline": self.torque_baseline,
                         "payload": self.payload, "mass_scale": self.mass_scale})


def corners(spec):
    """The plant corners (payload, mass_scale), nominal first: tuple of (float, float).

    Nominal is the lightest payload at mass scale 1 (or the range's end
    nearest 1); the others are the range's corners.
    """
    ms = min(max(1.0, spec.mass_scale[0]), spec.mass_scale[1])
    out = [(float(spec.payload[0]), float(ms))]
    for p in spec.payload:
        for m in spec.mass_scale:
            c = (float(p), float(m))
            if c not in out:
                out.append(c)
    return tuple(out)


@dataclass(frozen=True, repr=False)
class CornerRun(Result):
    """One sampled-data run of a candidate at one plant corner.

    Attributes
    ----------
    payload, mass_scale : float
    integral : bool
        With the integral signal w (3-13), else (3-5).
    max_error : tuple of float
        Per joint, max |q_d - q|, rad (inf when diverged).
    peak_torque : tuple of float
        Per joint, max |u| the law demands, N m (inf when diverged).
    chattering : tuple of bool
        Per joint (the simulate metric: full-magnitude psi reversals).
    diverged : bool
    torque_limit : tuple of float or None
        The limit the run is held against at its corner, per joint.
    message : str
    """

    payload: float
    mass_scale: float
    integral: bool
    max_error: tuple
    peak_torque: tuple
    chattering: tuple
    diverged: bool
    torque_limit: tuple | None = None
    message: str = ""

    @property
    def torque_ratio(self):
        """max_j peak_j / limit_j (0 without a limit)."""
        if self.torque_limit is None:
            return 0.0
        return max(p / lim for p, lim in zip(self.peak_torque, self.torque_limit))

    def headline(self):
        return (f"payload {self.payload:g} kg, mass x {self.mass_scale:g}: max error "
                f"{max(self.max_error):.4g} rad, peak torque {max(self.peak_torque):.4g} N m")

    def to_dict(self):
        return jsonable({k: getattr(self, k) for k in self.__dataclass_fields__})


@dataclass(frozen=True, repr=False)
class Evaluation(Result):
    """A candidate with what is known about it.

    Attributes
    ----------
    knobs : Knobs
    stage : str
        The search stage that proposed it.
    rho, delta, alpha : tuple of float
        Per joint, as the candidate's design has them.
    runs : tuple of CornerRun
        The corners simulated so far: the screening corner alone, then
        (complete) every corner in :func:`corners` order, nominal first.
    complete : bool
        Every corner of the specification simulated.
    closure : str
        The closure check's verdict ("pass", "fail", "undecided").
    ultimate_bound : tuple of float
        Per joint, certified upper bound of the s.6 ultimate bound on ||e_i||.
    delta_max : tuple
        Per joint, the largest delta closing the loop at this rho (None: none).
    """

    knobs: object
    stage: str
    rho: tuple
    delta: tuple
    alpha: tuple
    runs: tuple
    complete: bool
    closure: str
    ultimate_bound: tuple
    delta_max: tuple

    @property
    def max_error(self):
        """Per joint, the largest max |q_d - q| over the runs: tuple of float."""
        return tuple(max(r.max_error[i] for r in self.runs) for i in range(len(self.rho)))

    @property
    def peak_torque(self):
        """Per joint, the largest peak |tau| over the runs: tuple of float."""
        return tuple(max(r.peak_torque[i] for r in self.runs) for i in range(len(self.rho)))

    @property
    def worst_error(self):
        return max(self.max_error)

    @property
    def chattering(self):
        return any(any(r.chattering) for r in self.runs)

    @property
    def diverged(self):
        return any(r.diverged for r in self.runs)

    def ratios(self, spec):
        """(error ratio, torque ratio): worst error / tolerance, max over runs and joints of peak / limit."""
        return self.worst_error / spec.tolerance, max(r.torque_ratio for r in self.runs)

    def score(self, spec):
        """The search's objective (smaller is better): the larger ratio; diverged or chattering rank last."""
        err, tq = self.ratios(spec)
        s = max(err, tq)
        if self.diverged:
            return math.inf
        return s + 1e6 if self.chattering else s

    def meets(self, spec):
        """bool: simulated at every corner and within every limit."""
        err, tq = self.ratios(spec)
        return self.complete and not self.diverged and not self.chattering and err <= 1.0 and tq <= 1.0

    def headline(self):
        return (f"w = {[round(x, 4) for x in self.knobs.w]}: worst error {self.worst_error:.4g} rad, "
                f"peak torque {[round(x, 1) for x in self.peak_torque]} N m")

    def to_dict(self):
        return jsonable({
            "knobs": self.knobs.to_dict(), "stage": self.stage, "rho": self.rho, "delta": self.delta,
            "alpha": self.alpha, "complete": self.complete, "max_error": self.max_error,
            "worst_error": self.worst_error, "peak_torque": self.peak_torque,
            "chattering": self.chattering, "diverged": self.diverged, "closure": self.closure,
            "ultimate_bound": self.ultimate_bound, "delta_max": self.delta_max,
            "runs": [r.to_dict() for r in self.runs]})


def with_beta(base, beta):
    """``base`` with beta replaced and its matching value recomputed (one sup over the box)."""
    d = base.design
    q_lo, q_hi = d.q_box
    beta = np.asarray(beta, float)
    return replace(base, beta=beta.copy(), design=replace(d, beta=beta.copy()),
                   matching=sup_norm_E(base.dynamics, beta, q_lo, q_hi))


def file_limits(dr):
    """The values of a candidate's design a design file could not hold, as ``"joints[i].key = value"``.

    The knobs set each joint's reference model, Q, rho, delta and alpha; a design file holds only
    finite numbers of magnitude at most :data:`dracon.design.config.MAX_MAGNITUDE`, rho, delta and
    alpha > 0. alpha = integral w^3 / (beta^2 p12) (:func:`dracon.tune.candidate.integral_alpha`)
    passes that limit at high bandwidths and small beta (the paper's arm, w near 400 rad/s).

    Parameters
    ----------
    dr : DesignResult

    Returns
    -------
    list of str
        Empty when every value fits.
    """
    out = []
    for i, j in enumerate(dr.design.joints):
        ref = j.reference
        values = [("rho", j.rho, True), ("delta", j.delta, True), ("alpha", j.alpha, True),
                  ("reference.a1", ref.a1, False), ("reference.a2", ref.a2, False),
                  ("reference.beta_m", ref.beta_m, False)]
        values += [(f"Q[{a}][{b}]", j.Q[a][b], False) for a in range(2) for b in range(2)]
        for key, x, positive in values:
            x = float(x)
            if not (math.isfinite(x) and abs(x) <= MAX_MAGNITUDE and (x > 0 or not positive)):
                out.append(f"joints[{i}].{key} = {x:.6g}")
    return out


class Evaluator:
    """Simulates and checks candidates, sharing one design derivation.

    Parameters
    ----------
    base : DesignResult
        Already at the search's beta (:func:`with_beta`).
    spec : TuneSpec
    margin : float
        Of the pointwise form's rho (as the design helper's).
    """

    def __init__(self, base, spec, margin=0.05):
        self.base = base
        self.spec = spec
        self.margin = margin
        self.corners = corners(spec)
        self._plants = {}
        self._rho = {}
        # knobs key -> the first value beyond a design file's limits (those candidates are left out)
        self.unwritable = {}
        self._sim = dict(base.design.simulate)
        for k in ("payload", "mass_scale", "period", "baselines"):
            self._sim.pop(k, None)
        self.baseline = {c: self.baseline_peak(c) for c in self.corners}

    def plant(self, corner):
        """Dynamics of the plant at ``corner`` (derived once)."""
        if corner not in self._plants:
            p, m = corner
            if p == 0.0 and m == 1.0:
                self._plants[corner] = self.base.dynamics
            else:
                self._plants[corner] = derive(perturbed_chain(self.base.dynamics.chain, p, m))
        return self._plants[corner]

    def options(self, corner):
        return SimOptions(**self._sim, payload=corner[0], mass_scale=corner[1], period=self.spec.period,
                          baselines=False, check=False)

    def rho(self, knobs):
        """(n,) array: rho of the pointwise form on sampled points for this reference (cached), or None."""
        key = (knobs.w, knobs.zeta)
        if key not in self._rho:
            probe = candidate_result(self.base, self.base.beta, knobs, np.ones(len(knobs.w)))
            self._rho[key] = rho_on_points(probe, operating_set(probe.design), self.base.beta, self.margin)
        return self._rho[key]

    def result(self, knobs, rho=None):
        """DesignResult of ``knobs`` (rho from :meth:`rho` unless given), or None without a finite rho
        or when a value of the design could not be written to a design file (see :func:`file_limits`;
        counted in :attr:`unwritable`)."""
        rho = self.rho(knobs) if rho is None else rho
        if rho is None:
            return None
        dr = candidate_result(self.base, self.base.beta, knobs, rho)
        over = file_limits(dr)
        if over:
            self.unwritable[knobs.key()] = over[0]
            return None
        return dr

    def limit(self, corner):
        """Per joint torque limit at ``corner`` (the tighter of the absolute and relative ones), or None."""
        lims = []
        if self.spec.torque_limit is not None:
            lims.append(np.asarray(self.spec.torque_limit, float))
        if self.spec.torque_ratio is not None:
            at = self.corners[0] if self.spec.torque_baseline == "nominal" else corner
            lims.append(self.spec.torque_ratio * np.asarray(self.baseline[at]))
        return tuple(float(x) for x in np.min(lims, axis=0)) if lims else None

    def drive(self, corner, exact_velocity=False):
        """DriveModel of the runs at ``corner``: the design's, saturating at the limit there.

        ``exact_velocity`` replaces its velocity estimate by the true
        velocity (same encoder, delay and limits): the noise-free counterpart.
        """
        d = self.base.design.drive
        if exact_velocity:
            d = replace(d, velocity="exact", velocity_time_constant=None)
        lim = self.limit(corner)
        return d if lim is None else replace(d, torque_limit=lim)

    def run(self, dr, corner, integral=True, exact_velocity=False):
        """CornerRun of DesignResult ``dr`` at ``corner`` (``exact_velocity``: see :meth:`drive`)."""
        r = sampled_run(dr, self.options(corner), self.plant(corner), corner, integral,
                        self.drive(corner, exact_velocity))
        return replace(r, torque_limit=self.limit(corner))

    @property
    def screen(self):
        """Index of the corner a candidate is first simulated at: the heaviest (largest payload, then mass).

        Its gravity sag and torque are the largest, so it is the corner
        that binds when any does; the nominal one has margin to spare.
        """
        return max(range(len(self.corners)), key=lambda i: (self.corners[i][0], self.corners[i][1], -i))

    def evaluate(self, knobs, stage, dr=None):
        """Evaluation of ``knobs`` at the screening corner (None without a finite rho)."""
        dr = self.result(knobs) if dr is None else dr
        if dr is None:
            return None
        cl = closure(dr)
        jd = dr.design.joints
        return Evaluation(knobs, stage, tuple(j.rho for j in jd), tuple(j.delta for j in jd),
                          tuple(j.alpha for j in jd), (self.run(dr, self.corners[self.screen]),),
                          len(self.corners) == 1, cl.verdict,
                          tuple(j.ultimate_bound for j in cl.joints), tuple(j.delta_max for j in cl.joints))

    def complete(self, ev):
        """``ev`` with every corner simulated, runs in corner order (stops at the first diverged one)."""
        if ev.complete:
            return ev
        dr = self.result(ev.knobs, np.asarray(ev.rho))
        done = {(r.payload, r.mass_scale): r for r in ev.runs}
        runs = []
        for c in self.corners:
            runs.append(done[c] if c in done else self.run(dr, c))
            if runs[-1].diverged:
                break
        return replace(ev, runs=tuple(runs), complete=True)

    def baseline_peak(self, corner):
        """Per joint, the computed-torque baseline's peak |tau| at ``corner``, N m (continuous run, no limit)."""
        c = corner
        run = run_law(self.base, Law("computed_torque"), self.options(c), plant=self.plant(c))
        return tuple(float(x) for x in np.max(np.abs(run.tau), axis=0))


def sampled_run(dr, opts, plant, corner, integral=True, drive=None):
    """The one place the tuner runs the sampled-data loop: a CornerRun.

    Parameters
    ----------
    dr : DesignResult
    opts : SimOptions
    plant : Dynamics
    corner : (float, float)
        (payload, mass_scale) of ``plant``.
    integral : bool
    drive : DriveModel, optional
        Default: the design's ``[drive]``.

    Returns
    -------
    CornerRun
        ``peak_torque`` is the law's demand (what a limit is held against).
    """
    n = dr.design.n
    try:
        run = run_sampled(dr, opts.period, opts, plant=plant, integral=integral, drive=drive)
    except (SimulationError, DraconError) as exc:
        inf = (math.inf,) * n
        return CornerRun(corner[0], corner[1], integral, inf, inf, (False,) * n, True, str(exc))
    m = joint_metrics(run, dr)
    return CornerRun(corner[0], corner[1], integral,
                     tuple(x.position_error_vs_desired.max_abs for x in m),
                     tuple(x.peak_abs_demand for x in m), tuple(x.chattering for x in m), False)
