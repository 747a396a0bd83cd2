"""Benchmark: a Monte-Carlo robustness study of the paper's arm on 1 and 2 workers, and on Dask.

Targets (issue 11): 1,000 runs (the paper's move, 5 s at h = 1 ms, payload
0..10 kg, mass scale 0.8..1.2, offsets +-0.01 rad, 17-bit encoder,
finite-difference velocity, one sample of delay) in <= 30 s; speed-up from
1 to 2 local workers >= 1.7x; the cost of the Dask path against local
processes.

What is measured, in this order:

1. the set-up of a study in a fresh process state: building the
   evaluator and compiling it to C (gcc, about 1 s); it is cached in the
   process for the next study of the same design, period, options and drive
   (the draws do not matter), as a session running several studies sees it;
2. the study on 1 worker and on 2 local workers (forked after the
   compile: they inherit it), both with the evaluator already compiled, so
   the two differ only in how the runs are spread;
3. unless ``--skip-dask``: the same study on a Dask ``LocalCluster`` of 2
   processes (each Dask worker unpickles the design result and compiles the evaluator on
   its first chunk: that is in its wall time).

Printed per configuration: wall time, CPU time of this process and its
finished children, CPU seconds of the runs (summed in the workers). As the
machine may be shared, the speed-up is also *estimated* from CPU times:
with R the runs' CPU seconds on 1 worker and c the largest chunk's share,
2 workers need about R / 2 + c (plus the set-up, once, in a cold
process): the estimate for a warm and a cold process is printed beside the
measured one, and the ratio of the 1-worker runs' CPU seconds to those of
the busiest process of the 2-worker run. Outcomes must be identical across
configurations.

    python bench/bench_robustness.py [--runs N] [--skip-dask]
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


def _cpu():
    return time.process_time() + resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime


def study(dr, runs, **where):
    """(wall s, CPU s, result) of one study."""
    c0, t0 = _cpu(), time.perf_counter()
    res = api.robustness(dr, runs=runs, payload=(0.0, 10.0), mass_scale=(0.8, 1.2), offset=0.01, seed=1, **where)
    return time.perf_counter() - t0, _cpu() - c0, res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--skip-dask", action="store_true")
    args = ap.parse_args(argv)
    dr = api.design(loads_design(case_text("yuan-book-1988") + DRIVE, "yuan-book-1988 + 17-bit drive"))
    print(f"paper's arm, {args.runs} runs, 5 s at h = 1 ms each, payload 0..10 kg, mass scale 0.8..1.2, "
          f"offset +-0.01 rad, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start")
    cold_wall, cold_cpu, first = study(dr, 1, workers=1)  # builds and compiles the evaluator
    setup = first.execution["setup_s"]
    print(f"set-up (evaluator built and compiled, cold): {setup:.2f} s wall; a 1-run study {cold_wall:.2f} s "
          f"wall, {cold_cpu:.2f} s CPU")
    rows = {"1 worker": study(dr, args.runs, workers=1), "2 workers": study(dr, args.runs, workers=2)}
    if not args.skip_dask:
        from distributed import LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
            rows["Dask LocalCluster(2)"] = study(dr, args.runs, scheduler=cl.scheduler_address)
    print(f"{'':<22} {'wall s':>8} {'CPU s':>8} {'runs CPU s':>11} {'per process':>20} {'ms/run':>7}")
    for label, (wall, cpu, res) in rows.items():
        ex = res.execution
        per = ", ".join(f"{c:.2f}" for c in ex["cpu_s_per_process"])
        print(f"{label:<22} {wall:>8.2f} {cpu:>8.2f} {ex['runs_cpu_s']:>11.2f} {per:>20} "
              f"{1e3 * wall / args.runs:>7.2f}")
    outs = [r[2].to_dict()["runs"] for r in rows.values()]
    same = all(o == outs[0] for o in outs)
    w1, w2 = rows["1 worker"][0], rows["2 workers"][0]
    r1 = rows["1 worker"][2].execution["runs_cpu_s"]
    chunk = r1 / len(range(0, args.runs, max(1, -(-args.runs // 32))))  # one of the 2-worker run's chunks
    est_warm = r1 / (r1 / 2 + chunk)
    est_cold = (setup + r1) / (setup + r1 / 2 + chunk)
    # the same from the 2-worker run's own CPU seconds (its busiest process): on a
    # loaded machine each process is slower than alone, so this one is lower
    busiest = max(rows["2 workers"][2].execution["cpu_s_per_process"])
    print(f"speed-up 1 -> 2 workers: measured {w1 / w2:.2f}x (evaluator compiled); estimated from CPU times "
          f"{est_warm:.2f}x compiled, {est_cold:.2f}x counting a cold set-up of {setup:.2f} s; from the 2-worker "
          f"run's busiest process ({busiest:.2f} s) {r1 / busiest:.2f}x (target 1.7x; load average now "
          f"{os.getloadavg()[0]:.2f})")
    if "Dask LocalCluster(2)" in rows:
        print(f"Dask / local processes: {rows['Dask LocalCluster(2)'][0] / w2:.2f}x the wall time (each Dask "
              f"worker unpickles the design result and compiles the evaluator on its first chunk)")
    print(f"outcomes identical across configurations: {same}")
    worst = rows["1 worker"][2].worst
    print(f"worst max|e_q| = {worst.worst_error:.4g} rad (run #{worst.perturbation.index})")
    fastest = min(r[0] for r in rows.values())
    ok_time, ok_speed = fastest + setup <= 30.0, w1 / w2 >= 1.7
    print(f"target 1,000 runs <= 30 s: {'met' if ok_time else 'MISSED'} ({fastest + setup:.1f} s with the "
          f"set-up); speed-up >= 1.7x: {'met' if ok_speed else 'MISSED'}")
    return 0 if ok_time and ok_speed and same else 1


if __name__ == "__main__":
    sys.exit(main())
