"""Benchmark of ``dracon verify`` on 1 and 2 local worker processes and on a Dask cluster.

Target (issue 9, part 4): speed-up from 1 to 2 workers of at least 1.7x on
this machine, the same numbers whatever the number of workers, and the cost
of the Dask path against local processes.

The workload is a whole verification run (every quantity and check, as
``dracon verify`` does it) of ``planar-3-link`` at the default work: most
of its time goes into batches of thousands of cells (the d[i] and the
pointwise ratio), the part workers share. The paper's arm is too small to
pay for a second process (its quantities converge in a few rounds of a
few cells each; ``--case yuan-book-1988`` shows it).

Each configuration runs on a fresh design result (no cache shared between
them). Printed per configuration: wall time, CPU time of this process and
of its children, the evaluator's statistics (cells bounded here and on the
workers with their CPU seconds, seconds waited, transfer, start-up). Because
the machine may be shared, the speed-up is also *estimated* from CPU times,
which load inflates far less than wall times: with T1 the 1-worker run's CPU
time and S its CPU time on batches big enough to split, Amdahl's bound is
1 / (f + (1 - f) / 2) with serial fraction f = 1 - S / T1, and the estimate
adds what the 2-worker run measured as overhead (start-up and transfer):
T1 / (T1 - S / 2 + start + transfer).

Run: ``python bench/bench_verify_workers.py [--case NAME] [--work N] [--skip-dask]``
(planar-3-link: a few minutes). Exit status 1 if the numbers differ between
configurations or the measured speed-up is below 1.7x.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time

from dracon import api
from dracon.verify.certify import parallel
from dracon.verify.checks import verify


def _cpu():
    return time.process_time() + resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime


def measure(case, gap, work, make):
    """(wall s, CPU s, WorkerStats, numbers) of one verification run with the evaluator ``make()``."""
    result = api.design(case=case)  # fresh: nothing cached from another configuration
    t0, c0 = time.perf_counter(), _cpu()
    with make() as ev:
        v = verify(result, gap=gap, work=work, evaluator=ev)
        stats = ev.stats()
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    numbers = ({k: (b.lower, b.upper, b.work) for k, b in v.bounds.items()}, [c.verdict for c in v.checks])
    return wall, cpu, stats, numbers


def _dask_cluster():
    from distributed import LocalCluster

    return LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="planar-3-link")
    ap.add_argument("--gap", type=float, default=None, help="default: 0.05 (planar-3-link), else 0.01")
    ap.add_argument("--work", type=int, default=None, help="cells per quantity (default: verify's default)")
    ap.add_argument("--skip-dask", action="store_true")
    args = ap.parse_args(argv)
    from dracon.verify.certify.results import DEFAULT_WORK

    gap = args.gap if args.gap is not None else (0.05 if args.case == "planar-3-link" else 0.01)
    work = args.work or DEFAULT_WORK
    print(f"verify {args.case}, gap {gap:g}, work {work} cells per quantity; {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f} at start")
    runs = {"1 worker": measure(args.case, gap, work, parallel.Serial),
            "2 workers": measure(args.case, gap, work, lambda: parallel.LocalWorkers(2))}
    if not args.skip_dask:
        with _dask_cluster() as cl:
            runs["Dask LocalCluster(2)"] = measure(args.case, gap, work,
                                                   lambda: parallel.DaskWorkers(cl.scheduler_address))
    print(f"{'':<22} {'wall s':>8} {'CPU s':>8}  evaluator")
    for label, (wall, cpu, st, _) in runs.items():
        print(f"{label:<22} {wall:>8.2f} {cpu:>8.2f}  {st.summary()}")
    same = all(r[3] == runs["1 worker"][3] for r in runs.values())
    w1, t1, s1, _ = runs["1 worker"]
    w2, _, s2, _ = runs["2 workers"]
    big = s1.cpu_big
    f = 1.0 - big / t1
    amdahl = 1.0 / (f + (1.0 - f) / 2.0)
    overhead = s2.start + s2.transfer
    estimate = t1 / (t1 - big / 2.0 + overhead)
    print(f"1 worker: {t1:.2f} s CPU, {big:.2f} s of it on batches >= {parallel.MIN_SPLIT} cells: serial "
          f"fraction {f:.1%}, Amdahl bound for 2 workers {amdahl:.2f}x")
    print(f"2 workers: start-up {s2.start:.3f} s, transfer {s2.transfer:.3f} s ({s2.bytes_sent / 1e6:.1f} MB, "
          f"{s2.backends_sent} back ends), waited {s2.wait:.2f} s; estimated speed-up on an idle machine "
          f"{estimate:.2f}x")
    sp = w1 / w2
    print(f"measured speed-up 1 -> 2 workers: {sp:.2f}x (target 1.7x; load average now "
          f"{os.getloadavg()[0]:.2f})")
    if "Dask LocalCluster(2)" in runs:
        wd, _, sd, _ = runs["Dask LocalCluster(2)"]
        print(f"Dask / local processes: {wd / w2:.2f}x the wall time (connect {sd.start:.2f} s, transfer "
              f"{sd.transfer:.2f} s, waited {sd.wait:.2f} s)")
    print(f"identical bounds and verdicts across configurations: {same}")
    return 0 if same and sp >= 1.7 else 1


if __name__ == "__main__":
    sys.exit(main())
