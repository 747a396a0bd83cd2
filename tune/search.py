"""The tuner's search: coarse to fine over each joint's knobs (``dracon tune``).

1. beta from the design helper once (:func:`dracon.verify.propose.propose`
   on the given design): beta is set by the contraction of |E| and barely
   moves with the reference model (the paper's arm: [0.003938, 0.01958] at
   w = 1 and [0.003937, 0.01961] at w = 120), so one search serves all.
2. coarse: one bandwidth for every joint on a geometric grid scaled to the
   sampling rate (w h from 0.01 to 0.3, extended down to ``W_FLOOR`` at
   short periods: :func:`w_grid`), damping 1 and 2;
3. shape: from the two best, damping, boundary-layer gain and integral gain
   one at a time;
4. joints: each joint's bandwidth alone, then the common bandwidth finer;
5. explore: ``EXPLORE`` candidates with every knob of every joint drawn
   log-uniformly about the best (w and zeta within 3x, the layer and
   integral gains 5x; seeded): the joints need not share a shape (on the
   paper's arm under the strict torque limit the best elbow is stiff and
   lightly damped, the best shoulder soft and heavily damped), and the
   knobs interact through the coupling, which one-at-a-time steps miss;
6. corners: the best few so far are simulated at every payload x mass-scale
   corner;
7. polish: a (1+1) evolution strategy from the best complete one, every
   trial at every corner (``POLISH_EVALS`` trials by default);
8. ridge (``dracon tune --ridge N``, none by default): the same strategy
   stepping in each joint's in-layer PID gains (c, k, k_i)
   (:func:`dracon.tune.candidate.loop_gains`) instead of the knobs. Every
   knob moves all three gains at once, so the front's ridge is narrow in
   the knobs and wide in the gains: on the paper's arm under the strict 2x
   limit on the finite-difference drive (``--explore 300 --polish 200``),
   200 ridge trials take the best complete candidate from 2.050x of the
   baseline at 10.2 mrad to 2.036x at 8.5 mrad (tolerance 0.01 rad), and
   from 2.021x to 2.007x at 10.95 mrad (tolerance 0.011 rad). On such a
   drive the peak demand jumps by up to 5 % under 1e-4 changes of the gains
   (which encoder counts fall where the demand peaks), so both stages end
   on a favourable draw; ``dracon tune``'s velocity-noise finding gives the
   spread.

Until stage 6 a candidate is simulated at the heaviest corner only
(:attr:`Evaluator.screen`): it binds when any corner does.

A candidate's score is the larger of worst error / tolerance and peak
torque / limit (diverged or chattering last); the chosen design is the
complete candidate with the least score, so the one that meets the
specification with the most margin on the constraint that binds.
"""

from __future__ import annotations

import math

import numpy as np

from .candidate import Knobs, knobs_of_gains, loop_gains

__all__ = ["search", "w_grid", "W_GRID", "W_FLOOR", "SURVIVORS", "SHAPE_STEPS", "ZETA_GRID", "EXPLORE",
           "POLISH_EVALS", "SEED", "RIDGE_EVALS", "RIDGE_STEP"]

# Coarse grid of w h (bandwidth times period).
W_GRID = tuple(np.geomspace(0.01, 0.3, 8))
# Lowest bandwidth of the coarse grid at any rate, rad/s: what the arm's gravity
# sag needs does not rise with the sampling rate, while finite-difference
# velocity noise does (x4 at 4 kHz), so at short periods the best bandwidth
# lies below 0.01 / h.
W_FLOOR = 10.0
# Candidates of the explore stage (about the best so far, screening corner only).
EXPLORE = 30
# The polish stage's trials, its first and smallest spread (fractions of the explore stage's).
POLISH_EVALS = 40
POLISH_SCALE = 0.25
POLISH_MIN = 0.03
# The ridge stage's trials by default (none), and its first, smallest and largest step
# (standard deviation of the log of each gain; the ES widens it 1.3x on a success, narrows it 0.9x on a failure).
RIDGE_EVALS = 0
RIDGE_STEP = (0.1, 0.01, 0.5)
# Seed of the explore and polish stages' draws (a tune is reproducible).
SEED = 0
# Coarse damping values.
ZETA_GRID = (1.0, 2.0)
# Candidates simulated at every corner.
SURVIVORS = 5


class _Log:
    """The evaluations so far, de-duplicated by knobs."""

    def __init__(self, ev, spec, progress):
        self.ev, self.spec, self.progress = ev, spec, progress
        self.all = {}

    def add(self, knobs, stage):
        k = knobs.key()
        if k in self.all:
            return self.all[k]
        e = self.ev.evaluate(knobs, stage)
        if e is not None:
            self.all[k] = e
            if self.progress:
                self.progress(f"tune {stage}: {e.headline()}")
        return e

    def best(self, count=1, complete=False):
        pool = [e for e in self.all.values() if e.complete or not complete]
        return sorted(pool, key=lambda e: e.score(self.spec))[:count]

    def complete(self, e):
        c = self.ev.complete(e)
        self.all[e.knobs.key()] = c
        if self.progress:
            self.progress(f"tune corners: {c.headline()}")
        return c


# The shape stage's steps, each a factor on one knob of every joint.
SHAPE_STEPS = ({"zeta": 0.7}, {"zeta": 1.4}, {"zeta": 1.4}, {"layer": 0.2}, {"layer": 3.0}, {"integral": 0.3},
               {"integral": 3.0})


def _scale(factors):
    """A step: knobs -> knobs scaled by ``factors`` (a named function, not a closure over a loop)."""
    return _Step(factors)


class _Step:
    def __init__(self, factors):
        self.factors = factors

    def __call__(self, k):
        return k.scaled(**self.factors)


def _descend(log, start, steps, stage):
    """Greedy: keep each step that lowers the score."""
    best = start
    for make in steps:
        e = log.add(make(best.knobs), stage)
        if e is not None and e.score(log.spec) < best.score(log.spec):
            best = e
    return best


def w_grid(period):
    """The coarse grid of common bandwidths, rad/s: ``W_GRID / period``, extended down to ``W_FLOOR``."""
    top = W_GRID[-1] / period
    lo = min(W_GRID[0] / period, W_FLOOR)
    count = len(W_GRID) + max(0, int(math.ceil(math.log(W_GRID[0] / period / lo) / math.log(top / (W_GRID[0] / period))
                                               * (len(W_GRID) - 1) - 1e-9)))
    return tuple(float(x) for x in np.geomspace(lo, top, count))


class _Spread:
    """Log-uniform spreads of the explore stage: per knob, the largest factor either way."""

    FACTORS = {"w": 3.0, "zeta": 3.0, "layer": 5.0, "integral": 5.0}

    def __init__(self, rng, n):
        self.rng, self.n = rng, n

    def __call__(self, k, scale=1.0):
        """``k`` with every knob of every joint multiplied by exp(U(-1, 1) * scale * log factor)."""
        return k.scaled(**{name: tuple(np.exp(self.rng.uniform(-1.0, 1.0, self.n) * scale * math.log(f)))
                           for name, f in self.FACTORS.items()})


def _explore(log, start, spread, count):
    """``count`` candidates spread about ``start`` (screening corner only): the best of them and ``start``."""
    best = start
    for _ in range(count):
        e = log.add(spread(start.knobs), "explore")
        if e is not None and e.score(log.spec) < best.score(log.spec):
            best = e
    return best


def _polish(log, start, spread, count):
    """(1+1) evolution strategy from ``start``, every trial at every corner (``count`` trials).

    A trial multiplies every knob by a log-uniform factor of width ``scale``
    (of the explore stage's spreads); a success widens it 1.5x, a failure
    narrows it 0.85x (down to POLISH_MIN), so it settles on the front's ridge
    the knobs' redundancy makes (w, zeta and the layer gain act through two
    gains, stiffness and damping).
    """
    best, scale, spec = log.complete(start), POLISH_SCALE, log.spec
    for _ in range(count):
        e = log.add(spread(best.knobs, scale), "polish")
        if e is not None and not e.diverged and e.score(spec) < best.score(spec):
            e = log.complete(e)
        if e is not None and e.complete and e.score(spec) < best.score(spec):
            best, scale = e, scale * 1.5
        else:
            scale = max(scale * 0.85, POLISH_MIN)
    return best


def _ridge(log, start, rng, count, beta):
    """(1+1) evolution strategy in the PID gains (c, k, k_i) of every joint from ``start`` (``count`` trials).

    Each trial multiplies every gain by exp(N(0, step^2)) and keeps each
    joint's boundary-layer gain (how c splits between the reference
    model and psi); a trial no reference model makes is a failure. As in
    :func:`_polish`, a trial is simulated at every corner only when it beats
    the best at the screening corner.
    """
    best, spec = log.complete(start), log.spec
    step, lo, hi = RIDGE_STEP
    for _ in range(count):
        g = np.asarray(loop_gains(best.knobs, beta), float)
        k = knobs_of_gains(g * np.exp(rng.normal(0.0, step, g.shape)), best.knobs.layer, beta)
        e = None if k is None else log.add(k, "ridge")
        if e is not None and not e.diverged and e.score(spec) < best.score(spec):
            e = log.complete(e)
        if e is not None and e.complete and e.score(spec) < best.score(spec):
            best, step = e, min(step * 1.3, hi)
        else:
            step = max(step * 0.9, lo)
    return best


def search(evaluator, spec, progress=None, explore=EXPLORE, polish=POLISH_EVALS, ridge=RIDGE_EVALS):
    """Run the search.

    Parameters
    ----------
    evaluator : Evaluator
    spec : TuneSpec
    progress : callable(str), optional
    explore : int
        Candidates of the explore stage (``dracon tune --explore``; more
        search a wider neighbourhood at about 0.2 s of CPU each on the
        paper's arm at 1 kHz).
    polish : int
        Trials of the polish stage (``dracon tune --polish``; each at every
        corner).
    ridge : int
        Trials of the ridge stage (``dracon tune --ridge``; seeded apart
        from the other stages, so ``ridge = 0`` searches as before).

    Returns
    -------
    (list of Evaluation, Evaluation or None)
        Every evaluation, and the best complete one (None when no candidate
        has a finite rho).
    """
    n = evaluator.base.design.n
    log = _Log(evaluator, spec, progress)
    for z in ZETA_GRID:
        least = math.inf
        for w in w_grid(spec.period):
            e = log.add(Knobs((w,) * n, (z,) * n, (0.3,) * n, (0.1,) * n), "coarse")
            if e is None:
                continue
            if e.diverged or e.worst_error > 10 * least:
                break  # the sampled loop has lost stability: faster ones lose it too
            least = min(least, e.worst_error)
    if not log.all:
        return [], None
    tops = log.best(2)
    shaped = [_descend(log, t, [_scale(f) for f in SHAPE_STEPS], "shape") for t in tops]
    best = min(shaped, key=lambda e: e.score(spec))
    steps = []
    for i in range(n):
        for f in (0.7, 1.4):
            fac = [1.0] * n
            fac[i] = f
            steps.append(_scale({"w": tuple(fac)}))
    steps += [_scale({"w": 0.85}), _scale({"w": 1.18})]
    best = _descend(log, best, steps, "joints")
    spread = _Spread(np.random.default_rng(SEED), n)
    if math.isfinite(best.score(spec)):
        _explore(log, best, spread, int(explore))
    done = [log.complete(e) for e in log.best(SURVIVORS)]
    best = min(done, key=lambda e: e.score(spec))
    if math.isfinite(best.score(spec)):
        best = _polish(log, best, spread, int(polish))
        if ridge:
            _ridge(log, best, np.random.default_rng(SEED + 1), int(ridge), evaluator.base.beta)
    chosen = log.best(1, complete=True)
    return list(log.all.values()), (chosen[0] if chosen else None)
