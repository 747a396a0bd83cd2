"""``dracon tune``: the whole stage, from a design and a specification to a TuneResult."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from dracon.design.law import W0_HOLDING
from dracon.errors import DesignError
from dracon.verify.closure import closure
from dracon.verify.operating import operating_set
from dracon.verify.propose import propose

from .candidate import Knobs
from .evaluate import Evaluator, with_beta
from .result import Finding, TuneResult, pareto
from .search import EXPLORE, POLISH_EVALS, RIDGE_EVALS, search
from .writer import write_design

__all__ = ["tune", "certify", "CERTIFY_SECONDS", "MAX_EXPLORE", "tune_problems", "write_tuned", "torque_key",
           "with_w0", "w0_problems"]

# The largest explore, polish or ridge stage accepted (20 to 40 minutes of CPU on the paper's arm at 1 kHz).
MAX_EXPLORE = 5000
# Wall-clock cap on verify's certification of the chosen design, s: a cap, not
# the budget (verify's work count is, so the verdicts do not depend on the
# machine's load); the paper's arm needs about 8 s of CPU.
CERTIFY_SECONDS = 120.0


def certify(design_result, seconds=CERTIFY_SECONDS):
    """The one place the tuner calls ``verify``: the chosen design's checks.

    Parameters
    ----------
    design_result : DesignResult
    seconds : float
        Certification budget.

    Returns
    -------
    dict
        ``passed`` and each check's ``name``, ``verdict``, ``lower``, ``upper``.
    """
    from dracon.verify.checks import verify

    res = verify(design_result, gap=0.01, max_seconds=seconds)
    return {"passed": bool(res.passed),
            "checks": [{"name": c.name, "verdict": c.verdict, "lower": c.lower, "upper": c.upper}
                       for c in res.checks]}


def _sig(x, digits):
    return float(f"{x:.{digits}g}")


def _rounded(knobs):
    """Knobs a person would write: 3 significant digits (2 moved the paper's arm's score by ~1 %)."""
    return Knobs(tuple(_sig(x, 3) for x in knobs.w), tuple(_sig(x, 3) for x in knobs.zeta),
                 tuple(_sig(x, 3) for x in knobs.layer), tuple(_sig(x, 3) for x in knobs.integral))


# Complete candidates re-simulated with their knobs rounded; the best of them is chosen.
FINALISTS = 3


def _rounded_best(ev, evals, chosen, spec):
    """The candidate to finish: the best of the top FINALISTS complete ones once their knobs are rounded.

    With finite-difference velocity the peak demand moves by a few percent
    between neighbouring knobs (the quantization pattern shifts), so the
    rounded search winner need not stay the best, or within the limit: when
    no rounded finalist meets the specification but an unrounded one does,
    that one is kept as it is (its file then carries the knobs' full digits);
    so is one that scores better when no rounded finalist meets it (the
    closest design is then the closest found).
    """
    top = sorted((e for e in evals if e.complete), key=lambda e: e.score(spec))[:FINALISTS] or [chosen]
    best = None
    for e in top:
        r = ev.evaluate(_rounded(e.knobs), "final")
        if r is None:
            continue
        r = ev.complete(r)
        if best is None or r.score(spec) < best.score(spec):
            best = r
    if best is None or (not best.meets(spec) and (top[0].meets(spec) or top[0].score(spec) < best.score(spec))):
        return top[0]
    return best


def _final(ev, chosen, margin, progress):
    """The candidate ``chosen`` with rho by point exchange at the search's beta, re-simulated."""
    probe = ev.result(chosen.knobs)
    prop = propose(probe, operating_set(probe.design), margin=margin, beta=ev.base.beta, progress=progress)
    if not prop.feasible:
        return chosen, probe, prop.message
    rho = np.array([_sig_up(r, 4) for r in prop.rho])
    dr = ev.result(chosen.knobs, rho)
    if dr is None:  # that rho is beyond what a design file holds (file_limits): the search's rho stays
        return chosen, probe, f"{prop.message}; its rho {rho.tolist()} is beyond what a design file holds"
    fin = ev.complete(ev.evaluate(chosen.knobs, "final", dr))
    return fin, dr, prop.message


def _sig_up(x, digits):
    """x rounded up to ``digits`` significant digits (rho: up keeps it a bound)."""
    e = math.floor(math.log10(abs(x))) - digits + 1
    return float(f"{math.ceil(x / 10**e) * 10**e:.{digits}g}")


def _closing_run(ev, dr):
    """Sampled run at the nominal corner with each delta at its closure's largest closing delta."""
    cl = closure(dr)
    if any(j.delta_max is None for j in cl.joints):
        return None
    joints = tuple(replace(jd, delta=j.delta_max) for jd, j in zip(dr.design.joints, cl.joints))
    closed = replace(dr, design=replace(dr.design, joints=joints))
    return ev.run(closed, ev.corners[0])


def _binding(e, spec):
    """Text: which constraint binds for evaluation ``e``."""
    err, tq = e.ratios(spec)
    if e.diverged:
        return "the sampled-data loop diverges"
    out = []
    if err > 1:
        j = int(np.argmax(e.max_error))
        out.append(f"tracking: worst error {e.worst_error:.4g} rad (joint {j + 1}) > tolerance {spec.tolerance:g} rad")
    if tq > 1:
        r = max(e.runs, key=lambda x: x.torque_ratio)
        j = int(np.argmax([p / lim for p, lim in zip(r.peak_torque, r.torque_limit)]))
        out.append(f"torque: joint {j + 1} demands {r.peak_torque[j]:.4g} N m > limit {r.torque_limit[j]:.4g} N m "
                   f"(payload {r.payload:g} kg, mass x {r.mass_scale:g})")
    if e.chattering:
        out.append("chattering: psi reverses at full magnitude")
    return "; ".join(out) or "none"


def _message(met, chosen, evals, spec):
    if chosen is None:
        return ("the specification cannot be met: no candidate has a finite rho by the pointwise form at "
                "the helper's beta")
    if met:
        err, tq = chosen.ratios(spec)
        tail = f", peak torque {tq:.0%} of the limit" if tq > 0 else ""
        return (f"met at every corner: worst error {chosen.worst_error:.4g} rad "
                f"({err:.0%} of the tolerance){tail}, no chattering")
    ok_torque = [e for e in evals if e.complete and not e.diverged and not e.chattering
                 and e.ratios(spec)[1] <= 1]
    best = min(ok_torque, key=lambda e: e.worst_error, default=None)
    within = (f"the least worst-case error of a candidate within the torque limit and without chattering: "
              f"{best.worst_error:.4g} rad (w = {[round(x, 4) for x in best.knobs.w]})" if best is not None else
              "no candidate simulated at every corner stays within the torque limit without chattering")
    return (f"the specification cannot be met by any candidate tried; binding for the closest: "
            f"{_binding(chosen, spec)}; the closest design reaches {chosen.worst_error:.4g} rad with peak "
            f"torque demand {[round(p, 1) for p in chosen.peak_torque]} N m; {within}")


def _unwritable_note(ev):
    """What the search left out because a design file could not hold the candidate's values ("" if none)."""
    if not ev.unwritable:
        return ""
    first = next(iter(ev.unwritable.values()))
    return (f"; {len(ev.unwritable)} candidate(s) left out: a value of their design is beyond what a design "
            f"file holds (finite, magnitude <= 1e12; rho, delta, alpha > 0), first {first}")


def _velocity_noise(ev, dr, fin):
    """Finding: the chosen design at its binding corner with the drive's velocity estimate and with the true one.

    A finite difference of an encoder reading errs by up to one count per
    sample (q / h rad/s), which the law's velocity gain turns into torque
    demand; the run with the exact velocity (same encoder, delay, limits)
    separates that noise from the demand the move itself needs. None for a
    drive that reads the exact velocity.
    """
    drive = ev.base.design.drive
    if drive.velocity == "exact" or fin is None or not fin.runs:
        return None
    run = max(fin.runs, key=lambda r: (r.torque_ratio, max(r.max_error)))
    corner = (run.payload, run.mass_scale)
    clean = ev.run(dr, corner, exact_velocity=True)
    if clean.diverged or run.diverged:
        return None
    gain = [(1.0 + k) * 2.0 * z * w / b for k, z, w, b in zip(fin.knobs.layer, fin.knobs.zeta, fin.knobs.w, ev.base.beta)]
    q = drive.quantum(len(gain))
    count = "" if q is None else (f"; one encoder count per sample is {float(q[0]) / ev.spec.period:.3g} rad/s, "
                                  f"the law's velocity gains (1 + layer) 2 zeta w / beta are "
                                  f"{[float(f'{g:.3g}') for g in gain]} N m s/rad")
    lo, hi = _jitter(ev, fin, corner)
    return Finding(
        "velocity-noise",
        f"at the binding corner (payload {run.payload:g} kg, mass x {run.mass_scale:g}) the chosen design demands "
        f"{[round(x, 1) for x in run.peak_torque]} N m with the drive's {drive.velocity} velocity and "
        f"{[round(x, 1) for x in clean.peak_torque]} N m with the exact velocity (same encoder, delay and limits), "
        f"max error {max(run.max_error):.4g} vs {max(clean.max_error):.4g} rad{count}; with its knobs moved by "
        f"{JITTER:g} (relative, {JITTER_RUNS} seeded draws) the peak demand ranges over "
        f"{[round(x, 1) for x in lo]} .. {[round(x, 1) for x in hi]} N m (the encoder counts fall differently: "
        f"a peak at one set of gains is one draw of that spread)")


# Relative size and count of the knob changes by which the velocity-noise finding shows the spread of the
# peak demand (1e-4 moves the error by about 1e-4 and, with finite-difference velocity on the paper's arm,
# the peak by up to 5 %).
JITTER = 1e-4
JITTER_RUNS = 4


def _jitter(ev, fin, corner):
    """Per joint, the least and largest peak demand at ``corner`` over the chosen knobs and JITTER_RUNS moves of them."""
    rng = np.random.default_rng(0)
    k, peaks = fin.knobs, [fin.runs[[(r.payload, r.mass_scale) for r in fin.runs].index(corner)].peak_torque]
    for _ in range(JITTER_RUNS):
        moved = k.scaled(**{f: tuple(1.0 + JITTER * rng.uniform(-1.0, 1.0, k.n)) for f in ("w", "zeta", "layer",
                                                                                          "integral")})
        r = ev.run(ev.result(moved, np.asarray(fin.rho)), corner)
        if not r.diverged:
            peaks.append(r.peak_torque)
    return tuple(np.min(peaks, axis=0).tolist()), tuple(np.max(peaks, axis=0).tolist())


def _findings(evals, fin, closing):
    """The certificate's finding about the method (with numbers)."""
    out = []
    closes = [e for e in evals if e.closure == "pass"]
    ub = [max(e.ultimate_bound) for e in evals]
    k = int(np.argmin(ub))
    e = evals[k]
    if closes:
        out.append(Finding("closure-passes", f"{len(closes)} of {len(evals)} candidates close the loop"))
    else:
        out.append(Finding(
            "closure-never-passes",
            f"no candidate of the search closes the loop (closure check: the certified invariant set "
            f"leaves the operating box); the smallest certified ultimate bound reached is "
            f"{ub[k]:.4g} (max over joints of ||e_i||) at w = {[round(x, 4) for x in e.knobs.w]}, whose "
            f"largest closing deltas are {[None if d is None else float(f'{d:.3g}') for d in e.delta_max]} "
            f"against its delta {[float(f'{d:.3g}') for d in e.delta]}"))
    if closing is not None and fin is not None:
        d = [float(f"{x:.3g}") for x in fin.delta_max]
        what = (f"diverges ({closing.message})" if closing.diverged else
                f"max error {max(closing.max_error):.4g} rad, peak torque "
                f"{[round(x, 1) for x in closing.peak_torque]} N m, chattering {any(closing.chattering)}")
        out.append(Finding(
            "closing-delta-sampled",
            f"with the chosen design's delta set to its largest closing delta {d} (rho "
            f"{[float(f'{r:.4g}') for r in fin.rho]}), the sampled-data loop at the nominal corner {what}: "
            f"a finding about the method: the certificate's rho bounds eta over the whole box, so it "
            f"grows as w^2 / beta, and its boundary layer must then shrink below what a sampled drive "
            f"can resolve"))
    return tuple(out)


def tune(result, spec, *, margin=0.05, progress=None, certify_seconds=CERTIFY_SECONDS, explore=EXPLORE,
         polish=POLISH_EVALS, ridge=RIDGE_EVALS):
    """Search a design meeting ``spec`` (module :mod:`dracon.tune.search`).

    Parameters
    ----------
    result : DesignResult
        The arm, trajectory, boxes and the starting reference models.
    spec : TuneSpec
    margin : float
        Of the pointwise form's rho, as ``dracon propose --margin``.
    progress : callable(str), optional
    certify_seconds : float or None
        Budget of ``verify`` on the chosen design (None: not run).
    explore, polish, ridge : int
        Candidates of the search's explore stage and trials of its polish
        and ridge stages (:func:`dracon.tune.search.search`).

    Returns
    -------
    TuneResult
    """
    t0 = time.perf_counter()
    # One start of the helper's beta search (its other four agree on the paper's arm and cost 4x).
    prop = propose(result, operating_set(result.design), margin=margin, progress=progress, starts=1)
    # 4 significant digits, as a person writes it (rho follows it in the LP and the exchange).
    beta = np.array([_sig(b, 4) for b in prop.beta])
    ev = Evaluator(with_beta(result, beta), spec, margin)
    base_peak = tuple(ev.baseline.values())
    evals, chosen = search(ev, spec, progress, explore, polish, ridge)
    fin, dr, note, off, closing, cert = None, None, prop.message, (), None, {}
    if chosen is not None:
        fin, dr, note = _final(ev, _rounded_best(ev, evals, chosen, spec), margin, progress)
        off = tuple(ev.run(dr, c, integral=False) for c in ev.corners)
        closing = _closing_run(ev, dr)
        cert = {"closure": closure(dr).to_dict(), "rho": note}
        cert["verify"] = (certify(dr, certify_seconds) if certify_seconds else
                          {"passed": None, "checks": [], "note": "not run (certify_seconds None)"})
    met = fin is not None and fin.meets(spec)
    evals = tuple(evals)
    comp = [i for i, e in enumerate(evals) if e.complete and math.isfinite(e.worst_error)]
    front = tuple(comp[i] for i in pareto([(evals[j].worst_error, torque_key(evals[j], spec)) for j in comp]))
    front_b = tuple(comp[i] for i in pareto([(evals[j].worst_error, max(evals[j].ultimate_bound)) for j in comp]))
    found = _findings(evals, fin, closing) if evals else ()
    noise = _velocity_noise(ev, dr, fin) if dr is not None else None
    return TuneResult(result.design.name, spec, met, fin, dr, np.asarray(beta), base_peak, off, closing, cert,
                      evals, front, front_b, found + ((noise,) if noise is not None else ()),
                      _message(met, fin, evals, spec) + ("" if fin is not None else f"; design helper: {prop.message}")
                      + _unwritable_note(ev),
                      time.perf_counter() - t0, search={"explore": int(explore), "polish": int(polish),
                                                              "ridge": int(ridge)})


def torque_key(e, spec):
    """The torque coordinate of the trade-off: peak demand over the limit (max over joints and corners).

    Joints have limits of different sizes (the paper's arm: 7.6 and 2.8 kN m
    under 2x the nominal baseline), so N m would hide the elbow; without
    any limit, the peak demand in N m (max over joints).
    """
    if spec.torque_limit is None and spec.torque_ratio is None:
        return max(e.peak_torque)
    return e.ratios(spec)[1]


def _pair(name, v, lo_ok):
    """Problems of a (lo, hi) range."""
    if not (isinstance(v, (tuple, list)) and len(v) == 2
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
        return [f"{name}: must be two finite numbers LO,HI, got {v!r}"]
    out = []
    if not lo_ok(v[0]):
        out.append(f"{name}: out of range, got {v[0]:g}")
    if v[0] > v[1]:
        out.append(f"{name}: inverted range, LO = {v[0]:g} > HI = {v[1]:g}")
    return out


def _positive(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def tune_problems(design, tolerance, period, torque_limit, torque_ratio, payload, mass_scale, margin,
                  explore=EXPLORE, polish=POLISH_EVALS, torque_baseline="corner", ridge=RIDGE_EVALS, w0=None):
    """Every invalid parameter of :func:`dracon.api.tune` (list of str, each naming it)."""
    out = [] if w0 is None else w0_problems(design, w0)
    if torque_baseline not in ("corner", "nominal"):
        out.append(f"torque_baseline: must be 'corner' or 'nominal', got {torque_baseline!r}")
    for name, v in (("explore", explore), ("polish", polish), ("ridge", ridge)):
        if not (isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= MAX_EXPLORE):
            out.append(f"{name}: must be a whole number of candidates from 0 to {MAX_EXPLORE}, got {v!r}")
    if not _positive(tolerance):
        out.append(f"tolerance: must be a number of radians > 0, got {tolerance!r}")
    move = max(j.trajectory.duration for j in design.joints)
    if not _positive(period):
        out.append(f"period: must be a number of seconds > 0, got {period!r}")
    elif period >= move:
        out.append(f"period: must be shorter than the move ({move:g} s), got {period:g}")
    if torque_limit is not None:
        vals = list(torque_limit) if isinstance(torque_limit, (list, tuple)) else [torque_limit]
        if len(vals) not in (1, design.n):
            out.append(f"torque_limit: must be 1 or {design.n} numbers (one per joint), got {len(vals)}")
        out += [f"torque_limit[{j}]: must be a torque > 0 and <= 1e12 (N m), got {v!r}"
                for j, v in enumerate(vals) if not (_positive(v) and v <= 1e12)]
    if torque_ratio is not None and not (_positive(torque_ratio) and torque_ratio <= 1e6):
        out.append(f"torque_ratio: must be a ratio > 0 and <= 1e6 to the computed-torque baseline's peak, "
                   f"got {torque_ratio!r}")
    out += _pair("payload", payload, lambda x: 0 <= x <= 1e6)
    out += _pair("mass_scale", mass_scale, lambda x: 0 < x <= 1e6)
    if not (isinstance(margin, (int, float)) and 0 <= margin <= 1):
        out.append(f"margin: must be in [0, 1], got {margin!r}")
    return out


def with_w0(design, w0):
    """``design`` with every joint's initial integral signal set (``dracon tune --w0``).

    Parameters
    ----------
    design : Design
    w0 : float, str or sequence
        One value for every joint or one per joint: a finite number (N m)
        or ``"holding"`` (:func:`dracon.design.law.initial_integral`). Not 0
        is a documented deviation from docs/method.md s.4 (w_i(0) = 0).

    Returns
    -------
    Design

    Raises
    ------
    DesignError
        Naming ``w0`` and each bad entry.
    """
    problems = w0_problems(design, w0)
    if problems:
        raise DesignError(problems)
    vals = _w0_values(w0, design.n)
    return replace(design, joints=tuple(replace(jd, w0=v if isinstance(v, str) else float(v) + 0.0)
                                        for jd, v in zip(design.joints, vals)))


def _w0_values(w0, n):
    vals = list(w0) if isinstance(w0, (list, tuple)) else [w0]
    return vals * n if len(vals) == 1 else vals


def w0_problems(design, w0):
    """Problems of a ``w0`` for :func:`with_w0` (list of str naming ``w0`` and each bad entry)."""
    vals = _w0_values(w0, design.n)
    if len(vals) != design.n:
        return [f"w0: must be 1 or {design.n} values (one per joint), got {len(vals)}"]
    return [f"w0[{j}]: must be a finite number of N m (|w0| <= 1e12) or \"{W0_HOLDING}\", got {v!r}"
            for j, v in enumerate(vals)
            if not ((isinstance(v, str) and v == W0_HOLDING) or (isinstance(v, (int, float)) and not isinstance(
                v, bool) and math.isfinite(v) and abs(v) <= 1e12))]


def _w0_note(design):
    """The header's line on w(0) when a joint's is not 0 (else nothing: files without w0 keep their text)."""
    given = [j.w0 for j in design.joints]
    if not any(isinstance(v, str) or v != 0.0 for v in given):
        return ""
    what = ("the nominal model's holding torque at the start (w0 = \"holding\")" if all(v == W0_HOLDING for v in given)
            else f"w0 = {given}")
    return (f"w(0): {what}, a documented deviation from docs/method.md s.4, which states w_i(0) = 0\n"
            "(the paper gives only w_i'); without the integral signal (3-5) w stays 0.\n")


def _ridge_note(res):
    """", ridge N" for the header when the ridge stage ran (files made without it keep their text)."""
    r = res.search.get("ridge") or 0
    return f", ridge {r}" if r else ""


def write_tuned(res, path):
    """Write a TuneResult's chosen design as a commented design file.

    Parameters
    ----------
    res : TuneResult
    path : str or Path

    Returns
    -------
    Path
    """
    d, c, s = res.design.design, res.chosen, res.spec
    name = d.name if d.name.endswith("-tuned") else f"{d.name}-tuned"[:64]
    lim = (f"torque limit {list(s.torque_limit)} N m" if s.torque_limit else "") + (
        f"{', ' if s.torque_limit else ''}peak demand <= {s.torque_ratio:g}x the computed-torque baseline's"
        + (" on the nominal plant" if s.torque_baseline == "nominal" else " at each payload")
        if s.torque_ratio else "")
    head = (f"Found by `dracon tune` on {d.name}: tolerance {s.tolerance:g} rad in the sampled-data run at "
            f"h = {s.period:g} s,\npayload {s.payload[0]:g}..{s.payload[1]:g} kg, mass x "
            f"{s.mass_scale[0]:g}..{s.mass_scale[1]:g}{', ' + lim if lim else ''};\n"
            f"drive: {d.drive.describe()}; search: explore {res.search.get('explore')}, "
            f"polish {res.search.get('polish')}{_ridge_note(res)} (seeded).\n"
            f"Outcome: {res.message}.\n"
            f"beta from the design helper; rho by its point exchange at that beta; reference poles,\n"
            f"Q = diag(w^2, 1), delta and alpha from the tuner's knobs (dracon.tune.candidate).\n"
            + _w0_note(d) +
            "Certificate: " + (", ".join(f"{c['name']} {c['verdict']}" for c in res.certificate.get("verify", {}).get(
                "checks", [])) or f"closure {res.certificate.get('closure', {}).get('verdict')}")
            + " (see `dracon verify`, `dracon tune` for the finding about the method).")
    notes = [f"tuned: w = {w:.6g} rad/s, zeta = {z:.3g}, boundary-layer gain {lg:.3g}, integral gain {ig:.3g}"
             for w, z, lg, ig in zip(c.knobs.w, c.knobs.zeta, c.knobs.layer, c.knobs.integral)]
    desc = (f"{d.description.split(',')[0]}, tuned by dracon tune to {s.tolerance:g} rad at "
            f"{1.0 / s.period:g} Hz")[:4000]
    return write_design(res.design, path, name=name, description=desc, header=head, joint_notes=notes,
                        beta_note="from the design helper (dracon propose), kept by dracon tune")
