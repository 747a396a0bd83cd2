"""Benchmark: `dracon report` on the paper's case, wall time including start-up.

Target: <= 20 s wall for the whole command (a fresh Python process: imports,
design, verify, closure, simulate, codegen with its compile-and-compare
check, figures, HTML/Markdown/JSON), measured as the user sees it. Beside it,
the time of each stage from the command's own progress lines and the load
average, since on a shared machine the wall time follows the load. Not a
test: it prints what it measures and exits 1 when the median misses the
target.

    python bench/bench_report.py [--repeat N]
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

TARGET_S = 20.0


def _once(root, k):
    out = os.path.join(root, f"r{k}")
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "dracon", "report", "--out", out], capture_output=True, text=True,
                       check=False)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"dracon report failed (exit {p.returncode}): {p.stderr[-800:]}")
    stages = {m.group(1): float(m.group(2)) for m in re.finditer(r"dracon report: (\w+) done \(([\d.]+) s\)", p.stderr)}
    return wall, stages


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    walls, per_stage = [], {}
    with tempfile.TemporaryDirectory(prefix="bench-report-") as root:
        for k in range(args.repeat):
            load = os.getloadavg()[0]
            wall, stages = _once(root, k)
            walls.append(wall)
            for s, t in stages.items():
                per_stage.setdefault(s, []).append(t)
            print(f"run {k + 1}: {wall:6.2f} s wall (load average {load:.1f} on {os.cpu_count()} CPUs)")
    print(f"{'stage':<10} {'median s':>9}")
    for s, ts in per_stage.items():
        print(f"{s:<10} {statistics.median(ts):9.2f}")
    stages_sum = sum(statistics.median(ts) for ts in per_stage.values())
    med = statistics.median(walls)
    print(f"{'start-up':<10} {med - stages_sum:9.2f}  (imports and process start, by difference)")
    print(f"dracon report, paper's case: median {med:.2f} s, min {min(walls):.2f} s; target <= {TARGET_S:g} s: "
          f"{'met' if med <= TARGET_S else 'MISSED'}")
    return 0 if med <= TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())
