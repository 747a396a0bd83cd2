"""Branch and bound of :mod:`dracon.verify.certify.float_engine`: certified maxima and ``<=`` checks.

:func:`certified_max`, :func:`certified_max_abs` and :func:`certify_le` over
a box, on top of the batch evaluator :func:`dracon.verify.certify.float_tape.evaluate_cells`
(or a problem's own ``batch_evaluate``, see :mod:`dracon.verify.certify.quadratic`).
Soundness argument ("Branch and bound"): the docstring of
:mod:`dracon.verify.certify.float_engine`.
"""

from __future__ import annotations

import math
import time

import numpy as np

from dracon.verify.certify.results import DEFAULT_WORK, LeResult, MaxResult, UnsupportedOperationError
from dracon.verify.certify.float_ops import INF
from dracon.verify.certify.float_tape import evaluate_cells, float_bounds, select_outputs

__all__ = ["certified_max", "certified_max_abs", "certify_le", "run_branch_and_bound", "recheck", "Pool",
           "check_box"]


# ---------------------------------------------------------------------------
# Branch and bound
# ---------------------------------------------------------------------------


def check_box(fun, lo, hi):
    lo = np.asarray(lo, dtype=float).reshape(-1)
    hi = np.asarray(hi, dtype=float).reshape(-1)
    if lo.shape != (fun.n,) or hi.shape != (fun.n,):
        raise ValueError(f"lo and hi must have shape ({fun.n},)")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("box corners must be finite")
    if np.any(lo > hi):
        raise ValueError("need lo <= hi")
    return lo, hi


class Pool:
    """Open items: cell corners, output row, sign, bound, split data."""

    def __init__(self, n):
        self.lo = np.zeros((0, n))
        self.hi = np.zeros((0, n))
        self.comp = np.zeros(0, dtype=int)
        self.ub = np.zeros(0)
        self.score = np.zeros((0, n))
        self.dirty = np.zeros(0, dtype=bool)

    def __len__(self):
        return self.ub.size

    def add(self, lo, hi, comp, ub, score, dirty):
        self.lo = np.concatenate([self.lo, lo])
        self.hi = np.concatenate([self.hi, hi])
        self.comp = np.concatenate([self.comp, comp])
        self.ub = np.concatenate([self.ub, ub])
        self.score = np.concatenate([self.score, score])
        self.dirty = np.concatenate([self.dirty, dirty])

    def keep(self, mask):
        self.lo, self.hi, self.comp = self.lo[mask], self.hi[mask], self.comp[mask]
        self.ub, self.score, self.dirty = self.ub[mask], self.score[mask], self.dirty[mask]

    def take(self, idx):
        out = (self.lo[idx], self.hi[idx], self.comp[idx], self.ub[idx],
               self.score[idx], self.dirty[idx])
        mask = np.ones(len(self), dtype=bool)
        mask[idx] = False
        self.keep(mask)
        return out


def run_branch_and_bound(fun, lo, hi, sel, absolute, mode, gap, tiny, work, max_seconds, hints, batch, progress,
         thr, centred, seed=0):
    t0 = time.perf_counter()
    kern = fun.kernel(sel)
    # structured problems (ivec_quad) bring their own sound batch evaluator
    evaluate = getattr(fun, "batch_evaluate", None)
    if evaluate is None:
        def evaluate(kern_, L, H, ck, cs, cen):
            return evaluate_cells(fun, kern_, L, H, ck, cs, cen)
    lo, hi = check_box(fun, lo, hi)
    n, ms = fun.n, len(sel)
    comps_k = np.array([k for k in range(ms) for _ in ((1, -1) if absolute else (1,))])
    comps_s = np.array([s for _ in range(ms) for s in ((1.0, -1.0) if absolute else (1.0,))])
    use_mono = centred and kern.smooth
    best = {"v": -INF, "x": None}
    state = {"fail": None, "float_only": 0}

    def objective_lower(clo, chi):
        """(k,) certain lower bound of the objective at points, from (k, ms)."""
        with np.errstate(invalid="ignore"):
            v = np.maximum(clo, -chi) if absolute else clo.copy()
        v = np.where(np.isfinite(clo) & np.isfinite(chi), v, -INF)
        return np.max(v, axis=1)

    def offer(points, vals):
        j = int(np.argmax(vals))
        if vals[j] > best["v"]:
            best["v"], best["x"] = float(vals[j]), points[j].copy()
        if mode == "le" and state["fail"] is None:
            above = np.nonzero(vals > thr[1])[0]
            if above.size:
                # certain in interval arithmetic; confirm in CasADi floats
                for j in above[np.argsort(-vals[above])][:8]:
                    vf = objective_float(fun, sel, absolute, points[j])
                    if vf > thr[2]:
                        state["fail"] = (points[j].copy(), vf, float(vals[j]))
                        break
                else:
                    state["float_only"] += 1

    # seed the attained value: centre, corners (few dims), random points, hints
    rng = np.random.default_rng(seed)
    act = np.nonzero(hi > lo)[0]
    pts = [0.5 * (lo + hi)]
    if act.size <= 10:
        for bits in range(2 ** act.size):
            p = lo.copy()
            for t, i in enumerate(act):
                if bits >> t & 1:
                    p[i] = hi[i]
            pts.append(p)
    pts.append(lo + (hi - lo) * rng.random((256, n)))
    if hints is not None:
        H = np.atleast_2d(np.asarray(hints, dtype=float))
        if H.shape[1] != n:
            raise ValueError(f"lower_hint points must have {n} coordinates")
        H = H[np.all(np.isfinite(H), axis=1)]
        pts.append(np.minimum(np.maximum(H, lo), hi))
    P = np.vstack([np.atleast_2d(p) for p in pts])
    plo, phi = fun.eval_points(P, output=sel)
    offer(P, objective_lower(plo, phi))

    pool = Pool(n)
    nc = comps_k.size
    ev = evaluate(kern, np.tile(lo, (nc, 1)), np.tile(hi, (nc, 1)), comps_k, comps_s, centred)
    cells = nc
    offer(ev.c, objective_lower(ev.clo, ev.chi))

    def absorb(clo, chi, comp, ev, parent_ub):
        ub = np.minimum(ev.ub, parent_ub)
        clo, chi = clo.copy(), chi.copy()
        dirty = np.zeros(ub.size, dtype=bool)
        if use_mono:
            up_face = ev.inc
            lo_face = ev.dec | ev.flat
            dirty = np.any(up_face | lo_face, axis=1)
            clo = np.where(up_face, chi, clo)
            chi = np.where(lo_face, clo, chi)
        score = np.where(chi > clo, ev.score, 0.0)
        cut = thr[0] if mode == "le" else best["v"]
        keep = ub > cut
        if mode == "le":
            dropped = float(np.max(ub[~keep], initial=-INF))
            state["pruned"] = max(state.get("pruned", -INF), dropped)
        pool.add(clo[keep], chi[keep], comp[keep], ub[keep], score[keep], dirty[keep])

    absorb(np.tile(lo, (nc, 1)), np.tile(hi, (nc, 1)), np.arange(nc), ev,
           np.full(nc, INF))
    stuck_ub, stuck_n = -INF, 0
    status, reason = "budget", ""
    last = t0

    def upper_now():
        top = float(np.max(pool.ub)) if len(pool) else -INF
        return max(top, stuck_ub, best["v"], state.get("pruned", -INF))

    while True:
        if mode == "max":
            u = upper_now()
            if math.isfinite(u) and best["x"] is not None:
                if u - best["v"] <= gap * max(abs(best["v"]), tiny):
                    status = "converged"
                    break
        elif state["fail"] is not None:
            reason = "witness certain in interval arithmetic and confirmed in floats"
            break
        if not len(pool):
            break
        if cells >= work:
            reason = "work budget"
            break
        now = time.perf_counter()
        if max_seconds is not None and now - t0 > max_seconds:
            reason = "time cap"
            break
        if progress is not None and now - last > 0.25:
            last = now
            progress(dict(lower=best["v"], upper=upper_now(), cells=cells, elapsed=now - t0,
                          open=len(pool)))
        # drop items that cannot exceed the attained value / the threshold
        if mode == "max":
            pool.keep(pool.ub > best["v"])
        if not len(pool):
            break
        # never bisect more cells than the work left allows (two children each)
        b = min(batch, len(pool), max(1, (work - cells) // 2))
        idx = np.argpartition(-pool.ub, b - 1)[:b] if b < len(pool) else np.arange(len(pool))
        plo_, phi_, pcomp, pub, pscore, pdirty = pool.take(idx)
        d = np.argmax(pscore, axis=1)
        ar = np.arange(b)
        a_d, b_d = plo_[ar, d], phi_[ar, d]
        mid = 0.5 * (a_d + b_d)
        split = (pscore[ar, d] > 0) & (a_d < mid) & (mid < b_d)
        again = ~split & pdirty  # collapsed to a face: evaluate it as it is
        stuck = ~split & ~pdirty
        if np.any(stuck):
            stuck_ub = max(stuck_ub, float(np.max(pub[stuck])))
            stuck_n += int(np.sum(stuck))
        s_idx = np.nonzero(split)[0]
        g_idx = np.nonzero(again)[0]
        L1, H1 = plo_[s_idx].copy(), phi_[s_idx].copy()
        L2, H2 = plo_[s_idx].copy(), phi_[s_idx].copy()
        H1[np.arange(s_idx.size), d[s_idx]] = mid[s_idx]
        L2[np.arange(s_idx.size), d[s_idx]] = mid[s_idx]
        CL = np.vstack([L1, L2, plo_[g_idx]])
        CH = np.vstack([H1, H2, phi_[g_idx]])
        ccomp = np.concatenate([pcomp[s_idx], pcomp[s_idx], pcomp[g_idx]])
        cpar = np.concatenate([pub[s_idx], pub[s_idx], pub[g_idx]])
        if ccomp.size == 0:
            continue
        ev = evaluate(kern, CL, CH, comps_k[ccomp], comps_s[ccomp], centred)
        cells += ccomp.size
        offer(ev.c, objective_lower(ev.clo, ev.chi))
        absorb(CL, CH, ccomp, ev, cpar)

    return dict(
        kern=kern, best=best, upper=upper_now(), cells=cells, open=len(pool) + stuck_n,
        stuck=stuck_n, elapsed=time.perf_counter() - t0, status=status, reason=reason,
        fail=state["fail"], empty=not len(pool), float_only=state["float_only"],
        pruned=state.get("pruned", -INF),
    )


def objective_float(fun, sel, absolute, x):
    y = fun.eval_float(x)[list(sel)]
    if absolute:
        y = np.abs(y)
    return float(np.max(y)) if np.all(np.isfinite(y)) else math.nan


def recheck(fun, sel, absolute, x, lower, upper):
    """CasADi float value at the witness; raise if it contradicts the bounds."""
    if x is None:
        return math.nan
    vf = objective_float(fun, sel, absolute, x)
    scale = max(1.0, abs(lower) if math.isfinite(lower) else 1.0)
    if math.isfinite(vf) and math.isfinite(upper) and vf > upper + 1e-9 * scale:
        raise RuntimeError(
            f"inconsistent certificate: float value {vf!r} at {x} exceeds the certified "
            f"upper bound {upper!r}"
        )
    if math.isfinite(vf) and abs(vf - lower) > 1e-6 * scale:
        raise RuntimeError(f"inconsistent evaluators: float {vf!r} vs interval {lower!r} at {x}")
    return vf


_METHOD = "vec-centred"


def certified_max(fun, lo, hi, *, output=None, absolute=False, gap=1e-2, tiny=1e-12,
                  work=DEFAULT_WORK, max_seconds=None, lower_hint=None, batch=4096, progress=None,
                  method="centred"):
    """Certified maximum of an output (or the max of several) over a box.

    Parameters
    ----------
    fun : FloatFunction
    lo, hi : array_like
        (n,) box corners (doubles); a zero-width dimension is a fixed value.
    output : int, str, sequence or None
        Output(s); a sequence means the objective is their max; None needs a
        scalar function.
    absolute : bool
        Maximize ``|y_k|``.
    gap : float
        Stop when ``upper - lower <= gap * max(|lower|, tiny)``.
    tiny : float
        Floor of the gap scale.
    work : int
        Most cells to evaluate (the deterministic budget: the same call gives
        the same result on any machine).
    max_seconds : float or None
        Optional wall-clock cap on top of ``work`` (None: no cap; with a cap
        the result may depend on the machine's speed).
    lower_hint : array_like, optional
        (k, n) or (n,) points (projected into the box) seeding the attained
        value.
    batch : int
        Cells bisected per round (each gives two children, evaluated at once).
    progress : callable, optional
        Called about every 0.25 s with a dict (lower, upper, cells, elapsed,
        open).
    method : {"centred", "natural"}
        Mean-value form (with the monotonicity rule) or natural enclosure.

    Returns
    -------
    MaxResult
        ``method`` is ``"vec-centred"`` or ``"vec-natural"``.
    """
    sel = select_outputs(fun, output)
    if output is None and fun.m != 1:
        raise ValueError(f"the function has {fun.m} outputs: choose output=")
    if method not in ("centred", "natural"):
        raise ValueError("method must be 'centred' or 'natural'")
    r = run_branch_and_bound(fun, lo, hi, sel, absolute, "max", gap, tiny, work, max_seconds, lower_hint, batch,
             progress, None, method == "centred")
    lower, x = r["best"]["v"], r["best"]["x"]
    upper = r["upper"]
    notes = []
    if r["stuck"]:
        notes.append(f"{r['stuck']} cell(s) could not be split further")
    if not math.isfinite(upper):
        notes.append("no finite enclosure on some cell (singularity, domain error or overflow?)")
    if method == "centred" and not r["kern"].smooth:
        notes.append("graph has jumps: mean-value form off, natural enclosure only")
    vf = recheck(fun, sel, absolute, x, lower, upper)
    g = upper - lower if x is not None else INF
    return MaxResult(
        lower=lower, upper=upper, x=None if x is None else np.array(x), value_float=vf,
        gap=g, rel_gap=g / max(abs(lower), tiny) if x is not None else INF,
        cells=r["cells"], open_cells=r["open"], elapsed=r["elapsed"], status=r["status"],
        output=sel, absolute=absolute, method="vec-" + method, notes=notes,
    )


def certified_max_abs(fun, lo, hi, **kw):
    """:func:`certified_max` with ``absolute=True`` (maximum of ``|y|``)."""
    return certified_max(fun, lo, hi, absolute=True, **kw)


def _arb_confirm(fun, sel, absolute, x, threshold):
    """True/False if interval.py's arb evaluator confirms objective(x) > threshold,
    None if it cannot be run (e.g. unsupported operation)."""
    try:
        from dracon.verify.certify.results import ArbFunction, to_arb
    except ImportError:  # pragma: no cover
        return None
    try:
        F = ArbFunction.from_expr(
            fun._y, fun._x, fun._p if fun.n_params else None,
            fun._pexact if fun.n_params else None,
        )
        vals = F.eval_arb(x, output=list(sel))
        T = to_arb(threshold)
    except (UnsupportedOperationError, ValueError, TypeError):
        return None
    for v in vals:
        v = abs(v) if absolute else v
        if v.is_finite() and v > T:
            return True
    return False


def certify_le(fun, lo, hi, threshold, *, output=None, absolute=False, work=DEFAULT_WORK,
               max_seconds=None, lower_hint=None, batch=4096, progress=None, method="centred"):
    """Decide whether the objective is <= ``threshold`` on the whole box.

    Parameters
    ----------
    fun : FloatFunction
    lo, hi : array_like
        (n,) box corners.
    threshold : float, int, str or Fraction
        Entered exactly (a str as the decimal it spells, bracketed by doubles).
    output, absolute, work, max_seconds, lower_hint, batch, progress, method
        As in :func:`certified_max`.

    Returns
    -------
    LeResult
        ``"pass"`` only if every cell of a cover of the box has a certified
        upper bound <= threshold; ``"fail"`` only with a point of the box
        whose value is certainly > threshold (interval lower endpoint) and
        > threshold in CasADi floats (and, where interval.py can evaluate
        the graph, in arb); otherwise ``"undecided"``.
    """
    sel = select_outputs(fun, output)
    if output is None and fun.m != 1:
        raise ValueError(f"the function has {fun.m} outputs: choose output=")
    tlo, thi = float_bounds(threshold)
    thr = (tlo, thi, 0.5 * (tlo + thi))
    r = run_branch_and_bound(fun, lo, hi, sel, absolute, "le", 0.0, 0.0, work, max_seconds, lower_hint, batch,
             progress, thr, method == "centred")
    meth = "vec-" + method
    lower, x = r["best"]["v"], r["best"]["x"]
    if r["fail"] is not None:
        xw, vf, lw = r["fail"]
        reason = r["reason"]
        conf = _arb_confirm(fun, sel, absolute, xw, threshold)
        if conf is False:
            return LeResult("undecided", thr[2], r["upper"], lw, np.array(xw), vf, r["cells"],
                            r["elapsed"], sel, absolute, meth,
                            "witness not confirmed by the arb evaluator")
        if conf:
            reason += "; confirmed by the arb evaluator"
        return LeResult("fail", thr[2], r["upper"], lw, np.array(xw), vf, r["cells"],
                        r["elapsed"], sel, absolute, meth, reason)
    vf = recheck(fun, sel, absolute, x, lower, r["upper"]) if x is not None else math.nan
    if r["empty"] and r["stuck"] == 0 and r["upper"] <= tlo:
        verdict, reason = "pass", "every cell of the cover is certified <= threshold"
    else:
        verdict = "undecided"
        reason = r["reason"] or (
            "cells that cannot be split still exceed the threshold" if r["stuck"] else "undecided"
        )
        if r["float_only"]:
            reason += "; values certainly above the threshold were not confirmed in floats"
    return LeResult(verdict, thr[2], r["upper"], lower, None if x is None else np.array(x), vf,
                    r["cells"], r["elapsed"], sel, absolute, meth, reason)
