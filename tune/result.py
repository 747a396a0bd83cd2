"""What ``dracon tune`` returns: :class:`TuneResult`, its front and its verdict text."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dracon.design.law import initial_integral
from dracon.design.synthesis import W0_DEVIATION
from dracon.results import Result, jsonable

__all__ = ["TuneResult", "pareto", "Finding"]


def pareto(points):
    """Indices of the non-dominated points (both coordinates smaller is better).

    Parameters
    ----------
    points : sequence of (float, float)

    Returns
    -------
    list of int
        Sorted by the first coordinate.
    """
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    out, best = [], float("inf")
    for i in order:
        if points[i][1] < best:
            out.append(i)
            best = points[i][1]
    return out


@dataclass(frozen=True)
class Finding:
    """A numbered statement about the method, with the numbers behind it."""

    code: str
    message: str

    def to_dict(self):
        return {"code": self.code, "message": self.message}


@dataclass(frozen=True, repr=False)
class TuneResult(Result):
    """Outcome of ``dracon tune``.

    Attributes
    ----------
    case : str
    spec : TuneSpec
    met : bool
        The chosen design meets the specification at every corner.
    chosen : Evaluation or None
        With the final rho (point exchange at the search's beta).
    design : DesignResult or None
        The chosen design.
    beta : (n,) array
    baseline_peak : tuple of tuple of float
        Computed-torque baseline's peak |tau| per joint at each corner (the
        order of ``chosen.runs``), N m.
    integral_off : tuple of CornerRun
        The chosen design at every corner without the integral signal (3-5).
    closing : CornerRun or None
        The chosen design with delta at the closure check's largest closing
        delta, sampled at the nominal corner: what the certificate's delta does.
    certificate : dict
        ``verify`` (the checks' verdicts, or the reason they were not run),
        ``closure`` (verdict and per-joint numbers) of the chosen design.
    evaluations : tuple of Evaluation
    front : tuple of int
        Indices into ``evaluations``: error vs peak torque over its limit
        (:func:`dracon.tune.tuning.torque_key`; complete ones).
    front_bound : tuple of int
        Indices: error vs certified ultimate bound (complete ones).
    findings : tuple of Finding
    message : str
        Plain verdict: met, or which constraint binds and what the closest achieves.
    wall_time_s : float
    written : str or None
        Where ``--write`` wrote the chosen design.
    search : dict
        The search's sizes (``explore``, ``polish``, ``ridge``): with the spec, what
        reproduces the result.
    """

    case: str
    spec: object
    met: bool
    chosen: object
    design: object
    beta: object
    baseline_peak: tuple
    integral_off: tuple
    closing: object
    certificate: dict
    evaluations: tuple
    front: tuple
    front_bound: tuple
    findings: tuple
    message: str
    wall_time_s: float
    written: str | None = None
    search: dict = field(default_factory=dict)

    def headline(self):
        return f"{self.case}: {'met' if self.met else 'NOT met'}, {len(self.evaluations)} candidates"

    def to_dict(self):
        ch = self.chosen
        return jsonable({
            "case": self.case, "spec": self.spec.to_dict(), "met": self.met, "message": self.message,
            "beta": self.beta, "baseline_peak_torque": self.baseline_peak,
            "chosen": ch.to_dict() if ch is not None else None,
            "integral_off": [r.to_dict() for r in self.integral_off],
            "closing_delta_run": self.closing.to_dict() if self.closing is not None else None,
            "certificate": self.certificate,
            "findings": [f.to_dict() for f in self.findings],
            "front": list(self.front), "front_bound": list(self.front_bound),
            "candidates": [e.to_dict() for e in self.evaluations],
            "wall_time_s": self.wall_time_s, "written": self.written, "search": self.search,
            **self._w0(),
        })

    def _w0(self):
        """``w0`` (per joint, N m) and its note when the chosen design's w(0) is not 0 (else nothing)."""
        if self.design is None:
            return {}
        w0 = initial_integral(self.design)
        return {"w0": w0.tolist(), "w0_note": W0_DEVIATION} if np.any(w0 != 0.0) else {}

    def summary(self):
        from .report import summary_lines

        return "\n".join(summary_lines(self))
