"""Benchmark: ``dracon tune`` on the paper's case, the issue's specification.

Target: <= 60 s wall for the whole tune (the design helper's beta search,
the computed-torque baselines, every candidate's sampled-data runs, the
point exchange for the chosen rho) at 0.01 rad, 1 kHz, payload 0..10 kg,
peak demand <= 2x the computed-torque baseline's peak on the nominal plant
(the strict reading: 3.8 kN m -> 7.6 kN m at the shoulder at every payload;
``--per-payload`` holds each payload against its own baseline instead), on
a 17-bit encoder with finite-difference velocity and one sample of delay;
verify on the chosen design is left out (its budget is its own,
``--certify`` adds it). Two tunes, each timed against the target: with the
method's w_i(0) = 0 and with ``--w0 holding`` (the integral signal started at
the nominal holding torque, a documented deviation from docs/method.md s.4);
``--w0 0`` or ``--w0 holding`` runs one. Prints wall and CPU time and the
load average: on a shared machine the wall time includes waiting for a core,
the CPU time does not.

    python bench/bench_tune.py [--certify SECONDS] [--per-payload] [--explore N] [--w0 0|holding]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from dracon import api

DRIVE = {"encoder_counts": 2**17, "velocity": "difference", "delay": 1}
TARGET_S = 60.0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--certify", type=float, default=None, help="also run verify on the chosen design")
    ap.add_argument("--per-payload", action="store_true", help="2x each payload's own baseline (the loose reading)")
    ap.add_argument("--explore", type=int, default=30, help="candidates of the explore stage (dracon tune's default)")
    ap.add_argument("--w0", choices=("0", "holding"), default=None, help="run only this w(0) (default: both)")
    args = ap.parse_args(argv)
    ok = True
    for w0 in ([args.w0] if args.w0 else ["0", "holding"]):
        ok &= _one(args, 0.0 if w0 == "0" else w0)
    return 0 if ok else 1


def _one(args, w0):
    """One timed tune; True when its wall time meets the target."""
    t0, c0 = time.perf_counter(), time.process_time()
    res = api.tune(case="yuan-book-1988", tolerance=0.01, period=1e-3, torque_ratio=2.0, payload=(0.0, 10.0),
                   torque_baseline="corner" if args.per_payload else "nominal", drive=DRIVE,
                   certify_seconds=args.certify, explore=args.explore, w0=w0)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"dracon tune yuan-book-1988 --w0 {w0:g}: " if not isinstance(w0, str) else
          f"dracon tune yuan-book-1988 --w0 {w0}: ", end="")
    print(f"{len(res.evaluations)} candidates, met = {res.met}")
    print(f"  {res.message}")
    if res.chosen is not None:
        for r in res.chosen.runs:
            print(f"  {r.payload:g} kg: max error {[round(x * 1e3, 2) for x in r.max_error]} mrad, peak demand "
                  f"{[round(x) for x in r.peak_torque]} N m, limit {[round(x) for x in r.torque_limit or ()]} N m")
    print(f"  wall {wall:.1f} s, CPU {cpu:.1f} s (load average {load:.2f} on {os.cpu_count()} cores) -> "
          f"target {TARGET_S:g} s {'met' if wall <= TARGET_S else 'MISSED'}")
    return wall <= TARGET_S


if __name__ == "__main__":
    sys.exit(main())
