"""One branch and bound over boxes, for either arithmetic.

:func:`branch_and_bound` maximizes an objective over a box, or decides
whether it stays below a threshold, on top of a *back end* that bounds the
objective on batches of cells in its own arithmetic
(:class:`dracon.verify.certify.float_bb.FloatBackend`,
:class:`dracon.verify.certify.arb_bb.ArbBackend`). A back end provides

- ``n``: the box dimension; ``components()``: the items the whole box
  starts as (e.g. one per output and sign of ``|y|``);
- ``seed_points(lo, hi, hints)`` and ``points_lower(P)``: points of the box
  and a value certainly attained at each (the lower end of an enclosure at
  the point);
- ``evaluate(lo, hi, comp)``: an :class:`Evaluated` batch of cells;
- ``choose_split(lo, hi, score)``: the dimension to bisect per cell (-1:
  none can be split further);
- ``objective_float(x)``, ``point_enclosure(x)``: CasADi's float value of
  the objective and the back end's enclosure of it at a point (the
  independent re-check of :func:`recheck`).

Why the result is sound (given sound enclosures from the back end): the
cells of the pool together with the discarded ones cover the box. A
bisection shares the split coordinate, a double strictly between the ends.
A cell is discarded only when its certified upper bound is <= a value that
is certainly attained (``"max"``) or <= the threshold (``"le"``, whose
largest discarded bound is kept in ``upper``), or when the back end shows
that no maximizer lies in it (``keep`` false: the objective certainly
increases towards a neighbouring cell); a cell the back end reduces to a
face keeps the maximum of the cell. A child's bound is the minimum of its
own and its parent's (both hold on it). ``upper`` is the maximum over the
remaining cells, the cells doubles cannot split, the pruned bounds and the
attained value, so the objective is <= ``upper`` on the box; ``lower`` is
attained at ``witness``.

A ``"max"`` search whose first evaluation of the whole box already meets the
gap ends there without the pool (the same result, in Python floats).

The budget is ``work``, a count of cells evaluated: the same call gives the
same result on any machine. ``max_seconds`` is an optional wall-clock cap on
top (the only path by which the machine's speed can change a result). It is
checked between rounds, and under it a round is cut to the number of cells
the previous round's pace fits before the cap (at least one cell bisected),
so a search ends within about one such round after the cap (the first
evaluation of the whole box always runs). The result is then the bracket
reached, certified as always, with ``reason`` "time cap".
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import numpy as np

from dracon.verify.certify.results import LeResult, MaxResult

__all__ = ["Goal", "Evaluated", "BranchResult", "branch_and_bound", "recheck", "max_result", "le_result",
           "deadline_of"]

_INF = math.inf


@dataclass(frozen=True)
class Goal:
    """What one branch and bound is asked to do.

    Attributes
    ----------
    mode : {"max", "le"}
    gap, tiny : float
        ``"max"`` stops when ``upper - lower <= gap * max(|lower|, tiny)``.
    threshold : tuple or None
        ``"le"``: ``(lo, hi, nearest)`` doubles around the exact threshold.
    work : int
        Most cells to evaluate.
    max_seconds : float or None
        Optional wall-clock cap.
    batch : int
        Cells bisected per round (each gives two children).
    progress : callable or None
        Called about every 0.25 s with a dict (lower, upper, work, seconds, open).
    evaluator : object or None
        Bounds the batches (:mod:`dracon.verify.certify.parallel`: ``evaluate(backend,
        lo, hi, comp)``); None: ``backend.evaluate`` in this process.
    deadline : float or None
        ``time.perf_counter()`` value the ``max_seconds`` cap ends at, when the
        caller started its clock before compiling (:func:`deadline_of`); None:
        ``max_seconds`` from the start of the search.
    """

    mode: str
    gap: float
    tiny: float
    threshold: tuple | None
    work: int
    max_seconds: float | None
    batch: int
    progress: object = None
    evaluator: object = None
    deadline: float | None = None


def deadline_of(max_seconds):
    """The ``perf_counter`` time ``max_seconds`` from now (None for None): a :class:`Goal`'s ``deadline``."""
    return None if max_seconds is None else time.perf_counter() + float(max_seconds)


@dataclass(frozen=True)
class Evaluated:
    """A back end's bounds on a batch of k cells.

    Attributes
    ----------
    lo, hi : (k, n) arrays
        The cells as kept (a cell may be reduced to a face holding its maximum).
    ub : (k,) array
        Certified upper bound of the objective on each cell.
    keep : (k,) bool array
        False where no maximizer of the box lies in the cell.
    dirty : (k,) bool array
        Reduced to a face: evaluate again as it is if it cannot be split.
    score : (k, n) array
        Bisection score per dimension.
    points : (k, n) array
        Points of the cells (centres) ...
    point_lower : (k,) array
        ... and a value certainly attained at each (-inf if none).
    count : int
        Cells evaluated (more than k when faces were evaluated again).
    """

    lo: np.ndarray
    hi: np.ndarray
    ub: np.ndarray
    keep: np.ndarray
    dirty: np.ndarray
    score: np.ndarray
    points: np.ndarray
    point_lower: np.ndarray
    count: int


@dataclass(frozen=True)
class BranchResult:
    """What :func:`branch_and_bound` returns.

    Attributes
    ----------
    lower : float
        Best value certainly attained (-inf if none).
    witness : (n,) array or None
        Where ``lower`` is attained.
    upper : float
        Certified upper bound of the objective over the box (see the module docstring).
    work, open_cells, stuck : int
        Cells evaluated; left unresolved (pool + stuck); not splittable.
    seconds : float
    status : str
        "converged" (``"max"``: gap reached) or "budget".
    reason : str
        Why the search stopped early ("work budget", "time cap", a failure).
    failure : tuple or None
        ``"le"``: ``(x, value_float, certain lower)`` of a confirmed violation.
    exhausted : bool
        The pool ended empty.
    unconfirmed : int
        Points certainly above the threshold that floats did not confirm.
    pruned : float
        ``"le"``: the largest bound of a cell discarded as <= threshold.
    """

    lower: float
    witness: np.ndarray | None
    upper: float
    work: int
    open_cells: int
    stuck: int
    seconds: float
    status: str
    reason: str
    failure: tuple | None
    exhausted: bool
    unconfirmed: int
    pruned: float


@functools.lru_cache(maxsize=64)
def _empty_pool(n):
    """The empty arrays of a pool of ``n``-dimensional cells (read only: shared by every pool)."""
    e = (np.zeros((0, n)), np.zeros((0, n)), np.zeros(0, dtype=int), np.zeros(0), np.zeros((0, n)),
         np.zeros(0, dtype=bool), np.zeros(0, dtype=int))
    for a in e:
        a.setflags(write=False)
    return e


class _Pool:
    """Open cells: corners, component, bound, split data, insertion order."""

    def __init__(self, n):
        # the pool replaces its arrays and never writes into them: empty ones are shared
        self.lo, self.hi, self.comp, self.ub, self.score, self.dirty, self.seq = _empty_pool(n)
        self.count = 0

    def __len__(self):
        return self.ub.size

    def add(self, lo, hi, comp, ub, score, dirty):
        seq = np.arange(self.count, self.count + ub.size)
        self.count += ub.size
        if not len(self):
            # into an empty pool: the arrays themselves (what the concatenation would copy;
            # nothing writes into them)
            self.lo, self.hi = lo.astype(self.lo.dtype, copy=False), hi.astype(self.hi.dtype, copy=False)
            self.comp, self.ub = comp.astype(self.comp.dtype, copy=False), ub.astype(self.ub.dtype, copy=False)
            self.score = score.astype(self.score.dtype, copy=False)
            self.dirty = dirty.astype(self.dirty.dtype, copy=False)
            self.seq = seq
            return
        self.lo, self.hi = np.concatenate([self.lo, lo]), np.concatenate([self.hi, hi])
        self.comp, self.ub = np.concatenate([self.comp, comp]), np.concatenate([self.ub, ub])
        self.score = np.concatenate([self.score, score])
        self.dirty, self.seq = np.concatenate([self.dirty, dirty]), np.concatenate([self.seq, seq])

    def keep(self, mask):
        self.lo, self.hi, self.comp = self.lo[mask], self.hi[mask], self.comp[mask]
        self.ub, self.score, self.dirty, self.seq = self.ub[mask], self.score[mask], self.dirty[mask], self.seq[mask]

    def take(self, b):
        """Remove the b cells of highest bound (b = 1: among equal bounds the
        smallest cell, then the oldest: a dive into a thin spike finds
        witnesses fast)."""
        if b == 1:
            size = np.sum(self.hi - self.lo, axis=1)
            idx = np.lexsort((self.seq, size, -self.ub))[:1]
        elif b < len(self):
            idx = np.argpartition(-self.ub, b - 1)[:b]
        else:
            idx = np.arange(len(self))
        out = (self.lo[idx], self.hi[idx], self.comp[idx], self.ub[idx], self.score[idx], self.dirty[idx])
        mask = np.ones(len(self), dtype=bool)
        mask[idx] = False
        self.keep(mask)
        return out


class _Search:
    """The state of one branch and bound (see :func:`branch_and_bound`)."""

    def __init__(self, backend, goal):
        self.be, self.goal = backend, goal
        self.pool = _Pool(backend.n)
        self.best_v, self.best_x = -_INF, None
        self.failure, self.unconfirmed = None, 0
        self.pruned, self.stuck_ub, self.stuck_n = -_INF, -_INF, 0
        self.work = 0
        self.deadline = goal.deadline if goal.deadline is not None else deadline_of(goal.max_seconds)
        # Pace of the evaluations, to size rounds near the deadline: wall seconds
        # per cell of the last round, and the shortest call (its fixed cost).
        self.cell_seconds, self.call_floor, self.out_of_time = None, math.inf, False

    def offer(self, points, vals):
        """Attained values at points: update the best, look for violations."""
        if vals.size == 0:
            return
        j = int(vals.argmax())
        if vals[j] > self.best_v:
            self.best_v, self.best_x = float(vals[j]), points[j].copy()
        thr = self.goal.threshold
        if self.goal.mode == "le" and self.failure is None:
            above = np.nonzero(vals > thr[1])[0]
            if above.size:
                # certain in the back end's arithmetic; confirm in CasADi floats
                for j in above[np.argsort(-vals[above])][:8]:
                    vf = self.be.objective_float(points[j])
                    if vf > thr[2]:
                        self.failure = (points[j].copy(), vf, float(vals[j]))
                        return
                self.unconfirmed += 1

    def absorb(self, ev, comp, parent_ub):
        """Queue evaluated cells that may still hold the maximum / a violation."""
        self.work += ev.count
        self.offer(ev.points, ev.point_lower)
        ub = np.minimum(ev.ub, parent_ub)
        if self.goal.mode == "le":
            cut = self.goal.threshold[0]
            self.pruned = max(self.pruned, float(np.max(ub[ev.keep & (ub <= cut)], initial=-_INF)))
        else:
            cut = self.best_v
        keep = ev.keep & (ub > cut)
        if keep.all():  # the arrays as they are (the pool never writes into its arrays)
            self.pool.add(ev.lo, ev.hi, comp, ub, ev.score, ev.dirty)
        else:
            self.pool.add(ev.lo[keep], ev.hi[keep], comp[keep], ub[keep], ev.score[keep], ev.dirty[keep])

    def upper(self):
        top = float(self.pool.ub.max()) if len(self.pool) else -_INF
        return max(top, self.stuck_ub, self.best_v, self.pruned)

    def step(self):
        """Bisect the most promising cells once and evaluate their children."""
        goal, pool = self.goal, self.pool
        b = min(goal.batch, len(pool), max(1, (goal.work - self.work) // 2))
        if self.deadline is not None and self.cell_seconds:
            # Under a time cap, a round is cut to what the pace so far fits before
            # the cap (at least one cell bisected), and none is started when even
            # the shortest call so far would not fit: the overshoot is at most
            # about one round.
            left = self.deadline - time.perf_counter()
            if left < self.call_floor:
                self.out_of_time = True
                return
            b = max(1, min(b, int((left - self.call_floor) / (2 * self.cell_seconds))))
        plo, phi, pcomp, pub, pscore, pdirty = pool.take(b)
        d = self.be.choose_split(plo, phi, pscore)
        split = d >= 0
        again = ~split & pdirty  # reduced to a face: evaluate it as it is
        stuck = ~split & ~pdirty
        if np.any(stuck):
            self.stuck_ub = max(self.stuck_ub, float(np.max(pub[stuck])))
            self.stuck_n += int(np.sum(stuck))
        s_idx, g_idx = np.nonzero(split)[0], np.nonzero(again)[0]
        ds = d[s_idx]
        mid = 0.5 * (plo[s_idx, ds] + phi[s_idx, ds])
        L1, H1 = plo[s_idx].copy(), phi[s_idx].copy()
        L2, H2 = plo[s_idx].copy(), phi[s_idx].copy()
        H1[np.arange(s_idx.size), ds] = mid
        L2[np.arange(s_idx.size), ds] = mid
        comp = np.concatenate([pcomp[s_idx], pcomp[s_idx], pcomp[g_idx]])
        if comp.size == 0:
            return
        CL, CH = np.vstack([L1, L2, plo[g_idx]]), np.vstack([H1, H2, phi[g_idx]])
        parent = np.concatenate([pub[s_idx], pub[s_idx], pub[g_idx]])
        # split among workers when the goal has an evaluator (same numbers: see parallel)
        ev, t0 = goal.evaluator, time.perf_counter()
        out = self.be.evaluate(CL, CH, comp) if ev is None else ev.evaluate(self.be, CL, CH, comp)
        self.pace(time.perf_counter() - t0, comp.size)
        self.absorb(out, comp, parent)

    def pace(self, seconds, cells):
        """Record how long an evaluation of ``cells`` cells took."""
        self.cell_seconds = seconds / max(cells, 1)
        self.call_floor = min(self.call_floor, seconds)

    def past_deadline(self):
        return self.out_of_time or (self.deadline is not None and time.perf_counter() > self.deadline)

    def stop_reason(self, t0):
        """None to go on, else (status, reason)."""
        goal = self.goal
        if goal.mode == "max":
            u = self.upper()
            if math.isfinite(u) and self.best_x is not None:
                if u - self.best_v <= goal.gap * max(abs(self.best_v), goal.tiny):
                    return "converged", ""
        elif self.failure is not None:
            return "budget", "witness certain in interval arithmetic and confirmed in floats"
        if goal.mode == "max" and len(self.pool):
            keep = self.pool.ub > self.best_v
            if not keep.all():  # else keeping every cell changes nothing
                self.pool.keep(keep)
        if not len(self.pool):
            return "budget", ""
        if self.work >= goal.work:
            return "budget", "work budget"
        if self.past_deadline():
            return "budget", "time cap"
        return None


def branch_and_bound(backend, lo, hi, goal, hints=None):
    """Run one branch and bound over the box ``[lo, hi]``.

    Parameters
    ----------
    backend : object
        See the module docstring.
    lo, hi : (n,) arrays
        A checked box.
    goal : Goal
    hints : array_like, optional
        (k, n) points seeding the attained value.

    Returns
    -------
    BranchResult
    """
    t0 = time.perf_counter()
    s = _Search(backend, goal)
    if s.past_deadline():  # the cap passed before the search began (while compiling): nothing bounded
        return BranchResult(-_INF, None, _INF, 0, 1, 0, 0.0, "budget", "time cap", None, False, 0, -_INF)
    P = backend.seed_points(lo, hi, hints)
    s.offer(P, backend.points_lower(P))
    comp = backend.components()
    nc = comp.size
    t1 = time.perf_counter()
    root = backend.evaluate(lo[None, :].repeat(nc, axis=0), hi[None, :].repeat(nc, axis=0), comp)
    s.pace(time.perf_counter() - t1, nc)
    closed = _closed_at_root(s, root, t0)
    if closed is not None:
        return closed
    s.absorb(root, comp, np.full(nc, _INF))
    last = t0
    while True:
        stop = s.stop_reason(t0)
        if stop is not None:
            break
        now = time.perf_counter()
        if goal.progress is not None and now - last > 0.25:
            last = now
            goal.progress(dict(lower=s.best_v, upper=s.upper(), cells=s.work, elapsed=now - t0,
                               open=len(s.pool)))
        s.step()
    status, reason = stop
    return BranchResult(s.best_v, s.best_x, s.upper(), s.work, len(s.pool) + s.stuck_n, s.stuck_n,
                        time.perf_counter() - t0, status, reason, s.failure, not len(s.pool),
                        s.unconfirmed, s.pruned)


def _closed_at_root(s, ev, t0):
    """The result of a ``"max"`` search whose root batch already meets the gap, or None.

    What ``s.absorb(ev, comp, inf)`` and the first ``s.stop_reason`` compute when
    they end in "converged", on Python floats and without the pool: the best
    value and point (``offer``: the first point of largest value), the cells kept
    (``keep`` and a bound above the best: ``np.minimum(ub, inf)`` is ``ub``),
    their largest bound and ``upper``. None (the pool path, from the same state:
    nothing here changes ``s``) where the search goes on, or where a NaN value
    or a kept zero bound (whose sign ``np.max`` decides) is involved.
    """
    goal = s.goal
    if goal.mode != "max" or ev.count > 8:
        return None
    vals, ub, keep = ev.point_lower.tolist(), ev.ub.tolist(), ev.keep.tolist()
    j = -1
    for i, v in enumerate(vals):  # offer: vals.argmax() (no NaN), taken if above the best
        if v != v:
            return None
        if j < 0 or v > vals[j]:
            j = i
    best_v, best_x = s.best_v, s.best_x
    if j >= 0 and vals[j] > best_v:
        best_v, best_x = vals[j], ev.points[j].copy()
    if best_x is None:  # nothing attained yet: the pool path
        return None
    kept = [u for u, k in zip(ub, keep) if k and u > best_v]
    if 0.0 in kept:  # (a NaN bound is kept by neither path)
        return None
    top = max(kept) if kept else -_INF
    u = max(top, s.stuck_ub, best_v, s.pruned)  # s.upper()
    if not (math.isfinite(u) and u - best_v <= goal.gap * max(abs(best_v), goal.tiny)):
        return None
    return BranchResult(best_v, best_x, u, s.work + ev.count, len(kept), 0, time.perf_counter() - t0,
                        "converged", "", None, not kept, s.unconfirmed, s.pruned)


def recheck(backend, x, lower, upper):
    """CasADi's float value of the objective at ``x``; raise if it contradicts the bounds.

    The float value must lie in the back end's enclosure at the point (else
    the tape does not compute CasADi's function) and must not exceed the
    certified upper bound (tolerances: 1e-8 relative plus ten times the
    width of the point enclosure, for the float evaluation's own rounding).
    """
    if x is None:
        return math.nan
    vf = backend.objective_float(x)
    if not math.isfinite(vf):
        return vf
    plo, phi = backend.point_enclosure(x)
    tol = 1e-8 * max(1.0, abs(vf)) + (10 * (phi - plo) if math.isfinite(phi - plo) else 0.0)
    if math.isfinite(plo) and math.isfinite(phi) and not (plo - tol <= vf <= phi + tol):
        raise RuntimeError(f"inconsistent evaluators at {x}: CasADi float {vf!r}, enclosure [{plo!r}, {phi!r}]")
    if vf > upper + tol:
        raise RuntimeError(f"inconsistent certificate: float value {vf!r} at {x} exceeds the certified "
                           f"upper bound {upper!r}")
    return vf


def max_result(r, backend, sel, absolute, method, tiny, notes):
    """The :class:`MaxResult` of a ``"max"`` run (re-checked at its witness)."""
    x = r.witness
    if r.reason == "time cap":
        notes.append("stopped by the time cap")
    if r.stuck:
        notes.append(f"{r.stuck} cell(s) could not be split further")
    if not math.isfinite(r.upper):
        notes.append("no finite enclosure on some cell (singularity, domain error or overflow?)")
    vf = recheck(backend, x, r.lower, r.upper)
    g = r.upper - r.lower if x is not None else _INF
    return MaxResult(
        lower=r.lower, upper=r.upper, witness=None if x is None else np.array(x), value_float=vf,
        gap=g, rel_gap=g / max(abs(r.lower), tiny) if x is not None else _INF,
        work=r.work, open_cells=r.open_cells, seconds=r.seconds, status=r.status,
        output=sel, absolute=absolute, method=method, notes=notes,
    )


def le_result(r, backend, thr, sel, absolute, method, confirm=None):
    """The :class:`LeResult` of an ``"le"`` run.

    ``confirm(x)`` (optional) is a second opinion on a violation: False
    turns a ``"fail"`` into ``"undecided"``, True is noted in the reason.
    """
    if r.failure is not None:
        xw, vf, lw = r.failure
        reason = r.reason
        conf = None if confirm is None else confirm(xw)
        if conf is False:
            return LeResult("undecided", thr[2], r.upper, lw, np.array(xw), vf, r.work, r.seconds, sel,
                            absolute, method, "witness not confirmed by the arb evaluator")
        if conf:
            reason += "; confirmed by the arb evaluator"
        return LeResult("fail", thr[2], r.upper, lw, np.array(xw), vf, r.work, r.seconds, sel, absolute,
                        method, reason)
    x = r.witness
    vf = recheck(backend, x, r.lower, r.upper) if x is not None else math.nan
    if r.exhausted and r.stuck == 0 and r.upper <= thr[0]:
        verdict, reason = "pass", "every cell of the cover is certified <= threshold"
    else:
        verdict = "undecided"
        reason = r.reason or ("cells that cannot be split still exceed the threshold" if r.stuck else "undecided")
        if r.unconfirmed:
            reason += "; values certainly above the threshold were not confirmed in floats"
    return LeResult(verdict, thr[2], r.upper, r.lower, None if x is None else np.array(x), vf, r.work,
                    r.seconds, sel, absolute, method, reason)
