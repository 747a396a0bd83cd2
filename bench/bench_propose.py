"""Benchmark of ``dracon propose``: the design helper's search, before and after its fast path.

Target (issue 7 item 8, the suite's cost): the helper's own work
(:func:`dracon.verify.propose.propose`) at least 4x less CPU than the
reference path on the paper's arm (``yuan-book-1988``) and on
``planar-3-link``, with the same verdict and the same numbers up to the
reference LP solver's tolerance.

Per case, in one process and one run:

- the compact model and the LP terms' casadi function (built once and cached
  for both paths: a cost of any first call, unchanged by the fast path);
- the reference path: every LP of the beta search by HiGHS
  (``pointwise_lp``, scipy's linprog) on the casadi function itself
  (``LPTerms(..., split=False)``), i.e. the helper before the fast path;
- the fast path: policy iteration (``least_rho``; the count of LPs it left
  to HiGHS is printed) on the split terms (``LPTerms``);
- CPU seconds (``time.process_time``) and wall seconds of each, their ratio,
  and the largest relative differences of beta, rho and rho_least.

Run: ``python bench/bench_propose.py`` (about 30 s alone). Exit status 1 if
a target is missed or a verdict differs.
"""

from __future__ import annotations

import functools
import os
import sys
import time

import numpy as np

from dracon import api
from dracon.verify import propose as P
from dracon.verify.operating import operating_set
from dracon.verify.rho import LPTerms, lp_terms_function, pointwise_lp

CASES = [("yuan-book-1988", 4.0), ("planar-3-link", 4.0), ("docs/tutorial/my-arm.toml", None)]


class _Counter:
    """least_rho, counting the LPs it leaves to HiGHS (None)."""

    def __init__(self, fun):
        self.fun, self.calls, self.undecided = fun, 0, 0

    def __call__(self, *args, **kwargs):
        out = self.fun(*args, **kwargs)
        self.calls += 1
        self.undecided += out is None
        return out


def _timed(result, opset):
    c0, w0 = time.process_time(), time.perf_counter()
    prop = P.propose(result, opset)
    return prop, time.process_time() - c0, time.perf_counter() - w0


def _reference(result, opset):
    """propose with the search's LPs on HiGHS and the terms from the casadi function."""
    saved = P.solve_pointwise, P.LPTerms
    P.solve_pointwise = pointwise_lp
    P.LPTerms = functools.partial(LPTerms, split=False)
    try:
        return _timed(result, opset)
    finally:
        P.solve_pointwise, P.LPTerms = saved


def _rel(x, y):
    if x is None or y is None:
        return "-" if x is None and y is None else "one None"
    return f"{float(np.max(np.abs(np.asarray(x) - np.asarray(y)) / np.abs(np.asarray(y)))):.2g}"


def run_case(case, target):
    result = api.design(file=case) if case.endswith(".toml") else api.design(case=case)
    opset = operating_set(result.design)
    c0 = time.process_time()
    lp_terms_function(result)  # compact model (trigsimp), cached for both paths
    build = time.process_time() - c0
    ref, ref_cpu, ref_wall = _reference(result, opset)
    counter = _Counter(P.least_rho)
    P.least_rho = counter
    try:
        fast, cpu, wall = _timed(result, opset)
    finally:
        P.least_rho = counter.fun
    ratio = ref_cpu / cpu
    ok = ref.feasible == fast.feasible and (target is None or ratio >= target)
    print(f"{case:28s} {build:7.2f} {ref_cpu:8.2f} {ref_wall:8.2f} {cpu:7.2f} {wall:7.2f} {ratio:6.1f}x "
          f"{'>= ' + str(target) if target else '(context)':>9s}  {ref.feasible!s:5s} {fast.feasible!s:5s} "
          f"{_rel(fast.beta, ref.beta):>8s} {_rel(fast.rho, ref.rho):>8s} {_rel(fast.rho_least, ref.rho_least):>8s} "
          f"{counter.undecided}/{counter.calls}")
    return ok


def main():
    print(f"load average {os.getloadavg()[0]:.2f}; CPU and wall seconds of propose() per case")
    print(f"{'case':28s} {'compact':>7s} {'ref cpu':>8s} {'ref wall':>8s} {'cpu':>7s} {'wall':>7s} {'ratio':>7s} "
          f"{'target':>9s}  {'ref':5s} {'fast':5s} {'d beta':>8s} {'d rho':>8s} {'d least':>8s} to HiGHS")
    ok = all([run_case(case, target) for case, target in CASES])
    print("all targets met" if ok else "TARGET MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
