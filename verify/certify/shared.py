"""One branch and bound for many quantities that share their sub-expressions.

The entries of ``E = beta^-1 M^-1 - I``, their row sums and weighted row
sums and the Frobenius norm are all functions of the same enclosure of
``M^-1`` on a cell (:class:`dracon.verify.certify.inverse.InverseProblem`).
Certifying them one at a time repeats the same cells and the same
enclosures for each; :func:`shared_max` bounds every row on every cell it
evaluates and keeps a cell only while some row may still exceed its target.

Why the result is sound (given sound enclosures): the cells of the pool,
the discarded cells and the cells doubles cannot split cover the box
(bisection at a double strictly inside). A cell is discarded only when, for
every row ``r``, its certified bound ``ub_r`` is at most ``best_r +
gap_r``, where ``best_r`` is certainly attained (the lower end of a point
enclosure at a point of the box); the largest discarded ``ub_r`` is kept in
``pruned_r``. A child's bound is the minimum of its own and its parent's.
So ``y_r <= upper_r = max(best_r, pruned_r, stuck_r, max over the pool of
ub_r)`` on the whole box, and ``best_r`` is attained at ``witness_r``, which
is re-evaluated in CasADi floats (:func:`dracon.verify.certify.branch.recheck`).

Deterministic: the budget is a count of cells; the cells bisected per round
are chosen by (excess, insertion order); evaluation goes through
:func:`shared_max`'s ``evaluator`` (:mod:`dracon.verify.certify.parallel`: same
numbers for any number of workers).

*Faces.* Where every row still above its target certainly increases
(decreases) in ``x_t`` on a cell (``RowsEvaluated.mono``), those rows peak
on the face ``x_t = hi_t`` (``lo_t``): for a point of the cell, moving
``x_t`` to the face stays in the cell and does not decrease them. The other
rows are at most their targets on the whole cell: their ``ub`` goes to
``pruned_r``; the cell is replaced by that face (one dimension fewer),
which is bounded again.

*Max of the rows.* A problem with ``max_of_rows = True`` asks only for
``max_r y_r``: every row's target is then the largest of the targets, so a
cell is dropped when every row on it is below ``max_r best_r + gap_r``; the
bound ``max_r upper_r`` is sound by the same argument (each ``upper_r``
still bounds ``y_r`` on the whole box).

*Attained values* also come from a projected gradient ascent
(``problem.local_max``, a heuristic, in floats) from each open row's best
cell; only the point enclosures at the points it reaches are used.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from dracon.verify.certify.branch import recheck
from dracon.verify.certify.results import DEFAULT_WORK, MaxResult

__all__ = ["RowsEvaluated", "RowsBackend", "shared_max"]

_INF = math.inf


@dataclass(frozen=True)
class RowsEvaluated:
    """Bounds of every row on a batch of k cells (see :class:`RowsBackend`).

    Attributes
    ----------
    ub : (k, m) array
        Certified upper bounds of each row on each cell.
    c : (k, n) array
        Centres of the cells ...
    clo : (k, m) array
        ... and a value of each row certainly attained there.
    score : (k, n) array
        Bisection scores for the row each cell was evaluated for.
    count : int
    mono : (k, m, n) int8 array
        +1 (-1) where row r certainly increases (decreases) in x_t on the
        cell (and is C^1 there), 0 where not known.
    """

    ub: np.ndarray
    c: np.ndarray
    clo: np.ndarray
    score: np.ndarray
    count: int
    mono: np.ndarray


class RowsBackend:
    """All rows of an :class:`~dracon.verify.certify.inverse.InverseProblem` (or of a problem with
    ``rows_on_cells``, e.g. :class:`~dracon.verify.certify.loads.LoadProblem`) on batches of cells."""

    def __init__(self, problem):
        self.problem = problem
        self.n, self.m = problem.n, problem.m

    def evaluate(self, lo, hi, comp):
        """Bounds of every row; scores for row ``comp`` of each cell."""
        P = self.problem
        if hasattr(P, "rows_on_cells"):
            ub, pts, vals, score = P.rows_on_cells(lo, hi, comp)
            return RowsEvaluated(ub, pts, vals, score, int(comp.size),
                                 np.zeros((lo.shape[0], self.m, self.n), dtype=np.int8))
        E, Ec, G, c = P.enclose_E(lo, hi)
        _, yhi = P.rows(E)
        clo, _ = P.rows(Ec)
        ar = np.arange(comp.size)
        score, _, _ = P.split_score(E, G, comp, hi - lo, np.isfinite(yhi[ar, comp]))
        return RowsEvaluated(yhi, c, clo, score, int(comp.size), P.row_signs(E, G))


class _RowView:
    """One row of the problem, as :func:`branch.recheck` sees a back end."""

    def __init__(self, problem, r):
        self.problem, self.r = problem, r

    def objective_float(self, x):
        v = float(self.problem.eval_float(x)[self.r])
        return v if math.isfinite(v) else math.nan

    def point_enclosure(self, x):
        lo, hi = self.problem.eval_points(np.atleast_2d(x), output=[self.r])
        return float(lo[0, 0]), float(hi[0, 0])


class _Shared:
    """State of one shared search (``clock``: the time source; ``deadline``: on that clock, or None)."""

    def __init__(self, be, gap, tiny, evaluator=None, clock=time.perf_counter, deadline=None, threshold=None):
        self.be, self.gap, self.tiny, self.evaluator = be, gap, tiny, evaluator
        self.threshold = threshold
        self.clock, self.deadline = clock, deadline
        n, m = be.n, be.m
        self.lo, self.hi = np.zeros((0, n)), np.zeros((0, n))
        self.ub, self.score = np.zeros((0, m)), np.zeros((0, n))
        self.seq = np.zeros(0, dtype=int)
        self.count = 0
        self.best, self.bestx = np.full(m, -_INF), np.full((m, n), np.nan)
        self.pruned, self.stuck = np.full(m, -_INF), np.full(m, -_INF)
        self.work, self.faces = 0, 0
        self.max_only = bool(getattr(be.problem, "max_of_rows", False))

    def target(self):
        t = self.best + self.gap * np.maximum(np.abs(self.best), self.tiny)
        if self.max_only:  # only the max over the rows is asked for: every row is done below its target
            t = np.full_like(t, np.max(t))
        if self.threshold is not None:  # the decision: a row at most the threshold is done too
            t = np.maximum(t, self.threshold)
        return t

    def above(self):
        """True when a row's attained value is certainly above the threshold (the decision is made)."""
        return self.threshold is not None and bool(np.max(self.best) > self.threshold)

    def stop_reason(self, work):
        """Why the search stops before its next round ("" when it goes on)."""
        if self.above():
            return "above threshold"
        if self.work >= work:
            return "work budget"
        return "time cap" if self.past_deadline() else ""

    def progress_info(self, elapsed):
        """The progress callback's dict: the bracket of what is sought (the max over the rows when
        only it is asked for, whose attained end is the largest row's; else the range over every
        row's bracket), cells, seconds and open cells."""
        low = np.max(self.best) if self.max_only else np.min(self.best)
        return dict(lower=float(low), upper=float(np.max(self.upper())), cells=self.work, elapsed=elapsed,
                    open=int(self.seq.size))

    def past_deadline(self):
        return self.deadline is not None and self.clock() > self.deadline

    def offer(self, P, vals):
        with np.errstate(invalid="ignore"):
            j = np.argmax(np.where(np.isfinite(vals), vals, -_INF), axis=0)
        v = vals[j, np.arange(vals.shape[1])]
        better = np.isfinite(v) & (v > self.best)
        self.best = np.where(better, v, self.best)
        self.bestx[better] = P[j[better]]

    def evaluate(self, lo, hi, comp):
        ev = self.evaluator
        return self.be.evaluate(lo, hi, comp) if ev is None else ev.evaluate(self.be, lo, hi, comp)

    def add(self, lo, hi, ev, parent_ub, comp):
        """Put evaluated cells in the pool; cells with a monotone face go to that face (re-evaluated)."""
        self.work += ev.count
        self.offer(ev.c, ev.clo)
        ub = np.minimum(ev.ub, parent_ub)
        red, flo, fhi, active = self.to_faces(lo, hi, ub, ev.mono)
        if np.any(red):
            # the rows still above their targets peak on the face; the others
            # are below theirs on the whole cell, bounded by their ub there
            self.pruned = np.maximum(self.pruned, np.max(np.where(active[red], -_INF, ub[red]), axis=0))
            self.faces += int(np.count_nonzero(red))
            keep = ~red
            self._append(lo[keep], hi[keep], ub[keep], ev.score[keep])
            flo, fhi, fc = flo[red], fhi[red], comp[red]
            self.add(flo, fhi, self.evaluate(flo, fhi, fc), ub[red], fc)
        else:
            self._append(lo, hi, ub, ev.score)
        self.prune()

    def to_faces(self, lo, hi, ub, mono):
        """(red, lo', hi', active): the cells (k,) that have a face where every row above its
        target (``active``, (k, m)) peaks, by certain monotonicity in some coordinate."""
        with np.errstate(invalid="ignore"):
            active = ~(ub <= self.target()[None, :])
        some = np.any(active, axis=1)[:, None]
        act = active[:, :, None]
        inc = some & np.all((mono > 0) | ~act, axis=1) & (hi > lo)
        dec = some & np.all((mono < 0) | ~act, axis=1) & (hi > lo) & ~inc
        flo, fhi = np.where(inc, hi, lo), np.where(dec, lo, hi)
        return np.any(inc | dec, axis=1), flo, fhi, active

    def _append(self, lo, hi, ub, score):
        seq = np.arange(self.count, self.count + lo.shape[0])
        self.count += lo.shape[0]
        self.lo, self.hi = np.vstack([self.lo, lo]), np.vstack([self.hi, hi])
        self.ub = np.vstack([self.ub, ub])
        self.score = np.vstack([self.score, np.where(hi > lo, score, 0.0)])
        self.seq = np.concatenate([self.seq, seq])

    def prune(self):
        """Drop the cells every row of which is at most its target."""
        with np.errstate(invalid="ignore"):
            done = np.all(self.ub <= self.target()[None, :], axis=1)
        if np.any(done):
            self.pruned = np.maximum(self.pruned, np.max(self.ub[done], axis=0))
            self._keep(~done)

    def _keep(self, mask):
        self.lo, self.hi, self.ub = self.lo[mask], self.hi[mask], self.ub[mask]
        self.score, self.seq = self.score[mask], self.seq[mask]

    def excess(self):
        """(k, m) how far each row of each cell is above its best, relative."""
        best = np.full_like(self.best, np.max(self.best)) if self.max_only else self.best
        with np.errstate(invalid="ignore"):
            e = (self.ub - best[None, :]) / np.maximum(np.abs(best), self.tiny)[None, :]
        return np.where(np.isnan(e), _INF, e)

    def step(self, batch, chunk=None):
        """Bisect the ``batch`` cells of largest excess; with a deadline, in chunks of ``chunk``
        cells, the cells not reached when it passes going back to the pool whole.

        Returns True if the deadline passed within the round.
        """
        ex = self.excess()
        worst = np.max(ex, axis=1)
        order = np.lexsort((self.seq, -worst))[:batch]
        row = np.argmax(ex[order], axis=1)
        lo, hi, ub, score, seq = self.lo[order], self.hi[order], self.ub[order], self.score[order], self.seq[order]
        mask = np.ones(self.seq.size, dtype=bool)
        mask[order] = False
        self._keep(mask)
        d = np.argmax(score, axis=1)
        ar = np.arange(d.size)
        mid = 0.5 * (lo[ar, d] + hi[ar, d])
        ok = (score[ar, d] > 0) & (lo[ar, d] < mid) & (mid < hi[ar, d])
        if np.any(~ok):
            self.stuck = np.maximum(self.stuck, np.max(ub[~ok], axis=0))
        lo, hi, ub, d, mid, row = lo[ok], hi[ok], ub[ok], d[ok], mid[ok], row[ok]
        score, seq = score[ok], seq[ok]
        ar = np.arange(d.size)
        H1, L2 = hi.copy(), lo.copy()
        H1[ar, d] = mid
        L2[ar, d] = mid
        chunk = max(1, d.size if chunk is None else chunk)
        for s0 in range(0, d.size, chunk):
            if s0 > 0 and self.past_deadline():
                self.lo, self.hi = np.vstack([self.lo, lo[s0:]]), np.vstack([self.hi, hi[s0:]])
                self.ub, self.score = np.vstack([self.ub, ub[s0:]]), np.vstack([self.score, score[s0:]])
                self.seq = np.concatenate([self.seq, seq[s0:]])
                return True
            sl = slice(s0, s0 + chunk)
            CL, CH = np.vstack([lo[sl], L2[sl]]), np.vstack([H1[sl], hi[sl]])
            comp = np.concatenate([row[sl], row[sl]])
            self.add(CL, CH, self.evaluate(CL, CH, comp), np.vstack([ub[sl], ub[sl]]), comp)
        return False

    def climb(self, problem, lo, hi, starts, rows):
        """Offer the points a local search of ``problem`` reaches from ``starts`` (if it has one)."""
        if not hasattr(problem, "local_max") or len(rows) == 0:
            return
        X = problem.local_max(starts, rows, lo, hi)
        self.offer(X, problem.eval_points(X)[0])

    def climb_from_pool(self, problem, lo, hi):
        """A local search for each row still above its target, from the centre of its highest cell."""
        if not self.seq.size:
            return
        with np.errstate(invalid="ignore"):
            open_rows = np.flatnonzero(np.max(self.ub, axis=0) > self.target())
        top = np.argmax(np.where(np.isnan(self.ub), _INF, self.ub)[:, open_rows], axis=0)
        self.climb(problem, lo, hi, 0.5 * (self.lo[top] + self.hi[top]), open_rows)

    def upper(self):
        top = np.max(self.ub, axis=0) if self.seq.size else np.full(self.be.m, -_INF)
        return np.maximum.reduce([top, self.best, self.pruned, self.stuck])


_CHUNK = 512  # cells bisected between two looks at the clock when a deadline is set


def shared_max(problem, lo, hi, *, gap=1e-2, tiny=1e-12, work=DEFAULT_WORK, max_seconds=None, lower_hint=None,
               batch=4096, progress=None, seed=0, evaluator=None, clock=time.perf_counter, threshold=None):
    """Certified maxima of every row of ``problem`` over the box, in one search.

    Parameters
    ----------
    problem : InverseProblem
    lo, hi : (n,) arrays
    gap, tiny, work, max_seconds, lower_hint, batch, progress
        As in :func:`dracon.verify.certify.float_bb.certified_max`; ``gap``
        applies to every row, ``work`` counts the cells of the whole search.
        ``max_seconds`` is honoured within a round too (the clock is read
        every 512 bisections).
    seed : int
        Seed of the 256 random points that start the attained values.
    evaluator : object, optional
        Bounds the batches of cells (:mod:`dracon.verify.certify.parallel`; None: here).
    clock : callable
        Seconds (the time cap's clock; tests pass a fake one).
    threshold : float, optional
        Decide ``max_r y_r <= threshold`` instead of bracketing to the gap
        (None: off, the search above unchanged). The search then stops as
        soon as a row's certainly attained value exceeds ``threshold`` (note
        "above threshold"), drops a cell once each row on it is at most
        ``max(threshold, its target)`` (so a sup well below the threshold
        passes fast: every ``upper <= threshold``, note "at most the
        threshold" unless the gap was reached too), and otherwise stops at the
        gap or the budget as without it.

    Returns
    -------
    tuple of MaxResult
        One per row (``work`` and ``seconds`` are those of the whole search).
    """
    t0 = clock()
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    be = RowsBackend(problem)
    s = _Shared(be, float(gap), float(tiny), evaluator, clock, None if max_seconds is None else t0 + max_seconds,
                None if threshold is None else float(threshold))
    rng = np.random.default_rng(seed)
    P = np.vstack([0.5 * (lo + hi), lo + (hi - lo) * rng.random((256, lo.size))]
                  + ([] if lower_hint is None else [np.clip(np.atleast_2d(lower_hint), lo, hi)]))
    s.offer(P, problem.eval_points(P)[0])
    s.climb(problem, lo, hi, s.bestx, np.arange(be.m))
    comp = np.zeros(1, dtype=int)
    s.add(lo[None].copy(), hi[None].copy(), s.evaluate(lo[None], hi[None], comp), np.full((1, be.m), _INF), comp)
    reason, last = "", t0
    chunk = None if max_seconds is None else _CHUNK
    while s.seq.size:
        reason = s.stop_reason(work)
        if reason:
            break
        now = clock()
        if progress is not None and now - last > 0.25:
            last = now
            progress(s.progress_info(now - t0))
        if s.step(min(batch, s.seq.size, max(1, (work - s.work) // 2)), chunk):
            reason = "time cap"
            break
        # each row's best point is a candidate for every other row (the row
        # sums peak where their entries do): points of the box, so sound
        B = s.bestx[np.all(np.isfinite(s.bestx), axis=1)]
        if B.size:
            s.offer(B, problem.eval_points(B)[0])
        s.climb_from_pool(problem, lo, hi)
        s.prune()
    if not reason and s.above():
        reason = "above threshold"
    elif not reason and threshold is not None and np.max(s.upper()) <= threshold:
        reason = "at most the threshold"
    return _results(problem, s, reason, clock() - t0)


def _results(problem, s, reason, seconds):
    up = s.upper()
    out = []
    for r in range(problem.m):
        x = None if not np.all(np.isfinite(s.bestx[r])) else s.bestx[r].copy()
        low, u = float(s.best[r]), float(up[r])
        vf = recheck(_RowView(problem, r), x, low, u) if x is not None else math.nan
        g = u - low if x is not None else _INF
        rel = g / max(abs(low), s.tiny) if x is not None else _INF
        done = x is not None and g <= s.gap * max(abs(low), s.tiny)
        notes = [] if done else [reason or "cells that cannot be split still exceed the target"]
        if done and s.threshold is not None and reason:  # the decision's outcome, whether or not the gap closed
            notes = [reason]
        if not math.isfinite(u):
            notes.append("no finite enclosure of M^-1 on some cell (Krawczyk test r < 1 failed)")
        out.append(MaxResult(lower=low, upper=u, witness=x, value_float=vf, gap=g, rel_gap=rel, work=s.work,
                             open_cells=int(s.seq.size), seconds=seconds, status="converged" if done else "budget",
                             output=(r,), absolute=False, method="shared-inverse", notes=notes))
    return tuple(out)
