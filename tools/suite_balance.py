"""How evenly the xdist groups of tests/conftest.py share the suite's workers.

Reads the per-test durations of a run (``python -m pytest -n 2 --dist loadgroup
--durations=0 ... > run.txt``; the lines ``1.23s call tests/test_x.py::name``;
on a loaded machine rather the CPU seconds tools/suite_cpu.py writes in that format),
adds them up by xdist group (``GROUPS`` of tests/conftest.py: a file not named
there is its own group), and replays pytest-xdist's loadgroup hand-out on
``--workers`` workers: groups in the order conftest gives them (``FIRST``,
from ``COST``, then collection order), each to the worker that runs dry first.
It prints each group's measured seconds beside its ``COST`` estimate, each
worker's finishing time under conftest's order and under the order of the
measured costs, and a ``COST`` table of the measured figures to paste into
conftest when the estimates are off.

The replay counts test time only (not collection, a few seconds per worker),
and assumes what xdist does: a worker takes its next group when its current
one is about to end.

Usage::

    python tools/suite_balance.py run.txt [--workers 2]
"""

from __future__ import annotations

import argparse
import heapq
import importlib.util
import re
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINE = re.compile(r"^\s*([0-9.]+)s\s+(setup|call|teardown)\s+(tests/[^:\s]+)(::\S*)?")


def load_conftest():
    """tests/conftest.py as a module (GROUPS, COST, FIRST)."""
    spec = importlib.util.spec_from_file_location("suite_conftest", ROOT / "tests" / "conftest.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def group_seconds(lines, groups):
    """{group: seconds} from --durations lines; files map to groups by ``groups``."""
    group_of = {f: g for g, files in groups.items() for f in files}
    out = defaultdict(float)
    for line in lines:
        m = LINE.match(line)
        if m:
            name = Path(m.group(3)).name
            out[group_of.get(name, name)] += float(m.group(1))
    return dict(out)


def replay(order, seconds, workers):
    """Finishing time of each worker when ``order``'s groups go to the first worker free."""
    free = [(0.0, w) for w in range(workers)]
    heapq.heapify(free)
    for g in order:
        t, w = heapq.heappop(free)
        heapq.heappush(free, (t + seconds.get(g, 0.0), w))
    return sorted(t for t, _ in free)


def conftest_order(conf, seconds):
    """The groups in the order conftest hands them out: FIRST, then the rest (collection order:
    by file name, which is how pytest collects tests/)."""
    first = list(conf.FIRST)
    rest = sorted(g for g in seconds if g not in first)
    return first + rest


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("durations", type=Path, help="output of pytest --durations=0")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    conf = load_conftest()
    seconds = group_seconds(args.durations.read_text().splitlines(), conf.GROUPS)
    if not seconds:
        print(f"{args.durations}: no duration lines (run pytest with --durations=0)", file=sys.stderr)
        return 2
    files = {p.name for p in (ROOT / "tests").glob("test_*.py")}
    stale = [g for g in conf.COST if g not in conf.GROUPS and g not in files]
    stale += [f for fs in conf.GROUPS.values() for f in fs if f not in files]
    if stale:
        print(f"names in tests/conftest.py's COST or GROUPS with no test file: {', '.join(stale)}")
    total = sum(seconds.values())
    print(f"{'group':28s} {'measured s':>10s} {'COST':>6s}")
    for g in sorted(seconds, key=seconds.get, reverse=True):
        est = conf.COST.get(g)
        print(f"{g:28s} {seconds[g]:10.1f} {'' if est is None else f'{est:6.1f}'}")
    print(f"{'all':28s} {total:10.1f}   (ideal per worker {total / args.workers:.1f})")
    for label, order in (("conftest's order", conftest_order(conf, seconds)),
                         ("measured order", sorted(seconds, key=seconds.get, reverse=True))):
        ends = replay(order, seconds, args.workers)
        print(f"{label}: workers end at {', '.join(f'{t:.1f}' for t in ends)} s "
              f"(spread {ends[-1] - ends[0]:.1f} s, {100 * (ends[-1] - ends[0]) / max(ends[-1], 1e-9):.0f} %)")
    # The groups of at least 1/40 of a worker's share: the rest go in collection order.
    big = {g: round(s) for g, s in sorted(seconds.items(), key=lambda kv: -kv[1]) if s >= total / args.workers / 40}
    print("COST = {" + ", ".join(f"{g!r}: {s}" for g, s in big.items()) + "}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
