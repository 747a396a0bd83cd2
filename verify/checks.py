"""Bound verification: every workspace sup by two methods, and the verdicts.

For each quantity of METHOD.md s.5 over the operating set (position box,
velocity box, reference input range) dracon reports

- ``lower``: a value attained at a point of the set (multi-start IPOPT via
  :mod:`dracon.verify.sup`, or the branch and bound's best point), so the
  true sup is at least this;
- ``upper``: a certified enclosure from outward-rounded interval branch and
  bound, so the true sup is at most this;
- their relative gap.

Checks then get a verdict: ``pass`` (certified), ``fail`` (with a witness
point of the set where the condition breaks, or a proof that no finite rho
exists by a form), or ``undecided`` (budget ran out before the gap closed).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from dracon.errors import DraconError
from dracon.results import Result, jsonable, plain

from .exact import linear_abs_sup, lyapunov_certificate
from .operating import operating_set, quantities
from dracon.design.split import sample_box

from .rho import (boundary_layer, elementwise_form, lp_terms, lp_terms_function, pointwise_lhs,
                  pointwise_lp, scalar_form)
from .sup import smooth_abs, sup_local

__all__ = ["Bound", "Check", "VerifyResult", "verify", "CHECK_NAMES", "FORM_NAMES"]

CHECK_NAMES = ("reference_model", "lyapunov", "matching", "rho")
FORM_NAMES = ("scalar_form", "elementwise_form", "pointwise_form")
_EXCHANGE_ROUNDS = 4


@dataclass(frozen=True, repr=False)
class Bound(Result):
    """A workspace sup, bracketed.

    Attributes
    ----------
    name : str
    lower : float
        Attained.
    upper : float
        Certified (inf when no finite enclosure was found in the budget).
    witness : (3n,) array
        Point of the operating set attaining ``lower``.
    status : str
        "converged" or "budget".
    seconds : float
    """

    name: str
    lower: float
    upper: float
    witness: np.ndarray
    status: str
    seconds: float

    @property
    def gap(self):
        """(upper - lower) / max(|lower|, 1e-300)."""
        return (self.upper - self.lower) / max(abs(self.lower), 1e-300)

    def __post_init__(self):
        for k in ("lower", "upper", "seconds"):
            object.__setattr__(self, k, plain(getattr(self, k)))

    def headline(self):
        return f"{self.name}: [{self.lower:.8g}, {self.upper:.8g}] gap {self.gap:.2%}, {self.status}"

    def summary(self):
        return f"{self.headline()} ({self.seconds:.2f} s)"

    def to_dict(self):
        return jsonable({
            "name": self.name,
            "lower": self.lower,
            "upper": self.upper,
            "gap": self.gap,
            "witness": self.witness,
            "status": self.status,
            "seconds": self.seconds,
        })


@dataclass(frozen=True, repr=False)
class Check(Result):
    """A verdict.

    Attributes
    ----------
    name : str
    verdict : str
        "pass", "fail" or "undecided".
    lower, upper : float or None
        The bracketed quantity the verdict rests on.
    witness : list or None
        Point of the operating set where the condition breaks (``fail``).
    message : str
    """

    name: str
    verdict: str
    lower: float | None
    upper: float | None
    witness: list | None
    message: str

    @property
    def gap(self):
        if self.lower is None or self.upper is None:
            return None
        return (self.upper - self.lower) / max(abs(self.lower), 1e-300)

    def __post_init__(self):
        for k in ("lower", "upper"):
            object.__setattr__(self, k, plain(getattr(self, k)))

    def headline(self):
        return f"{self.name}: {self.verdict}"

    def summary(self):
        return f"[{self.verdict.upper():>9}] {self.name}: {self.message}"

    def to_dict(self):
        return jsonable({
            "name": self.name,
            "verdict": self.verdict,
            "lower": self.lower,
            "upper": self.upper,
            "gap": self.gap,
            "witness": self.witness,
            "message": self.message,
        })


@dataclass(frozen=True, repr=False)
class VerifyResult(Result):
    """Everything ``dracon verify`` computes.

    Attributes
    ----------
    design : DesignResult
    opset : OperatingSet
    bounds : dict of str -> Bound
    rho_required : dict
        ``{"scalar", "jointwise", "pointwise"}``: each a per-joint list (from
        certified upper bounds, hence sufficient) or None (no finite rho by
        that form), plus ``*_lower`` variants from attained values.
    checks : tuple of Check
        The verdicts the exit status rests on (``CHECK_NAMES``).
    forms : tuple of Check
        Whether a finite rho exists by each form of the bound
        (``FORM_NAMES``); reported, not part of the exit status.
    boundary_layer : list of dict
    seconds : float
    """

    design: object
    opset: object
    bounds: dict
    rho_required: dict
    checks: tuple
    forms: tuple
    boundary_layer: list
    notes: list = field(default_factory=list)
    seconds: float = 0.0

    @property
    def passed(self):
        return all(c.verdict == "pass" for c in self.checks)

    def headline(self):
        counts = [sum(c.verdict == v for c in self.checks) for v in ("pass", "fail", "undecided")]
        return (f"{self.design.design.name}: {'passed' if self.passed else 'NOT passed'} "
                f"({counts[0]} pass, {counts[1]} fail, {counts[2]} undecided), "
                f"{len(self.bounds)} bounds, {self.seconds:.1f} s")

    def to_dict(self):
        bo = self.design.beta_optimal
        return jsonable({
            "case": self.design.design.name,
            "beta": self.design.beta.tolist(),
            "operating_set": {"lo": self.opset.lo.tolist(), "hi": self.opset.hi.tolist(),
                              "variables": "X = [q (n), dq (n), r (n)]"},
            "checks": [c.to_dict() for c in self.checks],
            "forms": [c.to_dict() for c in self.forms],
            "quantities": [b.to_dict() for b in self.bounds.values()],
            "rho_required": self.rho_required,
            "rho_design": [j.rho for j in self.design.design.joints],
            "beta_optimal": {"scalar": bo.scalar, "diagonal": bo.diagonal.tolist()},
            "boundary_layer": self.boundary_layer,
            "notes": self.notes,
            "passed": self.passed,
            "seconds": self.seconds,
        })

    def summary(self):
        lines = [f"verify {self.design.design.name}: beta = {self.design.beta.tolist()}", ""]
        lines.append("every sup: lower = attained at a point of the set, upper = certified enclosure")
        lines.append("(lambda_min_M is an inf: there the lower end is certified and the upper attained)")
        lines.append(f"{'quantity':<22} {'lower':>18} {'upper':>18} {'gap':>9}")
        for b in self.bounds.values():
            lines.append(f"{b.name:<22} {b.lower:>18.8g} {b.upper:>18.8g} {b.gap:>9.2%}")
        lines.append("")
        lines.append("rho required (certified, sufficient) / from attained values (necessary):")
        for form in ("scalar", "jointwise", "pointwise"):
            hi, lo = self.rho_required[form], self.rho_required[form + "_lower"]
            fmt = lambda v: "no finite rho" if v is None else "[" + ", ".join(f"{x:.6g}" for x in v) + "]"
            lines.append(f"  {form:<10} {fmt(hi)}  /  {fmt(lo)}")
        lines.append(f"  design rho {[j.rho for j in self.design.design.joints]}")
        lines.append("")
        for bl, jd in zip(self.boundary_layer, self.design.design.joints):
            lines.append(
                f"boundary layer {jd.name}: ultimate bound ||e|| <= {bl['ultimate_bound']:.4g} "
                f"(box margin {bl['box_margin']:.4g}), psi = {bl['gain'][0]:.4g} e1 + {bl['gain'][1]:.4g} e2 "
                f"inside, |s| reaches delta only for ||e|| >= {bl['e_reach']:.4g}"
            )
        lines.append("")
        lines.append("forms of the bound (reported; not part of the verdict):")
        for c in self.forms:
            lines.append(f"  {c.summary()}")
        for note in self.notes:
            lines.append(f"  note: {note}")
        lines.append("")
        lines.append("checks:")
        for c in self.checks:
            lines.append(f"  {c.summary()}")
        lines.append("")
        lines.append("all checks pass" if self.passed else "NOT all checks pass")
        return "\n".join(lines)


# ---------------------------------------------------------------------------


class _Budget:
    def __init__(self, total, parts):
        self.end = time.perf_counter() + total
        self.left = parts

    def take(self):
        rem = max(self.end - time.perf_counter(), 0.05)
        share = rem / max(self.left, 1)
        self.left -= 1
        return share


def _restrict(expr, X, lo, hi):
    """Keep only the components of X that ``expr`` depends on."""
    dep = np.array(ca.which_depends(expr, X, 1, False), bool)
    if not dep.any():
        dep[0] = True
    idx = np.flatnonzero(dep)
    Xr = ca.SX.sym("x", idx.size)
    sub = ca.substitute(expr, X[idx.tolist()], Xr)
    mid = 0.5 * (lo + hi)
    return Xr, sub, idx, mid


def _bracket(engine, name, expr, X, lo, hi, gap, seconds, smooth=None, hints=(), absolute=False):
    """Attained and certified sup of a scalar (or max over a vector) expression."""
    t0 = time.perf_counter()
    expr = ca.SX(expr)
    vec_max = expr.numel() > 1
    Xr, sub, idx, mid = _restrict(expr, X, lo, hi)
    # Attained value by local optimization (of the max over outputs).
    scal = sub
    if vec_max:
        scal = sub[0]
        for k in range(1, sub.numel()):
            scal = ca.fmax(scal, sub[k])
    if absolute:
        scal = ca.fabs(scal)
    # The local search counts against this quantity's share of the budget;
    # with little time left it shrinks to one start, then to sampling alone.
    starts = 6 if seconds >= 0.5 else (1 if seconds >= 0.2 else 0)
    local = sup_local(Xr, scal, lo[idx], hi[idx], smooth=None if smooth is None else ca.substitute(smooth, X[idx.tolist()], Xr),
                      extra_points=[np.asarray(h)[idx] for h in hints],
                      n_samples=512 if starts == 6 else 256, n_starts=starts)
    seconds = max(seconds - (time.perf_counter() - t0), 0.05)
    quad = []
    if not vec_max and getattr(engine, "__name__", "").endswith(".ivec"):
        from . import ivec_quad

        quad = ivec_quad.quadratic_variables(sub, Xr)
    if quad and len(quad) < Xr.numel():
        # Quadratic in some variables (D in dq): the structured path bounds
        # the quadratic part exactly per cell of the others (ivec_quad).
        from . import ivec_quad

        res = ivec_quad.certified_max_quadratic_in(sub, Xr, quad, lo[idx], hi[idx], absolute=absolute, gap=gap,
                                                   budget_s=seconds, lower_hint=np.atleast_2d(local.argmax))
    else:
        F = getattr(engine, "VecFunction", None) or engine.IntervalFunction
        F = F.from_expr(sub, Xr)
        out = list(range(sub.numel())) if vec_max else None
        res = engine.certified_max(F, lo[idx], hi[idx], output=out, absolute=absolute, gap=gap,
                                   budget_s=seconds, lower_hint=np.atleast_2d(local.argmax))
    # Independent re-check: the optimizer's attained value must lie inside the
    # certified enclosure; if not, one of the two is wrong and nothing is reported.
    if local.value > res.upper:
        raise DraconError(f"{name}: attained value {local.value!r} exceeds the certified upper bound "
                          f"{res.upper!r}: inconsistent certificate, please report")
    lower, wx = (res.lower, res.x) if res.x is not None and res.lower >= local.value else (local.value, local.argmax)
    w = mid.copy()
    w[idx] = wx
    return Bound(name, float(lower), float(res.upper), w, res.status, time.perf_counter() - t0)


def verify(result, gap=0.01, budget=5.0, engine=None, progress=None):
    """Verify a design's bounds over its operating set.

    Parameters
    ----------
    result : DesignResult
    gap : float
        Target relative gap between attained and certified values.
    budget : float
        Seconds for all certification together (shared out as it goes).
    engine : module, optional
        Certified evaluator with ``VecFunction`` (or ``IntervalFunction``) and
        ``certified_max``: default :mod:`dracon.verify.ivec` (vectorized,
        outward-rounded floats); :mod:`dracon.verify.interval` (arb balls) is
        the slower second opinion.
    progress : callable(str), optional

    Returns
    -------
    VerifyResult
    """
    if engine is None:
        from . import ivec as engine
    t_start = time.perf_counter()
    say = progress or (lambda s: None)
    design = result.design
    n = design.n
    opset = operating_set(design)
    Q = quantities(result)
    X, lo, hi = Q.X, opset.lo, opset.hi
    rho_d = np.array([j.rho for j in design.joints])
    n_quant = 2 + n * n + n + 3 + 1 + _EXCHANGE_ROUNDS
    budget_ = _Budget(budget, n_quant)
    bounds = {}

    specs = {}

    def br(name, expr, seconds=None, **kw):
        say(f"certifying {name} ...")
        specs[name] = (expr, kw)
        b = _bracket(engine, name, expr, X, lo, hi, gap, budget_.take() if seconds is None else seconds, **kw)
        old = bounds.get(name)
        if old is not None:  # a refinement: keep the tighter of both brackets
            b = Bound(name, max(b.lower, old.lower), min(b.upper, old.upper),
                      b.witness if b.lower >= old.lower else old.witness, b.status, b.seconds + old.seconds)
        bounds[name] = b
        say(f"  {name}: [{b.lower:.8g}, {b.upper:.8g}] gap {b.gap:.2%} ({b.seconds:.2f} s, {b.status})")
        return b

    def refine(reserve):
        # Time the first pass left over goes to the widest gaps, in turn.
        while True:
            left = budget_.end - time.perf_counter() - reserve
            open_ = [b for nm, b in bounds.items() if nm in specs and b.gap > gap]
            if left < 0.5 or not open_:
                return
            worst = max(open_, key=lambda b: b.gap)
            expr, kw = specs[worst.name]
            br(worst.name, expr, seconds=min(left, 2 * worst.seconds + 1.0), **kw)

    eps = 1e-9
    _eigen_bounds(engine, result, Q, lo, hi, gap, budget_, bounds, say)
    for i in range(n):
        for j in range(n):
            br(f"Ebar[{i},{j}]", Q.E[i, j], absolute=True, smooth=smooth_abs(Q.E[i, j], eps))
    for i in range(n):
        br(f"d[{i}]", Q.D[i], absolute=True, smooth=smooth_abs(Q.D[i], eps))
    rows = ca.vertcat(*[sum(ca.fabs(Q.E[i, j]) for j in range(n)) for i in range(n)])
    br("norm_inf_E", rows)
    # The rho-weighted infinity norm ||W^-1 |E| W||_inf, W = diag(design rho):
    # the induced norm the pointwise form needs below 1.
    wrows = ca.vertcat(*[sum(ca.fabs(Q.E[i, j]) * (rho_d[j] / rho_d[i]) for j in range(n)) for i in range(n)])
    br("norm_inf_E_weighted", wrows)
    # The 2-norm: exact for n = 2 (largest singular value in closed form),
    # the Frobenius norm (an upper bound) beyond.
    fro2 = ca.sumsqr(Q.E)
    if n == 2:
        det = Q.E[0, 0] * Q.E[1, 1] - Q.E[0, 1] * Q.E[1, 0]
        norm2 = ca.sqrt(0.5 * (fro2 + ca.sqrt(ca.fmax(fro2 * fro2 - 4 * det * det, 0))))
        br("norm_2_E", norm2)
    else:
        br("norm_F_E", ca.sqrt(fro2))
    # The ratio and the exchange rounds still to come keep a quarter of the
    # budget; the rest may go to the quantities whose gap is still open.
    refine(0.25 * budget)
    # Linear quantities: exact corners.
    k_sup, kx_sup, kb_sup = [], [], []
    qlo, qhi = opset.part("q")
    dlo, dhi = opset.part("dq")
    rlo, rhi = opset.part("r")
    for j, g in enumerate(result.joints):
        k_sup.append(linear_abs_sup([g.K_x[0], g.K_x[1], g.K_b], [qlo[j], dlo[j], rlo[j]], [qhi[j], dhi[j], rhi[j]])[0])
        kx_sup.append(linear_abs_sup(g.K_x, [qlo[j], dlo[j]], [qhi[j], dhi[j]])[0])
        kb_sup.append(linear_abs_sup([g.K_b], [rlo[j]], [rhi[j]])[0])
    k_sup = np.array(k_sup)
    for j, g in enumerate(result.joints):
        # Linear in (q_j, dq_j, r_j): the sup is at a corner, exactly.
        up_, corner = linear_abs_sup([g.K_x[0], g.K_x[1], g.K_b], [qlo[j], dlo[j], rlo[j]],
                                     [qhi[j], dhi[j], rhi[j]])
        w = 0.5 * (lo + hi)
        w[[j, n + j, 2 * n + j]] = corner
        val = abs(g.K_x[0] * corner[0] + g.K_x[1] * corner[1] + g.K_b * corner[2])
        bounds[f"k[{j}]"] = Bound(f"k[{j}]", float(val), up_, w, "exact (linear)", 0.0)
    Ebar_lo = np.array([[bounds[f"Ebar[{i},{j}]"].lower for j in range(n)] for i in range(n)])
    Ebar_hi = np.array([[bounds[f"Ebar[{i},{j}]"].upper for j in range(n)] for i in range(n)])
    d_lo = np.array([bounds[f"d[{i}]"].lower for i in range(n)])
    d_hi = np.array([bounds[f"d[{i}]"].upper for i in range(n)])
    Einf = bounds["norm_inf_E"]

    rho_req = {}
    rho_req["scalar"] = scalar_form(Einf.upper, d_hi.max(), max(kx_sup), max(kb_sup), n)
    rho_req["scalar_lower"] = scalar_form(Einf.lower, d_lo.max(), max(kx_sup), max(kb_sup), n)
    rho_req["jointwise"], rad_hi = elementwise_form(Ebar_hi, d_hi, k_sup) if np.all(np.isfinite(Ebar_hi)) else (None, math.inf)
    rho_req["jointwise_lower"], rad_lo = elementwise_form(Ebar_lo, d_lo, k_sup)
    # Perron-Frobenius: the spectral radius of a nonnegative matrix grows with
    # its entries, so the radii at the bracket ends bracket that of Ebar (the
    # eigenvalue itself is computed in floats, not outward-rounded).
    bounds["spectral_radius_Ebar"] = Bound("spectral_radius_Ebar", rad_lo, rad_hi, 0.5 * (lo + hi),
                                           "derived from the Ebar brackets", 0.0)

    # Pointwise form: least rho on sampled points (LP), exchange, then certify.
    ab = lp_terms_function(result)
    S = sample_box(lo, hi, 256, 0)
    S = np.vstack([S] + [b.witness for b in bounds.values()])
    rho_req["pointwise"] = None
    checks = []

    # Reference models: Hurwitz iff a1 < 0 and a2 < 0 (exact comparisons).
    bad = [jd.name for jd in design.joints if not (jd.reference.a1 < 0 and jd.reference.a2 < 0)]
    poles = [max(p.real for p in g.reference.poles) for g in result.joints]
    checks.append(Check("reference_model", "fail" if bad else "pass", max(poles), max(poles), None,
                        f"not Hurwitz: {bad}" if bad else "every A_mi is Hurwitz (a_mi1 < 0 and a_mi2 < 0, exact)"))
    # Lyapunov (3-4), certified in ball arithmetic.
    certs = [lyapunov_certificate(g.reference.A, g.P, g.Q) for g in result.joints]
    ok = all(c.passed for c in certs)
    res_up = max(c.residual_upper for c in certs)
    checks.append(Check("lyapunov", "pass" if ok else "fail", res_up, res_up, None,
                        "P > 0 and A_m^T P + P A_m < 0 certified in ball arithmetic; residual/||Q|| <= "
                        f"{res_up:.2e}" if ok else f"certificate failed: {certs}"))

    # Matching (2-7a): ||E|| < 1 in an induced norm. Each norm is reported; the
    # check passes when one of them is certified < 1.
    norms = [("2", bounds.get("norm_2_E")), ("inf", Einf), ("rho-weighted inf", bounds["norm_inf_E_weighted"])]
    if "norm_F_E" in bounds:
        norms[0] = ("Frobenius (>= 2)", bounds["norm_F_E"])
    text = "; ".join(f"sup ||E||_{nm} in [{b.lower:.6g}, {b.upper:.6g}]" for nm, b in norms)
    m2 = result.matching
    good = [nm for nm, b in norms if b.upper < 1.0 and not nm.startswith("Frobenius")] + \
           [nm for nm, b in norms if nm.startswith("Frobenius") and b.upper < 1.0]
    if good:
        checks.append(Check("matching", "pass", min(b.lower for _, b in norms), min(b.upper for _, b in norms), None,
                            f"certified < 1 in the {', '.join(good)} norm; {text}"))
    elif all(b.lower >= 1.0 for nm, b in norms if not nm.startswith("Frobenius")) and m2.value >= 1.0:
        checks.append(Check("matching", "fail", m2.value, None, _full_point(m2.argmax, opset),
                            f"sup ||E|| >= 1 (attained) in every norm checked: {text}; the witness is "
                            f"where the 2-norm reaches {m2.value:.6g}"))
    else:
        checks.append(Check("matching", "undecided", m2.value, None, None,
                            f"no norm certified < 1 within the budget: {text}"))
    # Scalar form (3-10).
    forms = [
        _form_check("scalar_form", "(3-10) needs sup ||E||_inf < 1", Einf.lower, Einf.upper,
                    Einf.witness, rho_req["scalar"]),
        _form_check("elementwise_form", "needs spectral radius of Ebar < 1", rad_lo, rad_hi,
                    None, rho_req["jointwise"]),
    ]

    # The design's rho against the pointwise condition (the least conservative
    # form): this is the `rho` check.
    br("pointwise_ratio", pointwise_lhs(Q, rho_d))
    refine(0.1 * budget)
    bratio = bounds["pointwise_ratio"]
    if bratio.upper <= 1.0:
        checks.append(Check("rho", "pass", bratio.lower, bratio.upper, None,
                            f"design rho {rho_d.tolist()} satisfies the pointwise form: max_i sup ratio_i <= "
                            f"{bratio.upper:.6g} <= 1 (certified)"))
    elif bratio.lower > 1.0:
        checks.append(Check("rho", "fail", bratio.lower, bratio.upper, _full_point(bratio.witness, opset),
                            f"design rho {rho_d.tolist()} is too small: the pointwise bound needs ratio <= 1, "
                            f"attained {bratio.lower:.6g} at the witness"))
    else:
        checks.append(Check("rho", "undecided", bratio.lower, bratio.upper, None,
                            f"ratio in [{bratio.lower:.6g}, {bratio.upper:.6g}] straddles 1"))

    # The least rho of the pointwise form: LP on points, certified, with the
    # certified search's worst points added until the certificate holds.
    notes = []
    if n <= 3 and not result.dynamics.has_friction:
        notes.append("E, D and M were certified on their compact (trigsimp-ed) graph, checked equal to the "
                     "derived model to 1e-9 at 256 sample points of the operating set (dracon.verify.compact)")
    elif result.dynamics.has_friction:
        notes.append("D includes joint friction (Coulomb by sign, enclosed by [-1, 1] across dq = 0); "
                     "E, D and M were certified on the derived graph")
    beta = np.asarray(result.beta, float)
    for rnd in range(_EXCHANGE_ROUNDS):
        a, B = lp_terms(ab, S, beta)
        lp = pointwise_lp(a, B)
        if not lp.feasible:
            rho_req["pointwise_lower"] = None
            forms.append(Check("pointwise_form", "fail", None, None, None,
                               f"the LP for the least rho is infeasible on {len(S)} operating points: no finite "
                               f"rho exists by the pointwise form at this beta"))
            break
        rho_req["pointwise_lower"] = lp.rho.tolist()
        # Grow the safety factor as rounds go: the certified rho is then a
        # little above the least one, and says by how much.
        factor = (1.001, 1.01, 1.03, 1.1)[rnd]
        cand = lp.rho * factor
        bc = br(f"pointwise_ratio_least_rho[{rnd}]", pointwise_lhs(Q, cand))
        if bc.upper <= 1.0:
            rho_req["pointwise"] = cand.tolist()
            forms.append(Check("pointwise_form", "pass", bc.lower, bc.upper, None,
                               f"certified sufficient rho = {np.round(cand, 6).tolist()} (least on {len(S)} points "
                               f"x {factor:g}); the design has {rho_d.tolist()}"))
            break
        S = np.vstack([S, bc.witness])
    else:
        forms.append(Check("pointwise_form", "undecided", None, None, None,
                           f"least rho on {len(S)} points {np.round(lp.rho, 6).tolist()} not certified "
                           f"after {_EXCHANGE_ROUNDS} rounds"))

    bl = []
    for g, jd in zip(result.joints, design.joints):
        f = boundary_layer(g, jd.rho, jd.delta)
        margin = _trajectory_margin(jd)
        bl.append({"joint": jd.name, "ultimate_bound": f.ultimate_bound, "gain": f.gain.tolist(),
                   "e_reach": f.e_reach, "box_margin": margin,
                   "within_operating_set": bool(f.ultimate_bound <= margin)})
        if f.ultimate_bound > margin:
            notes.append(
                f"joint {jd.name}: the ultimate bound ||e|| <= {f.ultimate_bound:.4g} exceeds the distance "
                f"{margin:.4g} from the desired trajectory to the edge of the operating box, so the guarantee "
                f"does not keep the state inside the set on which rho was verified (a smaller delta_i shrinks "
                f"the bound as sqrt(delta_i))")
    return VerifyResult(result, opset, bounds, rho_req, tuple(checks), tuple(forms), bl, notes,
                        time.perf_counter() - t_start)


def _eigen_bounds(engine, result, Q, lo, hi, gap, budget_, bounds, say):
    """Certified range of the eigenvalues of M over the position box.

    n = 2: the eigenvalues in closed form, tr/2 -+ sqrt(((M11 - M22)/2)^2 +
    M12^2), bracketed like every other quantity. n > 2: from the attained
    values of the design step, a bound L (U) is certified by showing every
    leading principal minor of M - L I (U I - M) positive over the box
    (Sylvester), with L = lambda_min / (1 + gap) and U = lambda_max (1 + gap).
    """
    n = result.design.n
    eig = result.eigen
    X = Q.X
    full = lambda qpt: np.r_[qpt, 0.5 * (lo[n:] + hi[n:])]
    if n == 2:
        M = Q.M
        half = 0.5 * (M[0, 0] + M[1, 1])
        rad = ca.sqrt(0.25 * (M[0, 0] - M[1, 1]) ** 2 + M[0, 1] ** 2)
        t = budget_.take()
        b = _bracket(engine, "lambda_max_M", half + rad, X, lo, hi, gap, t, hints=[full(eig.argmax)])
        bounds["lambda_max_M"] = b
        t = budget_.take()
        b = _bracket(engine, "neg", -(half - rad), X, lo, hi, gap, t, hints=[full(eig.argmin)])
        # An inf: the attained value is the upper end, the certified one the lower.
        bounds["lambda_min_M"] = Bound("lambda_min_M", -b.upper, -b.lower, b.witness, b.status, b.seconds)
    else:
        for name, att, sign, qpt in (("lambda_min_M", eig.min, 1.0, eig.argmin),
                                     ("lambda_max_M", eig.max, -1.0, eig.argmax)):
            t0 = time.perf_counter()
            g99 = 0.99 * gap  # a hair inside the target, so rounding cannot cross it
            L = att / (1 + g99) if sign > 0 else att * (1 + g99)
            S = sign * (Q.M - L * ca.SX.eye(n))
            minors = ca.vertcat(*[-ca.det(S[:k, :k]) / abs(L) ** k for k in range(1, n + 1)])
            Xr, sub, idx, _ = _restrict(minors, X, lo, hi)
            F = (getattr(engine, "VecFunction", None) or engine.IntervalFunction).from_expr(sub, Xr)
            res = engine.certify_le(F, lo[idx], hi[idx], -1e-12, output=list(range(n)),
                                    budget_s=budget_.take())
            cert = L if res.verdict == "pass" else (-math.inf if sign > 0 else math.inf)
            lo_b, hi_b = (cert, att) if sign > 0 else (att, cert)
            bounds[name] = Bound(name, lo_b, hi_b, full(qpt), "converged" if res.verdict == "pass" else "budget",
                                 time.perf_counter() - t0)
    for name in ("lambda_min_M", "lambda_max_M"):
        b = bounds[name]
        say(f"  {name}: [{b.lower:.8g}, {b.upper:.8g}] gap {b.gap:.2%} ({b.seconds:.2f} s, {b.status})")


def _trajectory_margin(jd):
    """Exact smallest distance of the desired state to the edge of the joint's box (PPoly roots)."""
    from dracon.design.trajectory import box_margin  # here, not at the top, to keep the merge with checks.py local

    return box_margin(jd.trajectory, jd.position, jd.velocity)


def _full_point(x, opset):
    x = np.asarray(x, float)
    if x.size == opset.lo.size:
        return x.tolist()
    # A q-only witness: complete with the centre of the other components.
    full = 0.5 * (opset.lo + opset.hi)
    full[: x.size] = x
    return full.tolist()


def _form_check(name, cond, lower, upper, witness, rho_hi):
    """Verdict on a form of the bound: does a finite rho exist by it?"""
    if lower is not None and lower >= 1.0:
        return Check(name, "fail", lower, upper, None if witness is None else witness.tolist(),
                     f"{cond}: attained {lower:.6g} >= 1, so no finite rho exists by this form")
    if rho_hi is not None:
        return Check(name, "pass", lower, upper, None,
                     f"{cond} holds (<= {upper:.6g}); it requires rho = {np.round(rho_hi, 6).tolist()} "
                     f"(certified sufficient)")
    return Check(name, "undecided", lower, upper, None,
                 f"{cond}: not decided within the budget (attained {lower:.6g})")
