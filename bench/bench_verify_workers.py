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

Each configuration runs in a fresh Python process (no cache shared between
them; imports and the design step are not timed). Printed per configuration: wall time, CPU time of this process and
of its children, the evaluator's statistics (cells bounded here and on the
workers with their CPU seconds, seconds waited, transfer, start-up). Because
the machine may be shared, the speed-up is also *estimated* from CPU times,
which load inflates far less than wall times: with T1 the 1-worker run's CPU
time, D the main process's CPU time in the 2-worker run, B the busiest task
worker's and A all workers' CPU time, the 2-worker wall time on an idle
machine lies between max(D, B, (D + A) / 2) (the main process's own work
always overlaps the workers') and D + B (it never does): the speed-up
estimate is T1 over each. Start-up and transfer are printed beside them.

Run: ``python bench/bench_verify_workers.py [--case NAME] [--work N] [--skip-dask]``
(planar-3-link: a few minutes). Exit status 1 if the numbers differ between
configurations or the measured speed-up is below 1.7x.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

from dracon import api
from dracon.verify.certify import parallel
from dracon.verify.checks import verify


def _cpu():
    return time.process_time() + resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime


def measure(case, gap, work, config, address=None):
    """(wall s, CPU s, WorkerStats as a dict, numbers) of one verification run in this process."""
    make = {"1 worker": parallel.Serial, "2 workers": lambda: parallel.LocalWorkers(2),
            "Dask LocalCluster(2)": lambda: parallel.DaskWorkers(address)}[config]
    result = api.design(case=case)
    t0, c0 = time.perf_counter(), _cpu()
    with make() as ev:
        v = verify(result, gap=gap, work=work, evaluator=ev)
        stats = ev.stats()
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    numbers = [[k, b.lower, b.upper, b.work] for k, b in v.bounds.items()] + [[c.verdict for c in v.checks]]
    return wall, cpu, stats.to_dict(), numbers


def _in_subprocess(args, config, address=None):
    """:func:`measure` in a fresh Python process (no cache shared between configurations)."""
    cmd = [sys.executable, __file__, "--case", args.case, "--gap", repr(args.gap), "--work", str(args.work),
           "--config", config] + (["--address", address] if address else [])
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    wall, cpu, st, numbers = json.loads(out.strip().splitlines()[-1])
    return wall, cpu, parallel.WorkerStats(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in st.items()}), \
        numbers


def _dask_cluster():
    from distributed import LocalCluster

    return LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="planar-3-link")
    ap.add_argument("--gap", type=float, default=None, help="default: 0.05 (planar-3-link), else 0.01")
    ap.add_argument("--work", type=int, default=None, help="cells per quantity (default: verify's default)")
    ap.add_argument("--skip-dask", action="store_true")
    ap.add_argument("--config", help=argparse.SUPPRESS)  # one configuration, in a subprocess
    ap.add_argument("--address", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    from dracon.verify.certify.results import DEFAULT_WORK

    args.gap = args.gap if args.gap is not None else (0.05 if args.case == "planar-3-link" else 0.01)
    args.work = args.work or DEFAULT_WORK
    if args.config:
        print(json.dumps(measure(args.case, args.gap, args.work, args.config, args.address)))
        return 0
    print(f"verify {args.case}, gap {args.gap:g}, work {args.work} cells per quantity; {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f} at start; each configuration in a fresh process")
    runs = {c: _in_subprocess(args, c) for c in ("1 worker", "2 workers")}
    if not args.skip_dask:
        with _dask_cluster() as cl:
            runs["Dask LocalCluster(2)"] = _in_subprocess(args, "Dask LocalCluster(2)", cl.scheduler_address)
    print(f"{'':<22} {'wall s':>8} {'CPU s':>8}  evaluator")
    for label, (wall, cpu, st, _) in runs.items():
        print(f"{label:<22} {wall:>8.2f} {cpu:>8.2f}  {st.summary()}")
    same = all(r[3] == runs["1 worker"][3] for r in runs.values())
    w1, t1, s1, _ = runs["1 worker"]
    w2, c2, s2, _ = runs["2 workers"]
    busiest = max(s2.cpu_tasks, default=0.0)
    away = sum(s2.cpu_tasks) + sum(s2.cpu_away)
    driver = c2 - away  # CPU of the main process (and of finished children other than workers)
    low = t1 / (driver + busiest)  # no overlap of the main process with the task workers
    high = t1 / max(driver, busiest, (driver + away) / 2)  # full overlap on 2 cores
    print(f"1 worker: {t1:.2f} s CPU; 2 workers: {c2:.2f} s CPU in all, main process {driver:.2f} s, task workers "
          f"{', '.join(f'{c:.2f}' for c in s2.cpu_tasks) or '-'} s, batch worker "
          f"{', '.join(f'{c:.2f}' for c in s2.cpu_away) or '-'} s ({s2.tasks} quantities run whole on workers)")
    print(f"overhead: start-up {s2.start:.3f} s, transfer {s2.transfer:.3f} s ({s2.bytes_sent / 1e6:.1f} MB, "
          f"{s2.backends_sent} back ends), CPU of the 2-worker run over the 1-worker one {c2 - t1:+.2f} s")
    print(f"estimated speed-up on an idle machine, from these CPU times: between {low:.2f}x (the main process "
          f"never overlaps the workers) and {high:.2f}x (it always does)")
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
