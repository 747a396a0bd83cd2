"""Results of ``dracon codegen --check``: one Check per proof, a CheckReport for all.

Metrics and tolerances (stated once, used by every check):

- back-to-back (law, trajectory, plant): for each input class and output,
  max |C - CasADi| / max |CasADi| over the class (the output's scale in
  that class; an output that is exactly 0 in a class must be exactly 0);
  the figure reported is the largest over classes and outputs. Tolerances
  1e-12 (double) and 1e-5 (float; 1e-4 for the plant, whose mass-matrix
  solve loses more digits in float).
- software in the loop: the example (controller + generated plant, RK4)
  against the Python sampled-data run, max |C - Python| / max |Python| per
  signal (q, dq, w, tau); tolerance 1e-9 (double only). Both loops read the
  true state (the ideal drive: a ``[drive]`` table's encoder, velocity
  estimate and delay are the hardware's). Agreement within the tolerance
  passes; a disagreement is UNDECIDED (not passed) when the Python run
  does not reproduce itself to the tolerance at 10x looser cvodes
  tolerances (a chattering loop), a failure otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dracon.results import Result, jsonable

__all__ = ["Check", "CheckReport", "rel_error", "TOLERANCE", "SIL_TOLERANCE"]

TOLERANCE = {"double": {"law": 1e-12, "desired": 1e-12, "plant": 1e-12},
             "float": {"law": 1e-5, "desired": 1e-5, "plant": 1e-4}}
SIL_TOLERANCE = 1e-9


@dataclass(frozen=True, repr=False)
class Check(Result):
    """One check: its name, verdict, measured value and tolerance, and what it did."""

    name: str
    passed: bool
    detail: str
    value: float | None = None
    tolerance: float | None = None

    def headline(self):
        return f"{self.name}: {'pass' if self.passed else 'FAIL'}"

    def summary(self):
        v = "" if self.value is None else f" {self.value:.3g}"
        t = "" if self.tolerance is None else f" (<= {self.tolerance:g})"
        return f"[{'pass' if self.passed else 'FAIL'}] {self.name}:{v}{t}  {self.detail}"

    def to_dict(self):
        return jsonable({"name": self.name, "passed": self.passed, "value": self.value,
                         "tolerance": self.tolerance, "detail": self.detail})


@dataclass(frozen=True, repr=False)
class CheckReport(Result):
    """Every check of one generated file set.

    Attributes
    ----------
    prefix, precision, target : str
    checks : tuple of Check
    sizes : tuple of dict
        Cortex-M4 only: per controller object, ``file``, ``flash`` (text +
        data, bytes), ``ram`` (data + bss), ``stack`` (largest frame,
        bytes), ``library`` (bytes of libm / libgcc functions it calls,
        measured in a linked image).
    """

    prefix: str
    precision: str
    target: str
    checks: tuple
    sizes: tuple = ()

    @property
    def passed(self):
        return all(c.passed for c in self.checks)

    def headline(self):
        return f"{self.prefix} {self.precision} {self.target}: {sum(c.passed for c in self.checks)}/" \
               f"{len(self.checks)} checks pass"

    def summary(self):
        lines = [f"codegen check of {self.prefix} ({self.precision}, {self.target}): "
                 f"{'PASS' if self.passed else 'FAIL'}"]
        lines += ["  " + c.summary() for c in self.checks]
        for s in self.sizes:
            lines.append(f"  cortex-m4 {s['file']}: flash {s['flash']} B (+ {s['library']} B of library "
                         f"functions), RAM {s['ram']} B, stack {s['stack']} B"
                         + (f"; step + library {s['step']} B" if s["step"] else ""))
        if self.sizes and self.precision == "double":
            lines.append("  (double on the single-precision FPU of a Cortex-M4F calls soft-double helpers: "
                         "use --precision float)")
        return "\n".join(lines)

    def to_dict(self):
        return jsonable({"prefix": self.prefix, "precision": self.precision, "target": self.target,
                         "passed": self.passed, "checks": [c.to_dict() for c in self.checks],
                         "sizes": list(self.sizes)})


def rel_error(C, R):
    """max over columns of max |C - R| / max |R| (exactly 0 required where R is all 0)."""
    worst = 0.0
    for j in range(R.shape[1]):
        scale = float(np.max(np.abs(R[:, j]))) if len(R) else 0.0
        diff = float(np.max(np.abs(C[:, j] - R[:, j]))) if len(R) else 0.0
        worst = max(worst, diff / scale if scale > 0 else (0.0 if diff == 0 else np.inf))
    return worst


