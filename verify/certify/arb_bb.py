"""Branch and bound over boxes: :func:`certified_max`, :func:`certify_le`.

Part of :mod:`dracon.verify.certify.arb_engine` (see there for what is proved). The
box is bisected into cells bounded by
:mod:`dracon.verify.certify.arb_cell`; cells are pruned against a certainly
attained value (or, for :func:`certify_le`, the threshold) and by the
monotonicity test, and the witness is re-checked with CasADi's own float
evaluation. Results are :class:`MaxResult` and :class:`LeResult`.
"""

from __future__ import annotations

import heapq
import math
import time

import numpy as np
from flint import arb, ctx

from dracon.verify.certify.results import DEFAULT_WORK, LeResult, MaxResult
from dracon.verify.certify.arb_cell import METHODS, cell_bounds
from dracon.verify.certify.arb_ops import (
    INF,
    nearest_float,
    arb_lower_float,
    arb_upper_float,
    to_arb,
)
from dracon.verify.certify.arb_tape import check_box, select_outputs

__all__ = ["certified_max", "certified_max_abs", "certify_le"]



def objective_float(fun, sel, absolute, x):
    y = fun.eval_float(x)[list(sel)]
    if absolute:
        y = np.abs(y)
    return float(np.max(y)) if np.all(np.isfinite(y)) else math.nan


def _run(fun, lo, hi, sel, absolute, mode, gap, tiny, work, max_seconds, hints, progress, thr, method):
    """Branch and bound shared by :func:`certified_max` (mode "max") and
    :func:`certify_le` (mode "le", ``thr = (T_lo, T_hi, T_float)``)."""
    kern = fun.kernel(sel)
    lo, hi = check_box(fun, lo, hi)
    n = fun.n
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}")
    t0 = time.perf_counter()
    down = arb_lower_float
    units = {}
    best = [-INF, None]  # certainly attained value, its point
    state = dict(fail=None, arb_only=0)

    def point_values(yc, x):
        """Update the best attained value from enclosures at the point x."""
        vals = [abs(v) for v in yc] if absolute else yc
        for v in vals:
            if not v.is_finite():
                continue
            lv = down(v)
            if lv > best[0]:
                best[0], best[1] = lv, list(x)
            if mode == "le" and state["fail"] is None and v > thr[3]:
                # certainly above the threshold in arb; confirm in floats
                vf = objective_float(fun, sel, absolute, x)
                if vf > thr[2]:
                    state["fail"] = (list(x), vf, lv)
                else:
                    state["arb_only"] += 1

    box_lo, box_hi = lo, hi
    stats = dict(mono_drop=0, mono_face=0)
    use_mono = method == "taylor" and kern.smooth

    def monotone(L, U, mono, clo, chi):
        """Monotonicity test: "keep", "drop" or (i, side) to keep one face.

        If on the (closed) cell the objective certainly increases along
        +/- e_i (gradient sign certain) and the face it increases towards is
        not on the box boundary, no maximizer of the box lies in the cell:
        it can be dropped. If that face is on the box boundary, the cell's
        maximum is on that face.
        """
        face = None
        for k in range(len(L)):
            m = mono[k]
            if m is None:
                return "keep"
            if absolute:
                if L[k] > 0:
                    sk = 1
                elif U[k] < 0:
                    sk = -1
                else:
                    return "keep"
            else:
                sk = 1
            excluded = False
            for i, sg in m:
                if sg * sk > 0:
                    if chi[i] < box_hi[i]:
                        excluded = True
                        break
                    face = face or (i, 1)
                else:
                    if clo[i] > box_lo[i]:
                        excluded = True
                        break
                    face = face or (i, -1)
            if not excluded:
                return face if (len(L) == 1 and face is not None) else "keep"
        return "drop"

    def evaluate(clo, chi):
        L, U, yc, c, score, mono = cell_bounds(fun, kern, clo, chi, method, units)
        if absolute:
            u = max(max(uk, -lk) for lk, uk in zip(L, U))
        else:
            u = max(U)
        point_values(yc, c)
        act = monotone(L, U, mono, clo, chi) if use_mono else "keep"
        return u, score, act

    if hints is not None:
        H = np.atleast_2d(np.asarray(hints, dtype=float))
        if H.shape[1] != n:
            raise ValueError(f"lower_hint points must have {n} coordinates")
        for h in H:
            if not np.all(np.isfinite(h)):
                continue
            h = np.minimum(np.maximum(h, lo), hi)  # projected into the box
            xs = [float(v) for v in h]
            point_values(kern.val([arb(v) for v in xs] + fun.params), xs)

    seq = 0
    cells = 0
    heap = []

    def add(clo, chi, u_par):
        """Evaluate a cell and queue it (after pruning and the monotonicity test)."""
        nonlocal seq, cells, pruned_u
        while True:
            u, sc, act = evaluate(clo, chi)
            cells += 1
            u = min(u, u_par)  # the parent's bound holds on the child too
            if act == "drop":
                stats["mono_drop"] += 1
                return
            if act == "keep":
                break
            i, side = act  # the cell's maximum is on its face at the box boundary
            stats["mono_face"] += 1
            clo, chi = list(clo), list(chi)
            if side > 0:
                clo[i] = chi[i]
            else:
                chi[i] = clo[i]
            u_par = u
        if mode == "le":
            if u <= thr[0]:
                pruned_u = max(pruned_u, u)
                return
        elif u <= best[0]:
            return
        seq += 1
        # highest bound first; among equal bounds the smallest cell (a dive
        # into saturated regions such as a thin spike finds witnesses fast)
        size = sum(b - a for a, b in zip(clo, chi))
        heapq.heappush(heap, (-u, size, seq, clo, chi, sc))

    stuck_u = -INF  # max bound of cells that doubles cannot split further
    stuck_n = 0
    pruned_u = -INF  # (le mode) max bound of cells discarded as <= threshold
    add(lo, hi, INF)
    status = "budget"
    reason = ""
    last_report = t0

    def current_upper():
        top = -heap[0][0] if heap else -INF
        return max(top, stuck_u, best[0], pruned_u)

    while True:
        if mode == "max":
            upper = current_upper()
            if math.isfinite(upper) and best[0] > -INF:
                if upper - best[0] <= gap * max(abs(best[0]), tiny):
                    status = "converged"
                    break
        elif state["fail"] is not None:
            reason = "witness certain in arb and confirmed in floats"
            break
        if not heap:
            break
        if cells >= work:
            reason = "work budget"
            break
        now = time.perf_counter()
        if max_seconds is not None and now - t0 > max_seconds:
            reason = "time cap"
            break
        if progress is not None and now - last_report > 0.25:
            last_report = now
            progress(dict(lower=best[0], upper=current_upper(), cells=cells, elapsed=now - t0))
        negu, _, _, clo, chi, score = heapq.heappop(heap)
        u_par = -negu
        if mode == "max" and u_par <= best[0]:
            continue  # max over this cell <= an attained value
        if mode == "le" and u_par <= thr[0]:
            pruned_u = max(pruned_u, u_par)
            continue
        # the splittable dimension with the largest score, among those the
        # objective depends on
        order = sorted(kern.deps, key=lambda i: (score[i], chi[i] - clo[i]), reverse=True)
        d = None
        for i in order:
            a, b = clo[i], chi[i]
            mid = 0.5 * (a + b)
            if a < mid < b:
                d = i
                break
        if d is None:
            stuck_u = max(stuck_u, u_par)
            stuck_n += 1
            continue
        for half in (0, 1):
            nlo, nhi = list(clo), list(chi)
            if half == 0:
                nhi[d] = mid
            else:
                nlo[d] = mid
            add(nlo, nhi, u_par)
    return dict(
        kern=kern,
        best=best,
        upper=current_upper(),
        cells=cells,
        open=len(heap) + stuck_n,
        stuck=stuck_n,
        elapsed=time.perf_counter() - t0,
        status=status,
        reason=reason,
        fail=state["fail"],
        heap_empty=not heap,
        arb_only=state["arb_only"],
        **stats,
    )


def _recheck(fun, sel, absolute, x, upper):
    """Independent re-check of the witness with CasADi's float evaluation.

    The float value must agree with the arb enclosure at the point (a
    mismatch means the tape does not compute CasADi's function) and must not
    exceed the certified upper bound.
    """
    if x is None:
        return math.nan
    vf = objective_float(fun, sel, absolute, x)
    if not math.isfinite(vf):
        return vf
    balls = fun.kernel(sel).val([arb(float(v)) for v in x] + fun.params)
    balls = [abs(b) for b in balls] if absolute else balls
    lo_b = max(arb_lower_float(b) for b in balls)
    up_b = max(arb_upper_float(b) for b in balls)
    tol = 1e-8 * max(1.0, abs(vf)) + 10 * (up_b - lo_b)
    if not (lo_b - tol <= vf <= up_b + tol):
        raise RuntimeError(
            f"inconsistent evaluators at {x}: CasADi float {vf!r}, arb [{lo_b!r}, {up_b!r}]"
        )
    if vf > upper + tol:
        raise RuntimeError(
            f"inconsistent certificate: float value {vf!r} at {x} exceeds the "
            f"certified upper bound {upper!r}"
        )
    return vf


def certified_max(
    fun,
    lo,
    hi,
    *,
    output=None,
    absolute=False,
    gap=1e-2,
    tiny=1e-12,
    work=DEFAULT_WORK,
    max_seconds=None,
    lower_hint=None,
    progress=None,
    method="taylor",
    prec=53,
):
    """Certified maximum of an output (or the max of several) over a box.

    Parameters
    ----------
    fun : ArbFunction
    lo, hi : array_like
        (n,) box corners (doubles). A zero-width dimension is a fixed value.
    output : int, str, sequence or None
        Output index / label; a sequence means the objective is the max
        over those outputs; None requires a scalar function.
    absolute : bool
        Maximize ``|y_k|`` instead of ``y_k``.
    gap : float
        Stop when ``upper - lower <= gap * max(|lower|, tiny)``.
    tiny : float
        Floor of the gap scale (absolute tolerance ``gap * tiny`` near 0).
    work : int
        Most cells to evaluate (the deterministic budget).
    max_seconds : float or None
        Optional wall-clock cap on top of ``work`` (None: none).
    lower_hint : array_like, optional
        (k, n) or (n,) points (e.g. from an optimizer), projected into the
        box, whose values seed the attained lower bound.
    progress : callable, optional
        Called about every 0.25 s with a dict (lower, upper, cells, elapsed).
    method : {"taylor", "affine", "centred", "natural"}
        Cell enclosure (see :meth:`ArbFunction.enclose`). With
        ``"taylor"`` a monotonicity test also discards cells on which the
        objective certainly increases towards a neighbouring cell.
    prec : int
        arb working precision in bits during the run (python-flint's global
        ``ctx.prec`` is restored afterwards); it affects tightness and speed,
        never soundness.

    Returns
    -------
    MaxResult
    """
    sel = select_outputs(fun, output)
    if output is None and fun.m != 1:
        raise ValueError(f"the function has {fun.m} outputs: choose output=")
    with ctx.workprec(int(prec)):
        r = _run(
            fun, lo, hi, sel, absolute, "max", gap, tiny, work, max_seconds, lower_hint, progress, None,
            method,
        )
        lower, x = r["best"]
        upper = r["upper"]
        vf = _recheck(fun, sel, absolute, x, upper)
    notes = []
    if r["stuck"]:
        notes.append(f"{r['stuck']} cell(s) reached the resolution of doubles")
    if not math.isfinite(upper):
        notes.append("no finite enclosure on some cell (singularity or domain error?)")
    if method in ("taylor", "centred") and not r["kern"].smooth:
        notes.append("graph has jumps: mean-value / second-order forms off")
    if r["mono_drop"] or r["mono_face"]:
        notes.append(
            f"monotonicity test: {r['mono_drop']} cell(s) dropped, "
            f"{r['mono_face']} reduced to a face of the box"
        )
    g = upper - lower if x is not None else INF
    return MaxResult(
        lower=lower,
        upper=upper,
        x=None if x is None else np.array(x),
        value_float=vf,
        gap=g,
        rel_gap=g / max(abs(lower), tiny) if x is not None else INF,
        cells=r["cells"],
        open_cells=r["open"],
        elapsed=r["elapsed"],
        status=r["status"],
        output=sel,
        absolute=absolute,
        method=method,
        notes=notes,
    )


def certified_max_abs(fun, lo, hi, **kw):
    """Certified maximum of ``|y|`` (symmetric bound ``max(U, -L)`` per cell).

    Same parameters and result as :func:`certified_max` with
    ``absolute=True``.
    """
    return certified_max(fun, lo, hi, absolute=True, **kw)


def certify_le(
    fun,
    lo,
    hi,
    threshold,
    *,
    output=None,
    absolute=False,
    work=DEFAULT_WORK,
    max_seconds=None,
    lower_hint=None,
    progress=None,
    method="taylor",
    prec=53,
):
    """Decide whether the objective is <= ``threshold`` on the whole box.

    Parameters
    ----------
    fun : ArbFunction
    lo, hi : array_like
        (n,) box corners.
    threshold : float, int, str or Fraction
        Entered exactly (:func:`to_arb`).
    output, absolute, work, max_seconds, lower_hint, progress, method, prec
        As in :func:`certified_max`.

    Returns
    -------
    LeResult
        ``"pass"`` only if every cell of a cover of the box has a certified
        upper bound <= threshold; ``"fail"`` only with a point of the box
        whose value is certainly > threshold in arb and > threshold in
        CasADi floats; otherwise ``"undecided"``.
    """
    sel = select_outputs(fun, output)
    if output is None and fun.m != 1:
        raise ValueError(f"the function has {fun.m} outputs: choose output=")
    with ctx.workprec(int(prec)):
        T = to_arb(threshold)
        thr = (arb_lower_float(T), arb_upper_float(T), nearest_float(T), T)
        r = _run(
            fun, lo, hi, sel, absolute, "le", 0.0, 0.0, work, max_seconds, lower_hint, progress, thr,
            method,
        )
        lower, x = r["best"]
        vf = _recheck(fun, sel, absolute, x, r["upper"]) if r["fail"] is None else math.nan
    if r["fail"] is not None:
        xw, vf, lw = r["fail"]
        return LeResult(
            "fail", thr[2], r["upper"], lw, np.array(xw), vf, r["cells"], r["elapsed"],
            sel, absolute, method, r["reason"],
        )
    if r["heap_empty"] and r["stuck"] == 0 and r["upper"] <= thr[0]:
        verdict, reason = "pass", "every cell of the cover is certified <= threshold"
    else:
        verdict = "undecided"
        if r["reason"]:
            reason = r["reason"]
        elif r["stuck"]:
            reason = "cells at the resolution of doubles still exceed the threshold"
        else:
            reason = "undecided"
        if r["arb_only"]:
            reason += "; arb found values above the threshold that floats did not confirm"
    return LeResult(
        verdict, thr[2], r["upper"], lower, None if x is None else np.array(x), vf,
        r["cells"], r["elapsed"], sel, absolute, method, reason,
    )
