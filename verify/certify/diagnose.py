"""Why a certified bound stayed infinite or a search did not close, and what would help.

A branch and bound ends with an infinite upper bound when the enclosure of
the objective is not finite on some cell it could not split away; it ends
with a finite but wide bracket when the budget ran out first. Neither says
why by itself. Here:

- :func:`diagnose_function` bisects the box into a fixed grid of test cells
  (seeded by nothing: the grid depends only on the box), runs the float
  tape's natural enclosure on them instruction by instruction, and names the
  first node whose enclosure is not finite while its operands are (a
  division by an interval containing 0, a sqrt or log reaching outside its
  domain, an overflow), with the sub-expression it computes and the range
  of the operand that left the domain;
- :func:`diagnose_inverse` does the same for the structured enclosures of
  ``M^-1`` (:mod:`dracon.verify.certify.inverse`): on how many test cells
  the Krawczyk test failed, and the smallest eigenvalue of ``M`` at their
  centres against that of the cells where it held;
- :func:`explain` turns a search's outcome and a diagnosis into one
  sentence: which quantity, what blew up, the work spent, what would help.

Nothing here decides a verdict or changes a bound: a diagnosis is an
explanation printed beside one (its test cells are coarser than the
search's, so "37 % of the test cells" is a measure of where, not a count of
the search's cells).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import casadi as ca
import numpy as np

from dracon.results import Result, jsonable, plain
from dracon.verify.certify import float_ops
from dracon.verify.certify.float_ops import K_BINARY, K_CONST, K_DIVC, K_IN, K_IPOW, K_MULC, K_OUT, K_UNARY

__all__ = ["Diagnosis", "grid_cells", "diagnose_function", "diagnose_inverse", "explain", "DIAGNOSIS_CELLS"]

#: test cells of one diagnosis (a grid: each dimension bisected about
#: log2(DIAGNOSIS_CELLS) / n times, widest first)
DIAGNOSIS_CELLS = 1024
_TEXT = 140  # longest sub-expression printed

_CAUSES = {
    ca.OP_DIV: "division by an interval containing 0",
    ca.OP_INV: "division by an interval containing 0 (a reciprocal)",
    ca.OP_SQRT: "sqrt of an interval reaching below 0",
    ca.OP_LOG: "log of an interval reaching 0 or below",
    ca.OP_POW: "negative power of an interval containing 0",
    ca.OP_CONSTPOW: "negative power of an interval containing 0",
}


@dataclass(frozen=True, repr=False)
class Diagnosis(Result):
    """Where the enclosures of a quantity are not finite.

    Attributes
    ----------
    cells : int
        Test cells (a grid over the box).
    per_dimension : int
        Largest number of pieces any dimension of the grid has.
    infinite : float
        Fraction of the test cells with no finite enclosure.
    cause : str
        What blew up first on most of them ("" if nothing did).
    node : str
        The sub-expression whose enclosure is not finite there.
    operand : str
        The operand that left the domain (the denominator, the sqrt
        argument, ...), "" when not applicable.
    operand_range : (float, float)
        Its enclosure over those cells (union).
    detail : str
        Anything else the diagnosis measured (e.g. eigenvalues of M).
    """

    cells: int
    per_dimension: int
    infinite: float
    cause: str
    node: str = ""
    operand: str = ""
    operand_range: tuple = (math.nan, math.nan)
    detail: str = ""

    def __post_init__(self):
        object.__setattr__(self, "infinite", plain(self.infinite))
        object.__setattr__(self, "operand_range", tuple(plain(float(v)) for v in self.operand_range))

    def headline(self):
        return f"{self.infinite:.0%} of {self.cells} test cells not finite"

    def text(self):
        """One clause: where and what blew up."""
        if self.infinite == 0:
            return f"the enclosure is finite on all {self.cells} test cells"
        s = (f"the enclosure is not finite on {self.infinite:.0%} of {self.cells} test cells "
             f"(the box cut into up to {self.per_dimension} pieces per dimension)")
        if self.cause:
            s += f": {self.cause}"
            if self.node:
                s += f" in {self.node}"
            if self.operand:
                lo, hi = self.operand_range
                s += f", where {self.operand} ranges over [{lo:.4g}, {hi:.4g}]"
        if self.detail:
            s += f"; {self.detail}"
        return s

    def summary(self):
        return self.text()

    def to_dict(self):
        return jsonable({"cells": self.cells, "per_dimension": self.per_dimension, "infinite": self.infinite,
                         "cause": self.cause, "node": self.node, "operand": self.operand,
                         "operand_range": list(self.operand_range), "detail": self.detail, "text": self.text()})


def grid_cells(lo, hi, count=DIAGNOSIS_CELLS):
    """A grid of about ``count`` cells covering the box (widest dimension bisected first).

    Returns
    -------
    L, H : (k, n) arrays
        k <= count cells; ``per_dimension`` pieces of the most-cut dimension.
    per_dimension : int
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pieces = np.ones(lo.size, dtype=int)
    width = hi - lo
    while np.prod(pieces) * 2 <= count and np.any(width > 0):
        d = int(np.argmax(np.where(width > 0, width / pieces, -1.0)))
        pieces[d] *= 2
    axes = [np.linspace(lo[d], hi[d], pieces[d] + 1) for d in range(lo.size)]
    grids = np.meshgrid(*[np.arange(p) for p in pieces], indexing="ij")
    idx = np.stack([g.ravel() for g in grids], axis=1)
    L = np.column_stack([axes[d][idx[:, d]] for d in range(lo.size)])
    H = np.column_stack([axes[d][idx[:, d] + 1] for d in range(lo.size)])
    # the last piece ends exactly at hi (linspace may round)
    return L, np.minimum(H, hi), int(pieces.max())


def _step(kind, a, b, w):
    """One instruction of a float tape: (result, operands)."""
    if kind == K_BINARY:
        ops = (w[a[0]], w[a[1]])
        return b(*ops), ops
    if kind == K_UNARY:
        return b(w[a]), (w[a],)
    if kind == K_MULC:
        return float_ops.mulc(w[a], b), (w[a],)
    if kind == K_DIVC:
        return float_ops.divc(w[a], b), (w[a],)
    if kind == K_IPOW:
        return float_ops.ipow(w[a], b), (w[a],)
    return w[a], (w[a],)  # assignment


def _finite(x, k):
    lo, hi = x
    return np.broadcast_to(np.isfinite(lo) & np.isfinite(hi), (k,))


class _Blowups:
    """First non-finite node per test cell of one tape run."""

    def __init__(self, tape, zlo, zhi):
        k = zlo.shape[1]
        w, writer = [None] * tape.nw, [-1] * tape.nw
        self.first = np.full(k, -1)
        self.crit = np.full(k, -1)  # instruction that computed the offending operand
        self.clo, self.chi = np.full(k, math.nan), np.full(k, math.nan)
        with np.errstate(all="ignore"):
            for idx, (kind, o, a, b) in enumerate(tape.ops):
                if kind == K_IN:
                    w[o], writer[o] = (zlo[a], zhi[a]), idx
                    continue
                if kind == K_CONST:
                    w[o], writer[o] = (a, a), idx
                    continue
                if kind == K_OUT:
                    continue
                res, ops = _step(kind, a, b, w)
                new = (self.first < 0) & ~_finite(res, k)
                for x in ops:
                    new &= _finite(x, k)
                if np.any(new):
                    self._record(new, idx, tape.codes[idx], kind, a, ops, writer, k)
                w[o], writer[o] = res, idx

    def _record(self, new, idx, code, kind, a, ops, writer, k):
        self.first[new] = idx
        j = 1 if code == ca.OP_DIV and kind == K_BINARY else 0
        slot = a[j] if kind == K_BINARY else a
        self.crit[new] = writer[slot]
        lo, hi = ops[j]
        self.clo[new] = np.broadcast_to(lo, (k,))[new]
        self.chi[new] = np.broadcast_to(hi, (k,))[new]


def _names(text, names):
    if names is None:
        return text
    return re.sub(r"\bx_(\d+)\b", lambda m: names[int(m.group(1))] if int(m.group(1)) < len(names) else m.group(0),
                  text)


def _short(sx, names):
    """The sub-expression as text when short, else its size and the variables it depends on."""
    t = _names(str(sx), names)
    if len(t) <= _TEXT:
        return t
    syms = ca.symvar(sx)
    size = ca.Function("size", syms, [sx]).n_nodes()  # SX itself has no node count
    return f"an expression of {size} nodes in {', '.join(sorted({_names(str(v), names) for v in syms}))}"


def diagnose_function(fun, lo, hi, output=None, names=None, cells=DIAGNOSIS_CELLS):
    """Where the natural float enclosure of ``fun`` is not finite on a grid over the box.

    Parameters
    ----------
    fun : FloatFunction
    lo, hi : (n,) arrays
    output : sequence of int, optional
        Outputs examined (default all); a cell counts as not finite when
        any of them is.
    names : list of str, optional
        (n,) names of the inputs, printed in place of ``x_i``.
    cells : int

    Returns
    -------
    Diagnosis
    """
    sel = tuple(range(fun.m)) if output is None else tuple(int(s) for s in output)
    L, H, per = grid_cells(lo, hi, cells)
    tape = fun.kernel(sel).val
    zlo, zhi = fun.input_arrays(L.T.copy(), H.T.copy())
    float_ops.check_fpu()
    b = _Blowups(tape, zlo, zhi)
    bad = b.first >= 0
    k = L.shape[0]
    if not np.any(bad):
        return Diagnosis(k, per, 0.0, "")
    vals, counts = np.unique(b.first[bad], return_counts=True)
    top = int(vals[np.argmax(counts)])
    code = tape.codes[top]
    cause = _CAUSES.get(code, f"overflow in {float_ops.OP_NAMES.get(code, code)}")
    nodes = fun.value_function(sel).instructions_sx()
    at = bad & (b.first == top)
    crit = int(np.bincount(b.crit[at] + 1).argmax()) - 1
    operand = _short(nodes[crit], names) if code in _CAUSES and crit >= 0 else ""
    rng = (float(np.nanmin(b.clo[at])), float(np.nanmax(b.chi[at]))) if operand else (math.nan, math.nan)
    return Diagnosis(k, per, float(np.mean(bad)), cause, _short(nodes[top], names), operand, rng)


def diagnose_inverse(problem, lo, hi, cells=DIAGNOSIS_CELLS):
    """Where the Krawczyk-type enclosure of ``M^-1`` fails on a grid over the box.

    Parameters
    ----------
    problem : object
        With ``krawczyk_test(lo, hi) -> (ok, Mc)``: per cell, whether M^-1
        has a finite enclosure (the test ``|| |I - C [M]| ||_inf < 1`` on the
        hull, or the centred test of
        :func:`dracon.verify.certify.inverse.centred_inverse`), and M at the
        centre ((k, p, p) floats); see :class:`dracon.verify.certify.inverse.InverseProblem`.
    lo, hi : (n,) arrays
    cells : int

    Returns
    -------
    Diagnosis
    """
    L, H, per = grid_cells(lo, hi, cells)
    ok, Mc = problem.krawczyk_test(L, H)
    k = L.shape[0]
    bad = ~ok
    if not np.any(bad):
        return Diagnosis(k, per, 0.0, "")
    lam = np.linalg.eigvalsh(0.5 * (Mc + np.swapaxes(Mc, 1, 2)))[:, 0]
    detail = f"lambda_min(M) at their centres is {np.min(lam[bad]):.3g} to {np.max(lam[bad]):.3g}"
    if np.any(ok):
        detail += f" (where the test held: {np.min(lam[ok]):.3g} to {np.max(lam[ok]):.3g})"
    est = getattr(getattr(problem, "Menc", None), "centred_estimate", None)
    if est is not None:
        cells_needed, pieces = est(lo, hi)
        if math.isfinite(cells_needed):
            detail += (f"; the centred test needs, from M's first-order variation alone (in the frame of its "
                       f"Cholesky factor, at 256 seeded points), about {cells_needed:.2g} cells "
                       f"(median pieces per box dimension: {', '.join(f'{v:.3g}' for v in pieces)}), more with "
                       "its remainder; what would help: a larger lambda_min(M) (e.g. the motors' armature, from a "
                       "published source) or a smaller operating box (on franka-panda's box the Taylor centred "
                       "form needs about 8e8 cells, a bottom-up LDL^T enclosure of M^-1, "
                       "tools/probe_schur_inverse.py, about 1e10, and the articulated-body recursion, "
                       "tools/probe_aba_inverse.py, does no better)")
    menc = getattr(problem, "Menc", None)
    form = ("M(c) + sum_t dM/dx_t(c) (x_t - c_t) + the exact Hessian term and a third-order remainder"
            if menc is not None and menc.taylor is not None else "M(c) + sum_t [dM/dx_t] (x_t - c_t)")
    return Diagnosis(k, per, float(np.mean(bad)),
                     "the enclosure of M^-1 is unbounded: the Krawczyk contraction failed "
                     "(|| |I - C [M]| ||_inf >= 1: [M] too wide for its smallest eigenvalue) and so did "
                     f"the centred test ({form} in the frame of M(c)'s Cholesky "
                     "factor: the cell too wide for M's relative variation there)", detail=detail)


def explain(name, lower, upper, gap, work, reason, diagnosis=None, box=""):
    """One sentence: why a bound is not certified within the gap, and what would help.

    Parameters
    ----------
    name : str
        The quantity.
    lower, upper : float
        Its bracket (attained, certified).
    gap : float
        The target relative gap.
    work : int
        Cells spent.
    reason : str
        Why the search stopped ("work budget", "time cap", ...).
    diagnosis : Diagnosis, optional
        Where the enclosure is not finite (for an infinite ``upper``).
    box : str
        The box's variables, named (printed in the advice).

    Returns
    -------
    str
        "" when the bracket is within the gap.
    """
    rel = (upper - lower) / max(abs(lower), 1e-300)
    if math.isfinite(upper) and rel <= gap:
        return ""
    stop = reason or "the search ended"
    # Stopped by the clock, the search had work left: the cap is what to raise, not --work.
    capped = f"a larger --max-seconds, or none ({work} cells were spent before the cap)" if "time cap" in stop else None
    if not math.isfinite(upper):
        what = f"{name}: no finite upper bound after {work} cells ({stop})"
        if diagnosis is not None:
            what += f"; {diagnosis.text()}"
        more = capped or f"more --work ({work} cells were spent; the search splits the cells where it blows up)"
        help_ = ("would help: a smaller box" + (f" (narrower ranges of {box})" if box else "")
                 + f", {more}, or a model whose expression avoids the blow-up (e.g. the structured inverse for n > 3)")
    else:
        what = f"{name}: gap {rel:.2%} > {gap:.2%} after {work} cells ({stop})"
        more = capped or f"more --work ({work} cells were spent)"
        help_ = f"would help: {more}, a larger --gap, or a smaller box" + (f" ({box})" if box else "")
    return f"{what}; {help_}"
