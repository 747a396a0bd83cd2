"""Sections of the report about the design and its bounds: robot, split, gains, bounds, closure.

Each ``*_section`` takes the stage results (their ``to_dict()`` forms, the
same dicts results.json holds, so that the page and the file cannot
differ) and returns a :class:`~.document.Section`. Equation numbers are
the paper's; section numbers of the method refer to docs/method.md.
"""

from __future__ import annotations

import numpy as np

from .document import Figure, Items, Math, Para, Section, Table
from .fmt import mat, num, vec, witness

__all__ = ["robot_section", "split_section", "gains_section", "bounds_section", "closure_section",
           "equations", "EQUATION_MAX_CHARS", "EQUATION_MAX_JOINTS"]

# A matrix whose MathML is longer than this is shown as numbers instead.
EQUATION_MAX_CHARS = 12000
# Significant digits of the constants in the displayed equations.
DISPLAY_DIGITS = 6
# Above this many joints no symbolic face is built (as dracon.api.LATEX_MAX_JOINTS).
EQUATION_MAX_JOINTS = 3


def equations(design):
    """M(q), C(q, q'), g(q) as Math blocks from the sympy face, or None when unreadable.

    Parameters
    ----------
    design : Design
        Built only for ``design.n <= EQUATION_MAX_JOINTS``.

    Returns
    -------
    list of Math or None
    """
    import sympy as sp

    from dracon.design.dynamics import derive_sympy

    if design.n > EQUATION_MAX_JOINTS:
        return None
    face = derive_sympy(design.robot)
    out = []
    for key, label in (("M", "M(q)"), ("C", "C(q, q')"), ("g", "g(q)")):
        m = getattr(face, key).applyfunc(sp.trigsimp)
        # Display only: constants to DISPLAY_DIGITS significant digits (results.json has the numbers).
        m = m.applyfunc(lambda e: e.xreplace({f: sp.Float(f, DISPLAY_DIGITS) for f in e.atoms(sp.Float)}))
        mathml = sp.mathml(m, printer="presentation").replace("&InvisibleTimes;", "&#x2062;")
        if len(mathml) > EQUATION_MAX_CHARS:
            return None
        out.append(Math(label, mathml, sp.latex(m)))
    return out


def _joint_rows(design):
    rows = []
    for jd, j in zip(design.joints, design.robot.joints):
        b, dr = j.body, j.drive
        origin = np.asarray(j.origin)[:3, 3]  # the translation of the fixed transform
        rows.append((jd.name, num(b.mass), vec(b.com), mat(b.inertia), vec(j.axis, 3), vec(origin),
                     f"armature {num(dr.armature)}, viscous {num(dr.viscous)}, coulomb {num(dr.coulomb)}"))
    return tuple(rows)


def robot_section(design_result, design_dict):
    """The robot: its parameters, its model's assumptions, M, C, g.

    Parameters
    ----------
    design_result : DesignResult
    design_dict : dict
        ``design_result.to_dict()``.
    """
    d = design_result.design
    r = design_dict["robot"]
    blocks = [Para(f"Robot {r['name']}: {r['joints']} joints, gravity {'on' if r['gravity'] else 'off'}; "
                   f"design {d.name}: {d.description}")]
    if r.get("assumptions"):
        blocks.append(Para(f"Model assumptions: {r['assumptions']}", "note"))
    blocks.append(Table(("joint", "mass [kg]", "centre of mass [m] (body frame)", "inertia about the centre "
                         "[kg m^2]", "axis", "joint origin [m] (previous frame)", "drive"), _joint_rows(d),
                        "Bodies and drives (the derived model's input)"))
    eqs = equations(d)
    if eqs:
        blocks.append(Para("M, C (Christoffel symbols of M) and g = dV/dq, derived by Lagrange in sympy "
                           "(the plant (2-1)); C q' is the Coriolis and centrifugal torque."))
        blocks.extend(eqs)
    else:
        q0 = np.zeros(d.n)
        M0 = np.asarray(design_result.dynamics.M(q0))
        blocks.append(Para(f"The symbolic M, C, g of {d.n} joints are too large to read; M at q = 0 is "
                           f"{mat(M0)} (kg m^2)."))
    return Section("robot", "The robot", tuple(blocks))


def split_section(design_dict, heatmap=None):
    """The decentralized split (2-3) to (2-8): beta, lambda(M), matching, optimal beta.

    Parameters
    ----------
    design_dict : dict
        ``DesignResult.to_dict()``.
    heatmap : (str, str, str), optional
        (stem, caption, svg) of ||E(q)||_2 over the box.
    """
    e, m, bo = design_dict["inertia_eigenvalues"], design_dict["matching"], design_dict["beta_optimal"]
    beta = [j["beta"] for j in design_dict["joints"]]
    rows = (
        ("beta (per joint)", vec(beta, 6), "design"),
        ("lambda_min(M) over the position box", num(e["min"], 6), f"at q = {vec(e['argmin'])}"),
        ("lambda_max(M) over the position box", num(e["max"], 6), f"at q = {vec(e['argmax'])}"),
        (f"sup ||E(q)||_{m['norm']}, E = beta^-1 M^-1 - I", num(m["norm_E_sup"], 6),
         f"at q = {vec(m['argmax'])}; {m['bound_kind']}"),
        ("matching condition (2-7a): sup ||E|| < 1", "satisfied" if m["satisfied"] else "violated", ""),
        ("optimal equal beta = (1/lambda_min + 1/lambda_max) / 2", num(bo["scalar"], 6),
         f"gives sup ||E||_2 = {num(bo['scalar_norm_E_sup'], 6)}"),
        ("optimal diagonal beta", vec(bo["diagonal"], 6), f"gives sup ||E||_2 = {num(bo['diagonal_norm_E_sup'], 6)}"),
    )
    blocks = [Para("q'' = beta [tau + E(q) tau + D(q, q')], exactly, with E = beta^-1 M^-1 - I and "
                   "D = -beta^-1 M^-1 (c + g) (2-4) to (2-8). Each joint is then a double integrator with "
                   "input gain beta_i and a lumped uncertainty; the matching condition (2-7a) asks "
                   "sup ||E(q)|| < 1 over the workspace (docs/method.md s.2)."),
              Table(("quantity", "value", "where / note"), rows, "Split and matching condition"),
              Para(f"Method for lambda(M): {e['method']}.", "note")]
    if heatmap is not None:
        blocks.append(Figure(*heatmap))
    return Section("split", "The decentralized split", tuple(blocks))


def gains_section(design_dict):
    """Reference model, constant gains, Lyapunov matrix P with residuals (3-1) to (3-4)."""
    rows = tuple((j["name"], mat(j["A_m"]), vec(j["b_m"]), vec(j["K_x"], 6), num(j["K_b"], 6), mat(j["Q"]),
                  mat(j["P"], 6), num(j["lyapunov_residual"], 3), num(j["rho"]), num(j["delta"]),
                  num(j["alpha"])) for j in design_dict["joints"])
    return Section("gains", "Gains and the Lyapunov matrix", (
        Para("A_mi = A + b_i K_xi and b_mi = b_i K_bi (3-2), (3-3); P_i solves A_mi^T P_i + P_i A_mi = -Q_i "
             "(3-4); the residual is ||A_m^T P + P A_m + Q|| / ||Q||."),
        Table(("joint", "A_m", "b_m", "K_x", "K_b", "Q", "P", "residual of (3-4)", "rho", "delta", "alpha"), rows,
              "Per joint"),
        *[Para(f"Joint {j['name']}: w(0) = {num(j['w0'])} N m (w0 = {j['w0_given']}); {j['w0_note']}.", "note")
          for j in design_dict["joints"] if "w0" in j],
    ))


def _check_rows(items, n):
    return tuple((c["name"], c["verdict"], num(c["lower"], 6), num(c["upper"], 6), num(c["gap"], 3),
                  witness(c["witness"], n), c["message"]) for c in items)


def bounds_section(verify_dict, n):
    """Every bound of verify: checks, rho forms, sups, rho required vs chosen, boundary layer."""
    head = ("name", "verdict", "lower (attained)", "upper (certified)", "gap", "witness", "message")
    q_rows = tuple((q["name"], num(q["lower"], 6), num(q["upper"], 6), num(q["gap"], 3), q["status"],
                    witness(q["witness"], n)) for q in verify_dict["quantities"])
    req = verify_dict["rho_required"]
    rho_rows = tuple((form, vec(req[form], 6) if req[form] is not None else "none (no finite rho)",
                      vec(req[f"{form}_lower"], 6) if req[f"{form}_lower"] is not None else "n/a",
                      vec(verify_dict["rho_design"], 6)) for form in ("scalar", "jointwise", "pointwise"))
    bl_rows = tuple((b["joint"], num(b["ultimate_bound"]), vec(b["gain"]), num(b["e_reach"]), num(b["box_margin"]),
                     "yes" if b["within_operating_set"] else "no") for b in verify_dict["boundary_layer"])
    lo, hi = verify_dict["operating_set"]["lo"], verify_dict["operating_set"]["hi"]
    blocks = [
        Para(f"Operating set X = [q, q', r]: from {witness(lo, n)} to {witness(hi, n)}. Lower values are "
             "attained by multi-start local optimization (a value reached, so a lower bound on the sup); "
             "upper values are certified by outward-rounded interval branch and bound (docs/method.md s.5)."),
        Table(head, _check_rows(verify_dict["checks"], n), "Checks", verdict_column=1),
        Table(head, _check_rows(verify_dict["forms"], n), "The three forms of the bound rho (3-9), (3-10)",
              verdict_column=1),
        Table(("form", "rho required (certified)", "rho required (attained)", "rho chosen"), rho_rows,
              "rho required against rho chosen"),
        Table(("quantity", "lower (attained)", "upper (certified)", "gap", "status", "witness"), q_rows,
              "Workspace sups"),
        Table(("joint", "ultimate bound on ||e||", "gain", "e reach", "box margin", "within the operating set"),
              bl_rows, "Boundary layer: uniform ultimate boundedness (docs/method.md s.6)"),
    ]
    capped = [q["name"] for q in verify_dict["quantities"] if q["status"] == "budget"]
    if capped:
        blocks.append(Para(f"Stopped by the work budget before the gap was reached: {', '.join(capped)}. Their "
                           "certified values are valid, only less tight; `dracon verify --work` runs longer.",
                           "note"))
    if verify_dict.get("notes"):
        blocks.append(Items(tuple(verify_dict["notes"])))
    verdict = "every check passes" if verify_dict["passed"] else "not every check passes"
    blocks.insert(0, Para(f"Verify: {verdict}.", "pass" if verify_dict["passed"] else "fail"))
    return Section("bounds", "Bounds and checks", tuple(blocks))


def closure_section(closure_dict):
    """The closure check: does the guarantee keep the state where rho was verified?"""
    rows = tuple((j["joint"], j["verdict"], num(j["rho"]), num(j["delta"]), num(j["level"]), vec(j["extent"]),
                  vec(j["margin"]), vec(j["ratio"], 6), num(j["delta_max"]), num(j["ultimate_bound"]))
                 for j in closure_dict["joints"])
    return Section("closure", "Boundary layer and the closure check", (
        Para(f"Closure: {closure_dict['verdict']} (ratio in [{num(closure_dict['lower'], 6)}, "
             f"{num(closure_dict['upper'], 6)}], must be <= 1).", "pass" if closure_dict["verdict"] == "pass"
             else "fail"),
        Para(closure_dict["message"]),
        Table(("joint", "verdict", "rho", "delta", "V level", "extent (q, q')", "margin to the box",
               "ratio", "largest delta that closes", "ultimate bound"), rows, "Per joint", verdict_column=1),
        Para(f"Scope: {closure_dict['limitation']}.", "note"),
    ))
