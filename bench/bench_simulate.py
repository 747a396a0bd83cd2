"""Benchmark: 5 s of the paper's case, both adaptive controllers.

Target: <= 20 ms wall for the two continuous runs, (3-5) and (3-13), with
cvodes. Beside it, scipy's solve_ivp (RK45) on the same CasADi right-hand
side (wrapped as a Python callable) and the ratio. Not a test: it prints what
it measures.

    python bench/bench_simulate.py [--repeat N]
"""

from __future__ import annotations

import argparse
import sys
import statistics
import time

import numpy as np

from dracon import api
from dracon.simulate import ClosedLoop, Law, SimOptions, run_law

LAWS = (Law("decentralized", True, False), Law("decentralized", True, True))


def _both(dr, opts, loop, method, rtol=None, atol=None):
    return [run_law(dr, law, opts, method=method, loop=loop, rtol=rtol, atol=atol) for law in LAWS]


def _time(fn, repeat):
    ts = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), min(ts), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args(argv)
    dr = api.design(case="yuan-book-1988")
    opts = SimOptions(period=None, baselines=False, check=False).resolved(dr.design)
    print(f"paper's case, t_end = {opts.t_end:g} s, output step {opts.output_step:g} s, "
          f"rtol {opts.rtol:g}, atol {opts.atol:g}; (3-5) and (3-13)")

    # Cold: closed-loop SX graph and cvodes integrators built inside the timing.
    def cold():
        return _both(dr, opts, ClosedLoop(dr, dr.dynamics, "decentralized"), "cvodes")

    med, best, _ = _time(cold, max(3, args.repeat // 4))
    print(f"cvodes, cold (build + run):      median {med * 1e3:8.2f} ms, best {best * 1e3:8.2f} ms"
          f" -> target 20 ms {'met' if med <= 0.020 else 'MISSED'}")
    loop = ClosedLoop(dr, dr.dynamics, "decentralized")
    _both(dr, opts, loop, "cvodes")  # builds and caches the integrators
    med_cv, best_cv, runs = _time(lambda: _both(dr, opts, loop, "cvodes"), args.repeat)
    print(f"cvodes, warm (integrators built): median {med_cv * 1e3:8.2f} ms, best {best_cv * 1e3:8.2f} ms"
          f" -> target 20 ms {'met' if med_cv <= 0.020 else 'MISSED'}")
    ok = med <= 0.020 and med_cv <= 0.020

    ref = [run_law(dr, law, opts, loop=loop, rtol=1e-12, atol=1e-13) for law in LAWS]
    for rtol, atol in ((opts.rtol, opts.atol), (1e-6, 1e-8)):
        med_rk, best_rk, rk = _time(lambda: _both(dr, opts, loop, "RK45", rtol, atol), 3)
        err = max(float(np.max(np.abs(a.state[:, :4] - b.state[:, :4]))) for a, b in zip(rk, ref))
        fev = [r.info["rhs_evaluations"] for r in rk]
        print(f"scipy RK45 rtol {rtol:g}: median {med_rk * 1e3:8.1f} ms (fevals {fev}), "
              f"max |q, dq - tight cvodes| = {err:.2e}; ratio RK45 / cvodes warm = {med_rk / med_cv:.1f}")
    err_cv = max(float(np.max(np.abs(a.state[:, :4] - b.state[:, :4]))) for a, b in zip(runs, ref))
    print(f"cvodes at rtol {opts.rtol:g}: max |q, dq - tight cvodes| = {err_cv:.2e}")
    print("target (both controllers, 5 s, <= 20 ms cold and warm):", "PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
