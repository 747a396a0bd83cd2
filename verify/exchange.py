"""The pointwise form's least rho: exchange rounds, each ended by one certified decision.

By the pointwise form (METHOD.md s.5) a rho works iff
``max_i sup_X ratio_i(X; rho) <= 1`` with ``ratio_i = (|D_i| + sum_j |E_ij|
(|k_j| + rho_j)) / rho_i``. The least rho with every ratio <= ``1/(1 + m)``
on a finite set S of points is an LP (:func:`dracon.verify.rho.pointwise_lp`
with ``scale``); over the whole operating set a rho is certified by one
search. A round, at the margin ``m``:

1. *Float exchange* (cheap, heuristic, never certifies anything): the LP's
   rho on S; the ratios at that rho in floats at a seeded sample of the set
   and along a local random search from each row's worst sample points
   (:class:`RatioSampler`: the LP's own terms ``a``, ``B``, computed once per
   point, so any rho costs a few array operations); the points where a ratio
   exceeds ``(1 + FLOAT_TOLERANCE) / (1 + m)`` join S, and again, until none
   does (or :data:`FLOAT_ITERATIONS`).
2. *Certified decision* of ``max_i sup ratio_i(cand) <= 1`` for that rho,
   at the threshold ``T = 1 - widening`` (the compact-vs-derived slack,
   rounded down), within :data:`ROUND_WORK_SHARE` of ``--work`` cells (n
   times that from 4 joints, like every shared search):
   ``shared_max(threshold=T)`` on the structured problem from 4 joints, the
   engine's ``certify_le`` otherwise. It stops at the first point certainly
   above T, when every cell is at most T (the round passes), or at the gap
   or the budget (undecided).
3. The margins go down :data:`ROUND_MARGINS` (those above the run's gap;
   one no rho meets on S is passed over) while the rounds pass; the tightest
   pass is the form's certified rho. A round that does not pass adds each
   row's best point of its search to S; before any pass, one that found a
   point above T is played again at the same margin (at most
   :data:`MAX_ROUNDS` rounds).

Why: scaling the LP's least rho by a factor (the rounds before these) leaves
the rows whose ratio is mostly ``sum_j |E_ij| rho_j / rho_i`` (the wrist
rows of puma560, rho_i ~ 0.04 against rho_j ~ 50) at 1, which no search can
certify; a margin on every ratio can be. Measured on puma560 at ``--gap
0.05``: margin 0.1 passes in 8069 cells, the LP least rho x 1.1 stayed at
[0.98, 1.024] after 62407 (session 5).

Soundness rests on step 2 alone: a pass means the certified upper bound of
``max_i ratio_i(cand)`` over the whole set, widened by the slack, is <= 1.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
from flint import arb

from dracon.design.split import sample_box

from .closed_form import down
from .operating import restrict
from .rho import lp_terms, lp_terms_function, pointwise_lhs, pointwise_lp
from .structured import pointwise_at, structured_decision
from .verdicts import Bound, Check
from .widening import widen

__all__ = ["ROUNDS_NOTE", "ROUND_MARGINS", "MAX_ROUNDS", "ROUND_WORK_SHARE", "FLOAT_ITERATIONS", "FLOAT_TOLERANCE", "RatioSampler",
           "RoundOutcome", "float_exchange", "decide_round", "pointwise_form"]

#: what the rounds' rows of the bounds table are (a note of the run when they ran)
ROUNDS_NOTE = ("pointwise_ratio_least_rho[k] are the rounds of the pointwise form's least rho: each decides whether "
               "max_i sup ratio_i <= 1 at its rho (passed when upper <= 1), not a bracket to the gap")
#: each round's candidate is the least rho on the points with every ratio <= 1 / (1 + margin);
#: the rounds go down this ladder while they pass (see :class:`_Rounds`), the margins above the run's gap
ROUND_MARGINS = (0.5, 0.2, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001)
#: most rounds (an "above" round before any pass is played again)
MAX_ROUNDS = 8
#: each round's certified search may use this fraction of --work cells (n times that from 4 joints,
#: like every shared search)
ROUND_WORK_SHARE = 0.02
#: most LP + float-search iterations per round
FLOAT_ITERATIONS = 40
#: a point joins the LP's set when a float ratio there exceeds 1 + this at the LP's least rho
FLOAT_TOLERANCE = 1e-3
_SAMPLES = 4096
_CLIMB_STEPS = (0.2, 0.2, 0.05, 0.05, 0.01, 0.01)
_CLIMB_TRIES = 32
_CLIMB_STARTS = 4


class RatioSampler:
    """Float values of the pointwise ratios at many points of the set, for any rho.

    Parameters
    ----------
    ab : casadi.Function
        :func:`dracon.verify.rho.lp_terms_function`.
    beta : (n,) array
    lo, hi : (3n,) arrays
        The operating box of X = [q, dq, r].
    count : int
        Points of the seeded sample: half uniform, half with every velocity
        and reference at an end of its range (where |k_j| and the Coriolis
        terms of |D_i| peak).
    seed : int
    """

    def __init__(self, ab, beta, lo, hi, count=_SAMPLES, seed=0):
        self.ab, self.beta = ab, np.asarray(beta, float)
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        self.rng = np.random.default_rng(seed)
        n = self.beta.size
        X = self.lo + (self.hi - self.lo) * self.rng.random((count, self.lo.size))
        half = count // 2
        X[half:, n:] = np.where(self.rng.random((count - half, 2 * n)) < 0.5, self.lo[n:], self.hi[n:])
        self.X = X
        self.a, self.B = lp_terms(ab, X, self.beta)

    def terms(self, X):
        """a (k, n), B (k, n, n) at the (k, 3n) points ``X``."""
        return lp_terms(self.ab, X, self.beta)

    @staticmethod
    def ratios(rho, a, B):
        """(k, n) ratio_i = (a_i + sum_j B_ij rho_j) / rho_i in floats."""
        return (a + np.einsum("kij,j->ki", B, rho)) / rho

    def add(self, X):
        """Points to search from too (e.g. a certified search's best points)."""
        a, B = self.terms(X)
        self.X, self.a, self.B = np.vstack([self.X, X]), np.vstack([self.a, a]), np.concatenate([self.B, B])

    def worst(self, rho):
        """((n, 3n), (n,)): each row's worst point found and its float ratio there (a local search
        from each row's :data:`_CLIMB_STARTS` worst points of the sample)."""
        R = self.ratios(rho, self.a, self.B)
        n = rho.size
        top = np.argsort(-R, axis=0, kind="stable")[:_CLIMB_STARTS]  # (starts, n)
        rows = np.tile(np.arange(n), top.shape[0])
        j = top.ravel()
        x, v = self.climb(rho, self.X[j].copy(), R[j, rows].copy(), rows)
        best = np.array([np.flatnonzero(rows == r)[np.argmax(v[rows == r])] for r in range(n)])
        return x[best], v[best]

    def climb(self, rho, x, v, rows):
        """Random search from the points ``x`` (s, 3n), of values ``v`` (s,) of the rows ``rows`` (s,),
        for larger values of those rows."""
        s, d = x.shape
        ar, span = np.arange(s), self.hi - self.lo
        for step in _CLIMB_STEPS:
            Y = x[:, None, :] + step * span * self.rng.standard_normal((s, _CLIMB_TRIES, d))
            Y = np.minimum(np.maximum(Y, self.lo), self.hi)  # clipping also tries the faces
            R = self.ratios(rho, *self.terms(Y.reshape(-1, d))).reshape(s, _CLIMB_TRIES, rho.size)
            own = R[ar, :, rows]  # (s, tries): each start's row at the points tried from it
            k = np.argmax(own, axis=1)
            better = own[ar, k] > v
            x[better], v[better] = Y[ar, k][better], own[ar, k][better]
        return x, v


@dataclass(frozen=True)
class _PointSet:
    """The LP's points S (k, 3n) and their terms."""

    X: np.ndarray
    a: np.ndarray
    B: np.ndarray

    def plus(self, X, terms):
        a, B = terms
        return _PointSet(np.vstack([self.X, X]), np.vstack([self.a, a]), np.concatenate([self.B, B]))


def float_exchange(S, sampler, scale=1.0):
    """LP on S (every ratio <= ``scale``) and the float search, until no point found exceeds
    ``scale * (1 + FLOAT_TOLERANCE)``.

    Returns
    -------
    (PointwiseLP, _PointSet, int)
        The last LP, the grown set and the iterations run.
    """
    for it in range(1, FLOAT_ITERATIONS + 1):
        lp = pointwise_lp(S.a, S.B, scale=scale)
        if not lp.feasible:
            return lp, S, it
        x, v = sampler.worst(lp.rho)
        new = v > scale * (1.0 + FLOAT_TOLERANCE)
        if not np.any(new):
            return lp, S, it
        S = S.plus(x[new], sampler.terms(x[new]))
    return lp, S, FLOAT_ITERATIONS


@dataclass(frozen=True)
class RoundOutcome:
    """One round's certified decision.

    Attributes
    ----------
    verdict : {"pass", "above", "undecided"}
    bound : Bound
        The bracket of max_i sup ratio_i(cand) reached (upper widened by the slack).
    points : (k, 3n) array
        Each row's best point of the search (for the next round's LP).
    reason : str
        Why the search stopped.
    """

    verdict: str
    bound: Bound
    points: np.ndarray
    reason: str


def _threshold(slack):
    """The search's threshold: 1 - slack rounded down (1 when there is no slack)."""
    return 1.0 if not slack else down(arb(1) - arb(float(slack)))


def _round_bound(run, name, low, upper, witness, status, t0, work, reason):
    return Bound(name, float(low), float(upper), witness, status, time.perf_counter() - t0, int(work),
                 run.arithmetic, reason)


def _decide_shared(run, name, cand, threshold, work, hints, built):
    """The round's decision by the structured shared search (from 4 joints)."""
    t0 = time.perf_counter()
    Pb = pointwise_at(run, built, cand)
    idx = Pb[1]
    res = structured_decision(run, Pb, threshold, work, name, hints[:, idx])
    lows = [r.lower if r.witness is not None else -math.inf for r in res]
    k = int(np.argmax(lows))
    upper = max(r.upper for r in res)
    full = []
    for r in res:
        w = 0.5 * (run.lo + run.hi)
        if r.witness is not None:
            w[idx] = r.witness
        full.append(w)
    pts = np.array([full[i] for i, r in enumerate(res) if r.witness is not None]).reshape(-1, run.lo.size)
    if lows[k] > threshold:
        verdict, reason = "above", f"ratio[{k}] = {lows[k]:.8g} > {threshold:.8g} certainly attained at a point"
    elif upper <= threshold:
        verdict, reason = "pass", f"every cell at most {threshold:.8g}"
    else:
        said = " ".join(nt for r in res for nt in r.notes)
        stop = [why for why in ("work budget", "time cap") if why in said]
        verdict = "undecided"
        reason = stop[0] if stop else f"the gap ({run.gap:g}) closed with {threshold:.8g} inside the bracket"
    status = "decided" if verdict != "undecided" else ("budget" if reason == "work budget" else
                                                        "time cap" if reason == "time cap" else "converged")
    return verdict, _round_bound(run, name, lows[k], upper, full[k], status, t0, res[0].work, reason), pts


def _decide_generic(run, name, cand, threshold, work, hints):
    """The round's decision by the engine's ``certify_le`` on the derived (or compact) graph."""
    t0 = time.perf_counter()
    Xr, sub, idx, mid = restrict(pointwise_lhs(run.Q, cand), run.X, run.lo, run.hi)
    fun = run.compile(sub, Xr)
    r = run.engine.certify_le(fun, run.lo[idx], run.hi[idx], threshold, output=list(range(sub.numel())), work=work,
                              max_seconds=run.limits.seconds_left(), lower_hint=hints[:, idx],
                              progress=run.ticker(name, work), evaluator=run.evaluator)
    w = mid.copy()
    if r.witness is not None:
        w[idx] = r.witness
    verdict = {"pass": "pass", "fail": "above"}.get(r.verdict, "undecided")
    reason = {"pass": f"every cell at most {threshold:.8g}",
              "fail": f"a point certainly above {threshold:.8g} (max_i ratio_i = {r.lower:.8g})"}.get(r.verdict, r.reason)
    status = "decided" if verdict != "undecided" else run.limits.status(r)
    pts = w[None] if r.witness is not None else np.zeros((0, run.lo.size))
    return verdict, _round_bound(run, name, r.lower, r.upper, w, status, t0, r.work, reason), pts


def decide_round(run, name, cand, slack, work, hints, structured=None):
    """Certified decision of ``max_i sup ratio_i(cand) <= 1`` over the set (see the module docstring).

    Parameters
    ----------
    run : the verification run (``dracon.verify.checks``)
    name : str
    cand : (n,) array
        The candidate rho.
    slack : float
        What the compact-vs-derived difference adds to the ratio (0: none).
    work : int
        Most cells of the search.
    hints : (k, 3n) array
        Points seeding the search's attained values.
    structured : tuple, optional
        :func:`dracon.verify.structured.pointwise_problem`'s result (from 4 joints); None: ``certify_le``.

    Returns
    -------
    RoundOutcome
    """
    threshold = _threshold(slack)
    if structured is not None:
        verdict, b, pts = _decide_shared(run, name, cand, threshold, work, hints, structured)
    else:
        verdict, b, pts = _decide_generic(run, name, cand, threshold, work, hints)
    b = widen(b, slack)
    if verdict == "pass" and not b.upper <= 1.0:  # the widening's own rounding: not certified after all
        verdict = "undecided"
    return RoundOutcome(verdict, b, pts, b.why)


class _Rounds:
    """The exchange rounds' state: the margin ladder's place, the points, the tightest round passed.

    The first round asks for the largest margin (:data:`ROUND_MARGINS`);
    each pass tries the next, smaller one; the first round that does not
    pass after a pass ends the rounds (the tightest pass is the form's rho).
    Before any pass, a round that finds a point above 1 is played again
    at the same margin with the points found; an undecided one ends them.
    """

    def __init__(self, run, rho_req, slack, k_sup, structured, work, S):
        self.run, self.rho_req, self.slack, self.k_sup = run, rho_req, slack, k_sup
        self.structured, self.work = structured, work
        self.i, self.count, self.done, self.S = 0, 0, False, S
        # only margins above the gap: one at the gap asks the search to resolve the ratio to the gap,
        # where the brackets stop (puma560 at --gap 0.05: 0.1 passes in 8069 cells, 0.05 not in 12000)
        self.margins = [m for m in ROUND_MARGINS if m > run.gap] or [ROUND_MARGINS[0]]
        self.best = None  # (cand, margin, points, Bound) of the tightest round passed
        self.last = "the time cap had passed"

    def next_margin(self):
        """bool: whether another round is to be played."""
        return not self.done and self.i < len(self.margins)

    def play(self, sampler):
        """Play a round from the points so far (``S``, grown here): a fail Check when no finite rho
        exists, else None.

        A margin no rho meets on the points (the LP infeasible) is passed over for the next one,
        without a certified search.
        """
        run, margin, rnd = self.run, self.margins[self.i], self.count
        lp, S, iters = float_exchange(self.S, sampler, 1.0 / (1.0 + margin))
        self.S = S
        plain = pointwise_lp(S.a, S.B)
        if not plain.feasible:
            self.rho_req["pointwise_lower"] = None
            return Check("pointwise_form", "fail", None, None, None,
                         f"the LP for the least rho is infeasible on {len(S.X)} operating points: no finite "
                         f"rho exists by the pointwise form at this beta")
        self.rho_req["pointwise_lower"] = plain.rho.tolist()
        if not lp.feasible:
            self.last, self.i = f"no rho has every ratio <= 1/(1 + {margin:g}) on the points", self.i + 1
            return None
        self.count += 1
        name = f"pointwise_ratio_least_rho[{rnd}]"
        run.say(f"certifying {name} (least rho on {len(S.X)} points with every ratio <= 1/(1 + {margin:g}), "
                f"after {iters} LP and float-search iterations; is the ratio <= 1 on the whole set?) ...")
        out = decide_round(run, name, lp.rho, self.slack.ratio(lp.rho, self.k_sup), self.work,
                           sampler.worst(lp.rho)[0], self.structured)
        more = "" if out.verdict != "undecided" else f" ({out.bound.work} cells; more --work gives each round more)"
        why = "" if out.verdict == "pass" else (f"{name}: round {rnd} of the pointwise form (margin {margin:g}) did "
                                                f"not pass: {out.verdict}, {out.reason}{more}")
        run.bounds[name] = replace(out.bound, why=why)
        run.report(out.bound)
        run.say(f"  round {rnd}: {out.verdict}, {out.bound.work} of {self.work} cells: {out.reason}")
        if out.verdict == "pass":
            self.best, self.i = (lp.rho, margin, len(S.X), out.bound), self.i + 1
            return None
        self.last = f"round {rnd} (margin {margin:g}): {out.verdict}, {out.reason}"
        if len(out.points):
            self.S = S.plus(out.points, sampler.terms(out.points))
            sampler.add(out.points)
        self.done = self.best is not None or out.verdict == "undecided"
        return None


def pointwise_form(run, rho_req, rho_d, slack, k_sup, ab, structured=None):
    """The pointwise form's Check: the least rho by exchange rounds (module docstring), certified.

    Parameters
    ----------
    run : the verification run
    rho_req : dict
        Receives ``"pointwise"`` (the certified rho, or None) and ``"pointwise_lower"`` (the last LP's).
    rho_d : (n,) array
        The design's rho (for the text).
    slack : CompactSlack
    k_sup : (n,) array
        Certified sup |k_j| (for the slack).
    ab : casadi.Function or None
        :func:`lp_terms_function` (None: made here).
    structured : tuple, optional
        :func:`dracon.verify.structured.pointwise_problem`'s result (from 4 joints).

    Returns
    -------
    Check
    """
    result, lo, hi = run.result, run.lo, run.hi
    if ab is None and run.limits.expired():
        rho_req["pointwise_lower"] = None
        return Check("pointwise_form", "undecided", None, None, None, "not started: the time cap had passed")
    ab = lp_terms_function(result) if ab is None else ab
    beta = np.asarray(result.beta, float)
    X0 = np.vstack([sample_box(lo, hi, 256, 0)] + [b.witness for b in run.bounds.values()])
    S, sampler = _PointSet(X0, *lp_terms(ab, X0, beta)), RatioSampler(ab, beta, lo, hi)
    work = max(1, int(ROUND_WORK_SHARE * run.limits.work)) * (result.design.n if structured is not None else 1)
    rho_req["pointwise_lower"] = None
    rounds = _Rounds(run, rho_req, slack, k_sup, structured, work, S)
    while rounds.next_margin() and rounds.count < MAX_ROUNDS and not run.limits.expired():
        failed = rounds.play(sampler)
        if failed is not None:
            return failed
    if rounds.best is not None:
        cand, margin, size, b = rounds.best
        rho_req["pointwise"] = cand.tolist()
        tighter = f"; not tighter: {rounds.last}" if rounds.done else ""
        return Check("pointwise_form", "pass", b.lower, b.upper, None,
                     f"certified sufficient rho = {np.round(cand, 6).tolist()} (least on {size} points with every "
                     f"ratio <= 1/(1 + {margin:g})); the design has {rho_d.tolist()}{tighter}")
    last = rounds.last
    low = rho_req.get("pointwise_lower")
    least = "" if low is None else f" {np.round(low, 6).tolist()}"
    return Check("pointwise_form", "undecided", None, None, None,
                 f"least rho on {len(rounds.S.X)} points{least} not certified after {rounds.count} rounds of at "
                 f"most {work} cells each; last: {last}",
                 f"would help: more --work (each round's search gets {ROUND_WORK_SHARE:g} of it"
                 f"{', times n' if structured is not None else ''}) or --max-seconds; the form is reported, "
                 "not part of the verdict")
