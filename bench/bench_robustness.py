"""Benchmark: a Monte-Carlo robustness study of the paper's arm, 1 and 2 workers.

Targets: 1,000 runs (the paper's move, 5 s at h = 1 ms, payload 0..10 kg,
mass scale 0.8..1.2, offsets +-0.01 rad, 17-bit encoder, finite-difference
velocity, one sample of delay) in <= 30 s; speed-up from 1 to 2 local
workers >= 1.7x. Wall times include starting the workers and compiling
each worker's evaluator (about 1-2 s once per process). Prints a table and
whether the outcomes of the two runs are identical. Not a test: it prints
what it measures (on a shared machine, say how loaded it was: the load
average is printed).

    python bench/bench_robustness.py [--runs N] [--workers 1,2]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time

from dracon import api
from dracon.design.cases import case_text
from dracon.design.config import loads_design

DRIVE = '\n[drive]\nencoder_counts = 131072\nvelocity = "difference"\ndelay = 1\n'


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--workers", default="1,2")
    args = ap.parse_args(argv)
    workers = [int(x) for x in args.workers.split(",")]
    dr = api.design(loads_design(case_text("yuan-book-1988") + DRIVE, "yuan-book-1988 + 17-bit drive"))
    print(f"paper's arm, {args.runs} runs, 5 s at h = 1 ms each, payload 0..10 kg, mass scale 0.8..1.2, "
          f"offset +-0.01 rad, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start")
    rows, results = [], {}
    for w in workers:
        cpu0 = time.process_time() + resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime
        t0 = time.perf_counter()
        res = api.robustness(dr, runs=args.runs, payload=(0.0, 10.0), mass_scale=(0.8, 1.2), offset=0.01,
                             seed=1, workers=w)
        wall = time.perf_counter() - t0
        # CPU seconds of this process and its finished workers: what the study cost, whatever the load.
        cpu = time.process_time() + resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime - cpu0
        results[w] = res
        rows.append((w, wall, res.execution["wall_time_s"], cpu, os.getloadavg()[0]))
    base = rows[0][1]
    print(f"{'workers':>7} {'wall s':>8} {'study s':>8} {'ms/run':>8} {'CPU s':>8} {'speed-up':>9} {'load':>6}")
    for w, wall, study, cpu, load in rows:
        print(f"{w:>7} {wall:>8.2f} {study:>8.2f} {1e3 * study / args.runs:>8.2f} {cpu:>8.2f} "
              f"{base / wall:>9.2f} {load:>6.2f}")
    outs = [r.to_dict()["runs"] for r in results.values()]
    same = all(o == outs[0] for o in outs)
    print(f"outcomes identical across worker counts: {same}")
    worst = results[workers[0]].worst
    print(f"worst max|e_q| = {worst.worst_error:.4g} rad (run #{worst.perturbation.index})")
    fastest = min(r[1] for r in rows)
    ok_time = fastest <= 30.0
    ok_speed = len(rows) < 2 or base / rows[-1][1] >= 1.7
    print(f"target 1,000 runs <= 30 s: {'met' if ok_time else 'MISSED'} ({fastest:.1f} s); "
          f"speed-up >= 1.7x: {'met' if ok_speed else 'MISSED'}")
    return 0 if ok_time and ok_speed and same else 1


if __name__ == "__main__":
    sys.exit(main())
