"""The tuner's search: coarse to fine over each joint's knobs (``dracon tune``).

1. beta from the design helper once (:func:`dracon.verify.propose.propose`
   on the given design): beta is set by the contraction of |E| and barely
   moves with the reference model (the paper's arm: [0.003938, 0.01958] at
   w = 1 and [0.003937, 0.01961] at w = 120), so one search serves all.
2. coarse: one bandwidth for every joint on a geometric grid scaled to the
   sampling rate (w h from 0.01 to 0.5), damping 1, at the nominal plant;
3. shape: from the two best, damping, boundary-layer gain and integral gain
   one at a time;
4. joints: each joint's bandwidth alone, then the common bandwidth finer;
5. corners: the best few so far are simulated at every payload x mass-scale
   corner; the best complete one is refined once more on its bandwidth.

A candidate's score is the larger of worst error / tolerance and peak
torque / limit (diverged or chattering last); the chosen design is the
complete candidate with the least score, so the one that meets the
specification with the most margin on the constraint that binds.
"""

from __future__ import annotations

import math

import numpy as np

from .candidate import Knobs

__all__ = ["search", "W_GRID", "SURVIVORS", "SHAPE_STEPS", "ZETA_GRID"]

# Coarse grid of w h (bandwidth times period).
W_GRID = tuple(np.geomspace(0.01, 0.3, 8))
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


def search(evaluator, spec, progress=None):
    """Run the search.

    Parameters
    ----------
    evaluator : Evaluator
    spec : TuneSpec
    progress : callable(str), optional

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
        for wh in W_GRID:
            e = log.add(Knobs((wh / spec.period,) * n, (z,) * n, (0.3,) * n, (0.1,) * n), "coarse")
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
    _descend(log, best, steps, "joints")
    done = [log.complete(e) for e in log.best(SURVIVORS)]
    best = min(done, key=lambda e: e.score(spec))
    for f in (0.8, 1.25):
        e = log.add(best.knobs.scaled(w=f), "refine")
        if e is not None and math.isfinite(e.score(spec)):
            log.complete(e)
    chosen = log.best(1, complete=True)
    return list(log.all.values()), (chosen[0] if chosen else None)
