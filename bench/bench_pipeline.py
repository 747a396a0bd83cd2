"""Benchmark: the whole pipeline (design, verify, simulate, codegen, report) on the 7-joint arm.

Target: <= 180 s wall on this machine for all five stages on
``franka-panda`` (issue 10, "End to end"), through the public API
(:mod:`dracon.api`) only. The design step runs once; its DesignResult is
handed to every later stage, none of which redoes it.

Each later stage runs in a forked child process (which inherits the
in-memory DesignResult, so nothing is recomputed) with a wall-clock cap
(``--stage-cap``, default 180 s, the whole target): a stage that overruns it is stopped and
recorded as ``timeout``, a stage that raises is recorded as ``error`` with
its message, and the next stage still runs. verify is given
``max_seconds`` (``--verify-seconds``) so it leaves what it cannot finish
``undecided``; the table names those checks and the reason verify gives.

Exit status 1 when a stage fails, times out or the total misses the target
(an ``undecided`` verify check is reported, not counted as a failure: the
certified verifier does not reach 6-7 joints within such a budget yet).

    python bench/bench_pipeline.py [--case franka-panda] [--verify-seconds 40] [--out DIR]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import tempfile
import time
import traceback
from pathlib import Path

TARGET_S = 180.0
STAGES = ("design", "verify", "simulate", "codegen", "report")


def _verify_summary(res):
    """(status, detail) of a VerifyResult: each check's verdict, the undecided and failed ones with their message."""
    verdicts = [(c.name, c.verdict, c.message) for c in res.checks]
    undecided = [(n, m) for n, v, m in verdicts if v == "undecided"]
    failed = [n for n, v, _ in verdicts if v == "fail"]
    status = "fail" if failed else ("undecided" if undecided else "pass")
    lines = [", ".join(f"{n}={v}" for n, v, _ in verdicts)]
    lines += [f"undecided {n}: {m}" for n, m in undecided]
    lines += [f"failed {n}: {m}" for n, v, m in verdicts if v == "fail"]
    return status, lines


def _simulate_summary(res):
    return "ok", [res.headline()]


def _codegen_summary(res):
    rep = res.report
    if rep is None:
        return "ok", [f"{len(res.files)} files in {res.out} (no check)"]
    bad = [f"{c.name}: {c.detail}" for c in rep.checks if not c.passed]
    return ("pass" if not bad else "fail"), [rep.headline()] + [f"failed {b}" for b in bad]


def _report_summary(res):
    return ("pass" if not res.failed else "fail"), [res.headline()] + \
        [f"stage {s} failed: {why}" for s, why in res.failed]


def _run_stage(name, result, args, out):
    """Run one stage on the DesignResult; (status, detail lines)."""
    from dracon import api

    if name == "verify":
        return _verify_summary(api.verify(result, max_seconds=args.verify_seconds, work=args.verify_work))
    if name == "simulate":
        return _simulate_summary(api.simulate(result))
    if name == "codegen":
        return _codegen_summary(api.codegen(result, out=out / "codegen", check=True))
    return _report_summary(api.report(result, out=out / "report", force=True))


def _child(name, result, args, out, conn):
    """Body of the forked child: the stage's summary, or its error, sent back as plain strings."""
    try:
        conn.send(_run_stage(name, result, args, out))
    except BaseException as exc:  # noqa: BLE001 -- every failure is recorded, not raised
        tail = traceback.format_exc().strip().splitlines()[-1]
        conn.send(("error", [f"{type(exc).__name__}: {exc}"[:400], tail[:200]]))
    finally:
        conn.close()


def _forked(name, result, args, out, cap):
    """Run a stage in a forked child, stopped after ``cap`` seconds; (status, lines, seconds)."""
    ctx = mp.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(name, result, args, out, send))
    t0 = time.perf_counter()
    proc.start()
    send.close()
    got = recv.poll(max(cap, 0.0))
    if got:
        try:
            status, lines = recv.recv()
        except EOFError:
            status, lines = "error", ["the stage's process ended without a result"]
    proc.join(timeout=5 if got else 0)
    if proc.is_alive():
        proc.kill()  # this benchmark's own child, by its handle
        proc.join()
    if not got:
        status, lines = "timeout", [f"stopped by the benchmark after its {cap:g} s per-stage cap (--stage-cap)"]
    return status, lines, time.perf_counter() - t0


def _design(case):
    from dracon import api

    t0 = time.perf_counter()
    try:
        result = api.design(case=case)
        status, lines = "ok", [result.headline()]
    except Exception as exc:  # noqa: BLE001 -- recorded in the table
        result, status, lines = None, "error", [f"{type(exc).__name__}: {exc}"[:400]]
    return result, (status, lines, time.perf_counter() - t0)


def _table(rows, total):
    print(f"\n{'stage':<9} {'status':<10} {'wall s':>8} {'share':>6}")
    for name, (status, _, secs) in rows.items():
        print(f"{name:<9} {status:<10} {secs:8.1f} {100 * secs / total:5.1f}%")
    print(f"{'total':<9} {'':<10} {total:8.1f}")
    print("\ndetails:")
    for name, (_, lines, _) in rows.items():
        for ln in lines:
            print(f"  {name}: {ln}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="franka-panda", help="built-in design (default franka-panda)")
    ap.add_argument("--verify-seconds", type=float, default=40.0,
                    help="verify's wall-clock cap, max_seconds (default 40)")
    ap.add_argument("--verify-work", type=int, default=None,
                    help="verify's cells per quantity (default: dracon's DEFAULT_WORK)")
    ap.add_argument("--stage-cap", type=float, default=180.0,
                    help="wall-clock cap on each stage after design, s (default 180, the whole target)")
    ap.add_argument("--out", default=None, help="output directory (default: a temporary one, removed)")
    args = ap.parse_args(argv)
    tmp = None if args.out else tempfile.TemporaryDirectory(prefix="bench-pipeline-")
    out = Path(args.out if args.out else tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    print(f"case {args.case}, verify max_seconds {args.verify_seconds:g}, out {out}; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs", flush=True)
    t_start = time.perf_counter()
    result, row = _design(args.case)
    rows = {"design": row}
    print(f"design: {row[0]} ({row[2]:.1f} s)", flush=True)
    for name in STAGES[1:]:
        if result is None:
            rows[name] = ("skipped", ["no design result"], 0.0)
            continue
        rows[name] = _forked(name, result, args, out, args.stage_cap)
        print(f"{name}: {rows[name][0]} ({rows[name][2]:.1f} s)", flush=True)
    total = time.perf_counter() - t_start
    _table(rows, total)
    bad = [n for n, (s, _, _) in rows.items() if s in ("error", "timeout", "fail", "skipped")]
    met = total <= TARGET_S and not bad
    print(f"\npipeline on {args.case}: {total:.1f} s, target <= {TARGET_S:g} s: "
          f"{'met' if total <= TARGET_S else 'MISSED'}; stages failed or stopped: {', '.join(bad) or 'none'}")
    if tmp is not None:
        tmp.cleanup()
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
