"""Benchmark: ``dracon codegen --check`` repeated in one process, with and without the compile cache.

The paper's design, double, host target, without the loop check (its two
cvodes runs do not depend on the cache): a first check, the same files
checked again, and the files with joint 1's kernel changed (what a test of
a planted fault or a notebook's second design does). Each is run with the
cache (``dracon.codegen.toolchain.COMPILE_CACHE``) and with
``DRACON_COMPILE_CACHE=0``; CPU is this process's plus the compilers' and
programs' it waited for. Not a test: it prints what it measures (the
compile cache changes CPU and wall time only, never a check's verdict or
numbers: it prints whether the reports are equal).

    python bench/bench_check.py        # about 15 s
"""

from __future__ import annotations

import dataclasses
import os
import resource
import time

from dracon import api
from dracon.codegen import generate
from dracon.codegen.check import check
from dracon.codegen.toolchain import COMPILE_CACHE


def _timed(dr, gen):
    """(report, wall s, CPU s incl. children, hits, misses) of one check."""
    c0, s0, h0, m0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.process_time(), COMPILE_CACHE.hits, \
        COMPILE_CACHE.misses
    t0 = time.perf_counter()
    rep = check(dr, gen, count=10000, loop=False)
    wall = time.perf_counter() - t0
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = time.process_time() - s0 + (c1.ru_utime + c1.ru_stime) - (c0.ru_utime + c0.ru_stime)
    return rep, wall, cpu, COMPILE_CACHE.hits - h0, COMPILE_CACHE.misses - m0


def main():
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")
    dr = api.design(case="yuan-book-1988")
    gen = generate(dr)
    name = "yuan_book_1988_j1.c"
    changed = dataclasses.replace(gen, files={**gen.files, name: gen.files[name].replace("a3=5.;", "a3=5.000001;")})
    check(dr, gen, count=100, loop=False)  # warm-up: imports, CasADi's maps (then cleared)
    reports = {}
    for label, env in (("cache off", "0"), ("cache on", "1")):
        os.environ["DRACON_COMPILE_CACHE"] = env
        COMPILE_CACHE.clear()
        for what, g in (("first check", gen), ("same files again", gen), ("joint 1 changed", changed)):
            rep, wall, cpu, hits, misses = _timed(dr, g)
            reports[(label, what)] = [(c.name, c.passed, c.value) for c in rep.checks]
            done = "every compile run" if env == "0" else f"compiles {misses:2d} run, {hits:2d} from the cache"
            print(f"{label:9s} {what:17s} {wall:6.2f} s wall {cpu:6.2f} s CPU  {done}; passed {rep.passed}")
    same = all(reports[("cache off", w)] == reports[("cache on", w)]
               for w in ("first check", "same files again", "joint 1 changed"))
    print(f"reports with and without the cache equal (names, verdicts, values): {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
