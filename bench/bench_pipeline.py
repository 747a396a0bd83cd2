"""Benchmark: the whole pipeline (design, verify, simulate, codegen, report) on the 7-joint arm.

Target: <= 180 s wall on this machine for all five stages on
``franka-panda`` (issue 10, "End to end"), through the public API
(:mod:`dracon.api`) only, in one process. Each stage runs once: the design
step's DesignResult is handed to every later stage, and the report is
handed the verify, simulate and codegen results (``api.report(...,
verify_result=, simulate_result=, codegen_result=)``), so it computes none
of them again; it only draws the figures and writes the files.

verify gets a budget of cells per quantity (``--verify-work``, a count)
and a wall-clock cap (``--verify-seconds``): on 7 joints even 10 cells per
quantity cost about 190 s of CPU (measured on this machine: the ~70
quantities each pay a fixed cost before their first cell), so the count
alone cannot fit the target and the cap (a hard one once verify's time cap
is an absolute deadline) bounds the stage. What verify does not decide is
``undecided``, and the table names those checks with the reason verify
gives (an ``undecided`` check is reported, not counted as a failure).

Every stage's wall time, CPU time (this process and its reaped children,
e.g. verify's workers) and share of the total are printed, with the load
average before and after (the machine is shared).

Exit status 1 when a stage raises, codegen's check or the report fails, or the total
misses the target (verify's ``fail`` and ``undecided`` verdicts are findings about the
design, printed with their reasons).

    python bench/bench_pipeline.py [--case franka-panda] [--verify-work N] [--verify-seconds S] [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
import traceback
from pathlib import Path

TARGET_S = 180.0
# Cells of certified branch and bound per quantity for the 7-joint arm, and verify's wall-clock cap:
# a third of the target for the stage (bench/README.md has the measurements).
VERIFY_WORK = 10
VERIFY_SECONDS = 40.0
STAGES = ("design", "verify", "simulate", "codegen", "report")


def _cpu():
    """CPU seconds (user + system) of this process and its reaped children."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def _verify_summary(res):
    """(status, detail lines) of a VerifyResult: each check's verdict, the undecided and failed ones with why."""
    verdicts = [(c.name, c.verdict, c.message) for c in res.checks]
    undecided = [(n, m) for n, v, m in verdicts if v == "undecided"]
    failed = [n for n, v, _ in verdicts if v == "fail"]
    status = "fail" if failed else ("undecided" if undecided else "pass")
    lines = [", ".join(f"{n}={v}" for n, v, _ in verdicts)]
    lines += [f"undecided {n}: {m}" for n, m in undecided]
    lines += [f"failed {n}: {m}" for n, v, m in verdicts if v == "fail"]
    return status, lines


def _codegen_summary(res):
    rep = res.report
    if rep is None:
        return "ok", [f"{len(res.files)} files in {res.out} (no check)"]
    # A check that says UNDECIDED (the Python sampled run chatters, so nothing can match it) is a
    # finding about the design, as verify's undecided; a check that fails is a failure of the C.
    undecided = [c for c in rep.checks if not c.passed and c.detail.startswith("UNDECIDED")]
    bad = [c for c in rep.checks if not c.passed and c not in undecided]
    status = "fail" if bad else ("undecided" if undecided else "pass")
    return status, [rep.headline()] + [f"failed {c.name}: {c.detail}" for c in bad] + \
        [f"undecided {c.name}: {c.detail}" for c in undecided]


def _report_summary(res):
    return ("pass" if not res.failed else "fail"), [res.headline()] + \
        [f"stage {s} failed: {why}" for s, why in res.failed]


class Stages:
    """The five stages, each run once, each later one on the results of the earlier ones."""

    def __init__(self, args, out):
        self.args, self.out, self.got = args, out, {}

    def design(self):
        from dracon import api

        res = api.design(case=self.args.case)
        return res, ("ok", [res.headline()])

    def verify(self):
        from dracon import api

        res = api.verify(self.got["design"], work=self.args.verify_work, max_seconds=self.args.verify_seconds or None)
        return res, _verify_summary(res)

    def simulate(self):
        from dracon import api

        res = api.simulate(self.got["design"])
        return res, ("ok", [res.headline()])

    def codegen(self):
        from dracon import api

        res = api.codegen(self.got["design"], out=self.out / "codegen", check=True)
        return res, _codegen_summary(res)

    def report(self):
        from dracon import api

        res = api.report(self.got["design"], out=self.out / "report", force=True,
                         verify_result=self.got.get("verify"), simulate_result=self.got.get("simulate"),
                         codegen_result=self.got.get("codegen"))
        return res, _report_summary(res)

    def run(self, name):
        """(status, detail lines, wall s, CPU s) of one stage; its result is kept for the next ones."""
        w0, c0 = time.perf_counter(), _cpu()
        try:
            res, (status, lines) = getattr(self, name)()
            self.got[name] = res
        except Exception as exc:  # noqa: BLE001 -- recorded in the table, the next stages still run
            tail = traceback.format_exc().strip().splitlines()[-1]
            status, lines = "error", [f"{type(exc).__name__}: {exc}"[:400], tail[:200]]
        return status, lines, time.perf_counter() - w0, _cpu() - c0


def _table(rows, total, total_cpu):
    print(f"\n{'stage':<9} {'status':<10} {'wall s':>8} {'share':>6} {'CPU s':>8}")
    for name, (status, _, secs, cpu) in rows.items():
        print(f"{name:<9} {status:<10} {secs:8.1f} {100 * secs / total:5.1f}% {cpu:8.1f}")
    print(f"{'total':<9} {'':<10} {total:8.1f} {'':>6} {total_cpu:8.1f}")
    print("\ndetails:")
    for name, (_, lines, _, _) in rows.items():
        for ln in lines:
            print(f"  {name}: {ln}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="franka-panda", help="built-in design (default franka-panda)")
    ap.add_argument("--verify-work", type=int, default=VERIFY_WORK,
                    help=f"verify's cells per quantity (default {VERIFY_WORK})")
    ap.add_argument("--verify-seconds", type=float, default=VERIFY_SECONDS,
                    help=f"verify's wall-clock cap, max_seconds (default {VERIFY_SECONDS:g}; 0: none)")
    ap.add_argument("--out", default=None, help="output directory (default: a temporary one, removed)")
    args = ap.parse_args(argv)
    tmp = None if args.out else tempfile.TemporaryDirectory(prefix="bench-pipeline-")
    out = Path(args.out if args.out else tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    print(f"case {args.case}, verify work {args.verify_work}, max_seconds {args.verify_seconds}, out {out}; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs", flush=True)
    stages, rows = Stages(args, out), {}
    t0, c0 = time.perf_counter(), _cpu()
    for name in STAGES:
        if "design" not in stages.got and name != "design":
            rows[name] = ("skipped", ["no design result"], 0.0, 0.0)
            continue
        rows[name] = stages.run(name)
        print(f"{name}: {rows[name][0]} ({rows[name][2]:.1f} s wall, {rows[name][3]:.1f} s CPU)", flush=True)
    total, total_cpu = time.perf_counter() - t0, _cpu() - c0
    _table(rows, total, total_cpu)
    # verify's fail / undecided verdicts are findings about the design, reported above; a stage that
    # raised, did not run, or whose C or report did not come out right is a failure of the pipeline.
    bad = [n for n, r in rows.items() if r[0] in ("error", "skipped") or (r[0] == "fail" and n != "verify")]
    met = total <= TARGET_S and not bad
    print(f"\npipeline on {args.case}: {total:.1f} s wall, {total_cpu:.1f} s CPU, target <= {TARGET_S:g} s: "
          f"{'met' if total <= TARGET_S else 'MISSED'}; stages failed: {', '.join(bad) or 'none'}; "
          f"load average {os.getloadavg()[0]:.1f}")
    if tmp is not None:
        tmp.cleanup()
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
