"""Sections of the report for the stages run on request: tune and robustness.

As in :mod:`.content`, each takes the stage's cleaned ``to_dict()`` form
(the dict results.json holds) and the stage's figures.
"""

from __future__ import annotations

from .document import Figure, Items, Para, Section, Table
from .fmt import num, vec

__all__ = ["tune_section", "robustness_section", "TUNE_VERIFY_NOTE"]

TUNE_VERIFY_NOTE = ("The report runs the tuner without its verify of the chosen design (that verify has a "
                    "wall-clock budget, and the report must not depend on the machine); `dracon verify` on the "
                    "design `dracon tune --write` writes gives it.")


def _range(pair, unit=""):
    return f"{num(pair[0])}..{num(pair[1])}{unit}"


def _spec_text(spec):
    limit = ("none" if spec["torque_limit"] is None and spec["torque_ratio"] is None else
             (f"{num(spec['torque_ratio'])}x the computed-torque baseline" if spec["torque_ratio"] is not None
              else f"{vec(spec['torque_limit'])} N m"))
    return (f"Specification: max |q_d - q| <= {num(spec['tolerance'])} rad on every joint, sampled at "
            f"h = {num(spec['period'])} s, at every corner of payload {_range(spec['payload'], ' kg')} and link "
            f"mass scale {_range(spec['mass_scale'])}; torque limit {limit}.")


def _corner_rows(runs, baseline, label):
    return tuple((label, num(r["payload"]), num(r["mass_scale"]), vec(r["max_error"]), vec(r["peak_torque"]),
                  vec(b), "yes" if any(r["chattering"]) else "no", "yes" if r["diverged"] else "no")
                 for r, b in zip(runs, baseline))


def tune_section(tune_dict, figures):
    """``dracon tune``: the specification, the verdict, the chosen design and its runs, the trade-off.

    Parameters
    ----------
    tune_dict : dict
        ``TuneResult.to_dict()`` (cleaned).
    figures : list of (str, str, str)
        (stem, caption, svg).
    """
    t = tune_dict
    blocks = [Para(_spec_text(t["spec"])),
              Para(f"{'Met' if t['met'] else 'NOT met'}: {t['message']} ({len(t['candidates'])} candidates "
                   f"simulated; beta = {vec(t['beta'])} from the design helper).", "pass" if t["met"] else "fail")]
    ch = t["chosen"]
    if ch is not None:
        k = ch["knobs"]
        blocks.append(Table(("joint", "w [rad/s]", "zeta", "layer", "integral", "rho", "delta", "alpha",
                             "max |q_d - q| [rad]", "peak |tau| [N m]"),
                            tuple((str(i + 1), num(k["w"][i]), num(k["zeta"][i]), num(k["layer"][i]),
                                   num(k["integral"][i]), num(ch["rho"][i]), num(ch["delta"][i]),
                                   num(ch["alpha"][i]), num(ch["max_error"][i]), num(ch["peak_torque"][i]))
                                  for i in range(len(k["w"]))),
                            "The chosen design, worst over the corners"))
        if "w0" in t:  # only when not 0 (a deviation from docs/method.md s.4)
            blocks.append(Para(f"w(0) = {vec(t['w0'])} N m: {t['w0_note']}.", "note"))
        rows = _corner_rows(ch["runs"], t["baseline_peak_torque"], "with w (3-13)")
        rows += _corner_rows(t["integral_off"], t["baseline_peak_torque"], "without w (3-5)")
        blocks.append(Table(("law", "payload [kg]", "mass scale", "max |q_d - q| [rad]", "peak |tau| [N m]",
                             "computed-torque peak [N m]", "chattering", "diverged"), rows,
                            "The chosen design at every corner, against the computed-torque baseline's peak"))
        cl = t["certificate"].get("closure") or {}
        blocks.append(Para(f"Closure check of the chosen design: {cl.get('verdict', 'n/a')}. "
                           f"{cl.get('message', '')}", "note"))
    if t["findings"]:
        blocks += [Para("Findings of the search:"),
                   Items(tuple(f"{f['code']}: {f['message']}" for f in t["findings"]))]
    blocks.append(Para(TUNE_VERIFY_NOTE, "note"))
    blocks.extend(Figure(*f) for f in figures)
    return Section("tune", "Tuning (dracon tune)", tuple(blocks))


_QUANTITIES = {"max_abs_error": "max |q_d - q| [rad]", "final_error": "|final q_d - q| [rad]",
               "peak_abs_torque": "peak |tau| [N m]", "peak_abs_demand": "peak demand [N m]",
               "time_saturated": "time saturated [s]"}


def robustness_section(rob_dict, figures):
    """``dracon robustness``: the draws, the distribution per joint, the worst run.

    Parameters
    ----------
    rob_dict : dict
        ``RobustnessResult.to_dict()`` (cleaned).
    figures : list of (str, str, str)
    """
    r, sp = rob_dict, rob_dict["spec"]
    rows = tuple((_QUANTITIES[q], j, num(st["min"]), num(st["median"]), num(st["p95"]), num(st["max"]))
                 for q, per_joint in r["distribution"].items() for j, st in per_joint.items())
    w = r["worst"]
    blocks = [
        Para(f"{sp['runs']} runs of the sampled-data loop (3-13) at h = {num(r['period'])} s through the drive "
             f"({r['drive']}), each on a plant with a tip payload in {_range(sp['payload'], ' kg')}, every link "
             f"mass scaled in {_range(sp['mass_scale'])} and initial position offsets in "
             f"[-{num(sp['offset'])}, {num(sp['offset'])}] rad, drawn from seed {sp['seed']} (run i from "
             f"SeedSequence(seed, spawn_key=(i,)) alone); {r['execution']['integrator']}."),
        Para(f"Diverged: {r['diverged']} of {sp['runs']} runs.", "fail" if r["diverged"] else "pass"),
        Table(("quantity", "joint", "min", "median", "p95", "max"), rows, "Distribution over the runs"),
        Para(f"Worst run #{w['index']}: max |q_d - q| = {vec(w['max_abs_error'])} rad with payload "
             f"{num(w['payload'])} kg, mass scale {vec(w['mass_scale'])}, offsets {vec(w['q_offset'])} rad."),
    ]
    blocks.extend(Figure(*f) for f in figures)
    return Section("robustness", "Robustness (dracon robustness)", tuple(blocks))
