"""The readable text of a TuneResult (``dracon tune`` without ``--json``)."""

from __future__ import annotations

from dracon.design.law import initial_integral

__all__ = ["summary_lines"]


def _r(xs, fmt=".4g"):
    return "[" + ", ".join(format(float(x), fmt) for x in xs) + "]"


def _w0_lines(res):
    """The initial integral signal, when a joint's is not 0 (a deviation from docs/method.md s.4)."""
    if res.design is None or not any(isinstance(j.w0, str) or j.w0 != 0.0 for j in res.design.design.joints):
        return []
    given = [j.w0 if isinstance(j.w0, str) else f"{j.w0:g}" for j in res.design.design.joints]
    return [f"  w(0) = {_r(initial_integral(res.design), '.1f')} N m (w0 = {', '.join(given)}; "
            "not 0: a deviation from docs/method.md s.4, which states w_i(0) = 0)"]


def summary_lines(res):
    """list of str: the chosen design, the trade-off it sits on, the certificate and the verdict.

    Parameters
    ----------
    res : TuneResult
    """
    s, c = res.spec, res.chosen
    parts = ([_r(s.torque_limit) + " N m"] if s.torque_limit else []) + (
        [f"{s.torque_ratio:g}x the computed-torque baseline's peak "
         + ("on the nominal plant" if s.torque_baseline == "nominal" else "at each corner")]
        if s.torque_ratio else [])
    lim = ", ".join(parts) or "none"
    out = [f"tune {res.case}: tolerance {s.tolerance:g} rad, period {s.period:g} s, payload "
           f"{s.payload[0]:g}..{s.payload[1]:g} kg, mass x {s.mass_scale[0]:g}..{s.mass_scale[1]:g}, "
           f"torque limit {lim}",
           f"verdict: {res.message}", ""]
    if c is None:
        return out
    k = c.knobs
    out += [f"chosen design (beta = {_r(res.beta)} from the design helper):",
            f"  reference poles: w = {_r(k.w)} rad/s, zeta = {_r(k.zeta)}  (Q = diag(w^2, 1))",
            f"  rho = {_r(c.rho)}, delta = {_r(c.delta)}, alpha = {_r(c.alpha)}",
            f"  boundary-layer gain {_r(k.layer)}, integral gain {_r(k.integral)} (relative, see dracon.tune)",
            *_w0_lines(res),
            "  per corner (payload kg, mass x): max error rad | peak torque N m, with w / without w (3-5):"]
    for on, off in zip(c.runs, res.integral_off or [None] * len(c.runs)):
        line = f"    {on.payload:g}, {on.mass_scale:g}: {_r(on.max_error)} | {_r(on.peak_torque, '.1f')}"
        if off is not None:
            line += f"   without w: {_r(off.max_error)} | {_r(off.peak_torque, '.1f')}"
        out.append(line)
    for r, b in zip(c.runs, res.baseline_peak):
        out.append(f"  computed-torque baseline peak at {r.payload:g} kg, mass x {r.mass_scale:g}: {_r(b, '.1f')} N m; "
                   f"the chosen design's demand is {_r([p / x for p, x in zip(r.peak_torque, b)], '.2f')}x")
    out.append("")
    out.append("trade-off (complete candidates on the front, error vs peak torque over its limit):")
    for i in res.front:
        e = res.evaluations[i]
        tq = e.ratios(s)[1]
        out.append(f"  w = {_r(e.knobs.w, '.4g')}: worst error {e.worst_error:.4g} rad, peak torque "
                   f"{_r(e.peak_torque, '.1f')} N m" + (f" ({tq:.3f} of the limit)" if tq > 0 else "")
                   + f", certified ultimate bound {max(e.ultimate_bound):.4g}")
    out.append("")
    cert = res.certificate
    cl = cert.get("closure", {})
    out.append(f"certificate: closure {cl.get('verdict')}; verify: "
               + (", ".join(f"{x['name']} {x['verdict']}" for x in cert.get("verify", {}).get("checks", []))
                  or cert.get("verify", {}).get("note", "")))
    for f in res.findings:
        out.append(f"  [{f.code}] {f.message}")
    out.append(f"{len(res.evaluations)} candidates in {res.wall_time_s:.1f} s")
    return out
