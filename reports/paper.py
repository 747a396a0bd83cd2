"""The table "the paper says / dracon finds / verdict / assumption" of the source's Section IV.

What the source says comes from the design's ``[claims]`` table and the
numbers of the design file (which transcribes them); statements that are
not numbers are quoted with the paper's equation or figure number, and
only for the paper's own case (``claims.source`` names Yuan & Book). What
dracon finds comes from the stage results (their ``to_dict()`` forms) and
the design step's findings; nothing is typed in here. A stage that did not
run gives the verdict "not checked".
"""

from __future__ import annotations

from .document import Para, Section, Table
from .fmt import num, vec

__all__ = ["paper_rows", "paper_section", "PAPER_SOURCE_MARK"]

# The quoted rows are shown only when claims.source contains this.
PAPER_SOURCE_MARK = "Yuan & Book 1988"
_NOT = "not checked"
_MODEL = "the model's assumptions (The robot): inertia about each link's centre and the parallel link not given"


def _finding(design_dict, code):
    return next((f["message"] for f in design_dict["findings"] if f["code"] == code), None)


def _stated_rows(claims, dd, src, trajectory):
    """Rows of the [claims] numbers the design step compares (``trajectory``: joint 1's)."""
    j0 = dd["joints"][0]
    e = dd["inertia_eigenvalues"]
    rows = []
    if claims.inertia_eigenvalues:
        msg = _finding(dd, "inertia-eigenvalues-differ")
        rows.append(("eigenvalues of M (2-3)", f"between {vec(claims.inertia_eigenvalues)} ({src})",
                     msg or f"[{num(e['min'], 6)}, {num(e['max'], 6)}]", "differs" if msg else "agrees", _MODEL))
    for key, label, stated, found in (("K_x", "K_x (3-2)", claims.K_x, vec(j0["K_x"], 6)),
                                      ("K_b", "K_b (3-3)", claims.K_b, num(j0["K_b"], 6))):
        if stated is not None:
            msg = _finding(dd, f"{key}-differs")
            rows.append((label, f"{vec(stated) if key == 'K_x' else num(stated)} ({src})", msg or found,
                         "differs" if msg else "agrees", "a_m1, a_m2, beta_m and beta as in the design file"))
    if claims.P is not None:
        msg = _finding(dd, "P-differs")
        rows.append(("P (4-1) from (3-4) with Q = " + vec([j0["Q"][0][0], j0["Q"][1][1]]) + " on the diagonal",
                     f"P = {vec(claims.P)} ({src})", msg or f"P = {vec(j0['P'], 6)}",
                     "differs" if msg else "agrees", "(3-4) read as A_m^T P + P A_m = -Q (docs/method.md s.3)"))
    for key, label in (("accel_time", "acceleration time of the trapezoid [s]"),
                       ("acceleration", "acceleration of the trapezoid [rad/s^2]")):
        stated = getattr(claims, key)
        if stated is not None:
            msg = _finding(dd, f"{key}-differs")
            rows.append((label, f"{num(stated)} (derived from the stated profile, {src})",
                         msg or f"{num(getattr(trajectory, key, None), 6)} (every joint)",
                         "differs" if msg else "agrees", "the trapezoid of the design file's trajectory"))
    return rows


def _matching_row(claims, dd, vd, src):
    m = dd["matching"]
    found = f"sup ||E||_2 = {num(m['norm_E_sup'], 6)} at q = {vec(m['argmax'])}"
    verdict = "holds" if m["satisfied"] == bool(claims.matching) else "fails"
    if vd is not None:
        c = next(c for c in vd["checks"] if c["name"] == "matching")
        found += f"; verify: {c['verdict']}: {c['message']}"
        verdict = "holds" if (c["verdict"] == "pass") == bool(claims.matching) else \
            ("fails" if c["verdict"] in ("pass", "fail") else "undecided")
    beta = vec([j["beta"] for j in dd["joints"]])
    return ("beta satisfies (2-3)", f"beta = {beta} {'satisfies' if claims.matching else 'violates'} (2-3) ({src})",
            found, verdict, "(2-3) read as (2-7a) in the 2-norm over the design's position box")


def _sim_claim_rows(claims, dd, sd, src):
    rows = []
    labels = {"positions_converge": ("Fig. 2: joint positions", '"bounded and converge to the reference states" (Fig. 2)'),
              "integral_faster": ("Figs. 4-7: the integral signal, alpha = ",
                                  '"the state errors converge faster than without the auxiliary signal" (Figs. 4-7)')}
    for key, (label, quote) in labels.items():
        if getattr(claims, key) is None:
            continue
        if key == "integral_faster":
            label += vec([j["alpha"] for j in dd["joints"]])
        c = None if sd is None else next((c for c in sd["checks"]["claims"] if c["claim"] == key), None)
        rows.append((label, f"{quote} ({src})", c["message"] if c else _NOT,
                     ("holds" if c["holds"] else "fails") if c else _NOT,
                     "the design's model as the plant (no flexibility, no payload); criteria in simulate/claims.py"))
    return rows


def _quoted_rows(dd, vd, cd, sd):
    """Statements of Section IV that are not in [claims]: rho, delta, Fig. 3, the analysis."""
    rho = vec([j["rho"] for j in dd["joints"]])
    delta = vec([j["delta"] for j in dd["joints"]])
    rows = []
    if vd is not None:
        c = next(c for c in vd["checks"] if c["name"] == "rho")
        req = vd["rho_required"]
        found = (f"{c['message']}; rho required by the scalar (3-10), joint-wise and pointwise forms: "
                 f"{', '.join(vec(req[f]) if req[f] is not None else 'none finite' for f in ('scalar', 'jointwise', 'pointwise'))}")
        rows.append(("rho", f"rho_i = {rho}, the upper bound determined from (3-9) and (3-10)", found,
                     "holds" if c["verdict"] == "pass" else ("fails" if c["verdict"] == "fail" else "undecided"),
                     "the operating set: position and velocity boxes of the design file, the reference over "
                     "its trajectory"))
    else:
        rows.append(("rho", f"rho_i = {rho} from (3-9) and (3-10)", _NOT, _NOT, ""))
    if cd is not None:
        dm = vec([j["delta_max"] for j in cd["joints"]], 4)
        found = f"closure {cd['verdict']}; largest delta that keeps the state where rho holds: {dm}"
        if sd is not None:
            inside = vec([j["fraction_in_boundary_layer"] for j in sd["runs"]["adaptive"]["joints"]], 3)
            found += f"; fraction of time inside |s| <= delta under (3-5): {inside}"
        rows.append(("delta", f"delta_i = {delta} in (3-6)", found, "holds" if cd["verdict"] == "pass" else "fails",
                     "closure covers (3-5) without w (docs/method.md s.6)"))
    if sd is not None:
        js = sd["runs"]["adaptive"]["joints"]
        found = "; ".join(f"{j['joint']}: max |q_d' - q'| {num(j['velocity_error_vs_desired']['max_abs'])} rad/s, "
                          f"velocity changes sign {j['velocity_sign_changes']} times" for j in js)
        rows.append(("Fig. 3: joint velocities", '"the joint velocity is bounded but oscillatory" (Fig. 3)', found,
                     "not judged (no criterion for oscillatory)", "the design's model as the plant"))
    ok = vd is not None and cd is not None and vd["passed"] and cd["verdict"] == "pass"
    known = vd is not None and cd is not None
    rows.append(("the analysis (Lemma 1, Theorem 1)", '"This agrees with our analysis" (Sec. IV): the error is '
                 "bounded by the robust design", "verify " + ("passes" if known and vd["passed"] else "does not pass")
                 + (f", closure {cd['verdict']}" if cd is not None else ""),
                 ("holds" if ok else "fails") if known else _NOT,
                 "the guarantee needs (2-7a), rho dominating |eta| on the operating set and the state staying in it"))
    return rows


def paper_rows(design_result, design_dict, verify_dict=None, closure_dict=None, sim_dict=None):
    """The rows of the table, as tuples of five strings.

    Parameters
    ----------
    design_result : DesignResult
        Its ``design.claims``.
    design_dict, verify_dict, closure_dict, sim_dict : dict or None
        ``to_dict()`` of each stage (None: the stage did not run).

    Returns
    -------
    list of tuple of str
        (item, the paper says, dracon finds, verdict, assumption).
    """
    claims = design_result.design.claims
    src = claims.source or "the design's source"
    rows = _stated_rows(claims, design_dict, src, design_result.design.joints[0].trajectory)
    if claims.matching is not None:
        rows.insert(1, _matching_row(claims, design_dict, verify_dict, src))
    rows += _sim_claim_rows(claims, design_dict, sim_dict, src)
    if PAPER_SOURCE_MARK in (claims.source or ""):
        rows += _quoted_rows(design_dict, verify_dict, closure_dict, sim_dict)
    return rows


def paper_section(rows, source):
    """The Section as a Section (None when the design states no claims)."""
    if not rows:
        return None
    return Section("paper", f"The source says / dracon finds ({source})", (
        Para("Every number and claim the source's case study states, against what the stages compute. "
             "The source's numbers come from the design's [claims] table and design file; the statements "
             "are quoted with their equation or figure number (the case study as dracon reads it: "
             "docs/method.md s.7)."),
        Table(("item", "the paper says", "dracon finds", "verdict", "assumption"), tuple(rows), verdict_column=3),
    ))
