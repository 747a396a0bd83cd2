"""What ``dracon verify`` returns: the bounds, the checks and their verdicts.

:class:`Bound` is one workspace sup bracketed by an attained value and a
certified upper end; :class:`Check` one condition of the method with its
verdict, numbers and witness; :class:`VerifyResult` the whole run, with
its summary text and JSON. Computed by :mod:`dracon.verify.checks`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dracon.results import Result, jsonable, plain

from .closure import closure_lines
from .witness import witness_coordinates, witness_text

__all__ = ["Bound", "Check", "VerifyResult", "CHECK_NAMES", "FORM_NAMES"]

CHECK_NAMES = ("reference_model", "lyapunov", "matching", "rho", "closure")
FORM_NAMES = ("scalar_form", "elementwise_form", "pointwise_form")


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
        "converged", "budget" (the work ran out first) or "time cap"
        (stopped, or not started, because ``max_seconds`` had passed; the
        bracket is the one reached, certified all the same: inf if nothing
        was bounded), or "decided" (a round of the pointwise form's least rho,
        :mod:`dracon.verify.exchange`: the search stopped once it decided
        whether the quantity is <= 1, so the bracket is not at the gap).
    seconds : float
        Elapsed wall time (reported, never decides anything).
    work : int
        Cells the certified branch and bound evaluated for this quantity.
    arithmetic : str
        "float" (outward-rounded float64), "arb" (arb balls), or how the
        bound was obtained when no branch and bound ran ("exact", "derived").
    why : str
        When the bound is infinite or its gap above the target: what blew
        up or ran out, the work spent and what would help
        (:func:`dracon.verify.certify.diagnose.explain`); "" otherwise.
    """

    name: str
    lower: float
    upper: float
    witness: np.ndarray
    status: str
    seconds: float
    work: int = 0
    arithmetic: str = ""
    why: str = ""

    @property
    def gap(self):
        """(upper - lower) / max(|lower|, 1e-300)."""
        return (self.upper - self.lower) / max(abs(self.lower), 1e-300)

    def gap_text(self):
        """The gap as a percentage; "-" for a difference that is 0 up to rounding (compact vs
        derived); for a decision (status "decided", the pointwise form's rounds), what it
        decided: "<= 1" or "> 1" (its bracket stops there, not at the gap)."""
        if self.name.startswith("compact_vs_derived") or self.upper == 0:
            return "-"
        if self.status == "decided":
            return "<= 1" if self.upper <= 1.0 else "> 1" if self.lower > 1.0 else f"{self.gap:.2%}"
        return f"{self.gap:.2%}"

    def __post_init__(self):
        for k in ("lower", "upper", "seconds"):
            object.__setattr__(self, k, plain(getattr(self, k)))

    def headline(self):
        return f"{self.name}: [{self.lower:.8g}, {self.upper:.8g}] {self.gap_label()}, {self.status}"

    def gap_label(self):
        """``gap 0.93%`` (or ``gap -``), or for a decision ``decided <= 1`` / ``decided > 1``."""
        word = "decided" if self.status == "decided" and self.gap_text()[0] in "<>" else "gap"
        return f"{word} {self.gap_text()}"

    def summary(self):
        return f"{self.headline()} ({self.seconds:.2f} s)"

    def to_dict(self):
        return jsonable({
            "name": self.name,
            "lower": self.lower,
            "upper": self.upper,
            "gap": self.gap,
            "witness": self.witness,
            "witness_coordinates": witness_coordinates(self.witness),
            "status": self.status,
            "seconds": self.seconds,
            "work": self.work,
            "arithmetic": self.arithmetic,
            "why": self.why,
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
    why : str
        For an undecided verdict: what kept it undecided and what would help.
    """

    name: str
    verdict: str
    lower: float | None
    upper: float | None
    witness: list | None
    message: str
    why: str = ""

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
        line = f"[{self.verdict.upper():>9}] {self.name}: {self.message}"
        if witness_coordinates(self.witness) is not None:
            line += f"\n              witness: {witness_text(self.witness)}"
        if self.why:
            line += f"\n              why: {self.why}"
        return line

    def to_dict(self):
        return jsonable({
            "name": self.name,
            "verdict": self.verdict,
            "lower": self.lower,
            "upper": self.upper,
            "gap": self.gap,
            "witness": self.witness,
            "witness_coordinates": witness_coordinates(self.witness),
            "message": self.message,
            "why": self.why,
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
    notes : list of str
    seconds : float
    closure : ClosureResult or None
        The closure check's details per joint (:mod:`dracon.verify.closure`):
        whether each joint's invariant V-level set stays inside its boxes.
    time_capped : bool
        Some quantity stopped short, or was not started, because the
        ``max_seconds`` cap had passed (its status is "time cap").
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
    closure: object = None
    time_capped: bool = False

    @property
    def passed(self):
        return all(c.verdict == "pass" for c in self.checks)

    def _rho_lines(self):
        """The rho table: each form's least sufficient rho, its necessary one, and the design's rho."""
        rr = self.rho_required
        fmt = lambda v: "[" + ", ".join(f"{x:.6g}" for x in v) + "]"
        lines = ["rho required by each form: sufficient (from certified upper bounds) / necessary "
                 "(from attained values):"]
        for form in ("scalar", "jointwise", "pointwise"):
            hi, lo = rr[form], rr[form + "_lower"]
            if hi is not None:
                left = fmt(hi)
            elif lo is None:
                left = "no finite rho"
            else:
                # A finite necessary rho but none certified: undecided, not "none exists".
                left = "least rho not certified" if form == "pointwise" else "not certified"
            right = "no finite rho" if lo is None else fmt(lo)
            lines.append(f"  {form:<10} {left}  /  {right}")
        rho_d = [j.rho for j in self.design.design.joints]
        rho_check = next((c for c in self.checks if c.name == "rho"), None)
        if rho_check is None:
            lines.append(f"  design rho {rho_d}")
        elif rho_check.verdict == "pass":
            lines.append(f"  design rho {rho_d}: certified sufficient by the pointwise form (the rho check, "
                         f"max ratio <= {rho_check.upper:.6g})")
        else:
            lines.append(f"  design rho {rho_d}: {rho_check.verdict} by the pointwise form (the rho check)")
        return lines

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
            "closure": self.closure,
            "passed": self.passed,
            "seconds": self.seconds,
            "time_capped": self.time_capped,
        })

    def summary(self):
        lines = [f"verify {self.design.design.name}: beta = {self.design.beta.tolist()}", ""]
        lines.append("every sup: lower = attained at a point of the set, upper = certified enclosure")
        lines.append("(lambda_min_M and mu_min_BMB are infs: there the lower end is certified and the upper attained;")
        lines.append(" work = cells of the certified branch and bound; arithmetic = how the certified end was computed)")
        lines.append(f"{'quantity':<29} {'lower':>16} {'upper':>16} {'gap':>8} {'work':>7}  arithmetic")
        for b in self.bounds.values():
            lines.append(f"{b.name:<29} {b.lower:>16.8g} {b.upper:>16.8g} {b.gap_text():>8} {b.work:>7}  "
                         f"{b.arithmetic}")
        whys = [b.why for b in self.bounds.values() if b.why]
        if whys:
            lines.append("")
            lines.append("why some bounds are infinite or wider than the gap:")
            lines += [f"  {w}" for w in whys]
        lines.append("")
        lines += self._rho_lines()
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
            lines += [f"  {x}" for x in c.summary().splitlines()]
        for note in self.notes:
            lines.append(f"  note: {note}")
        if self.closure is not None:
            lines.append("")
            lines += closure_lines(self.closure)
        lines.append("")
        lines.append("checks:")
        names = [j.name for j in self.design.design.joints]
        for c in self.checks:
            lines.append(f"  {c.summary()}")
            if witness_coordinates(c.witness) is not None:
                lines[-1] = f"  {c.summary().splitlines()[0]}"
                lines.append(f"              witness: {witness_text(c.witness, names)}")
                if c.why:
                    lines.append(f"              why: {c.why}")
        lines.append("")
        lines.append("all checks pass" if self.passed else "NOT all checks pass")
        return "\n".join(lines)
