"""Benchmark of ``dracon verify``: certified workspace sups.

Targets (issue "verify/"):

- the paper's arm (``yuan-book-1988``): every sup certified to a relative gap
  of at most 1 % within 5 s, all checks together;
- a 3-joint planar chain (``planar-3-link``): at most 5 % within 60 s.

Printed beside them, measured in the same run on the paper's arm:

- a dense regular grid of about 10^6 points per quantity (over the variables
  it depends on): what it finds and what it costs (a value that is reached,
  no certificate);
- plain interval boxes (the natural interval extension, no centred form) given
  the same time per quantity as the centred branch and bound took: the gap
  they reach.

Certification runs with the default work (a count of cells per quantity, no
clock cap); the table prints the cells each quantity used beside its time.

Run: ``python bench/bench_verify.py`` (about 1.5 minutes). Exit status 1 if a
target is missed.
"""

from __future__ import annotations

import sys
import time

import casadi as ca
import numpy as np

from dracon import api
from dracon.verify.certify import float_engine
from dracon.verify.checks import restrict, verify
from dracon.verify.operating import operating_set, quantities
from dracon.verify.rho import pointwise_lhs


def _worst_gap(v):
    """Largest gap among the sups; the compact_vs_derived_* rows are widening
    terms (certified sups of |compact - derived|, whose attained side is 0 by
    construction), printed but not bracketed against the target."""
    return max(b.gap for name, b in v.bounds.items() if not name.startswith("compact_vs_derived"))


def run_case(case, gap):
    result = api.design(case=case)
    t0 = time.perf_counter()
    v = verify(result, gap=gap)  # the default work, no clock cap
    return result, v, time.perf_counter() - t0


def table(v):
    rows = [f"  {'quantity':<28} {'lower':>14} {'upper':>14} {'gap':>8} {'cells':>7} {'s':>6}"]
    for b in v.bounds.values():
        rows.append(f"  {b.name:<28} {b.lower:>14.7g} {b.upper:>14.7g} {b.gap:>8.2%} {b.work:>7d}"
                    f" {b.seconds:>6.2f}")
    return "\n".join(rows)


def paper_expressions(result):
    """The paper case's quantities as (name, expr, absolute) over X."""
    Q = quantities(result)
    n = result.design.n
    out = []
    for i in range(n):
        for j in range(n):
            out.append((f"Ebar[{i},{j}]", Q.E[i, j], True))
    for i in range(n):
        out.append((f"d[{i}]", Q.D[i], True))
    rows = ca.vertcat(*[sum(ca.fabs(Q.E[i, j]) for j in range(n)) for i in range(n)])
    out.append(("norm_inf_E", rows, False))
    rho = np.array([j.rho for j in result.design.joints])
    out.append(("pointwise_ratio", pointwise_lhs(Q, rho), False))
    return Q, out


def dense_and_plain(result, v, n_points=1_000_000):
    op = operating_set(result.design)
    Q, exprs = paper_expressions(result)
    lines = [f"  {'quantity':<20} {'grid 1e6 max':>14} {'s':>6} {'<= upper?':>9}"
             f" {'plain-box upper':>16} {'plain gap':>10} {'centred gap':>12}"]
    for name, expr, absolute in exprs:
        e = ca.fabs(expr) if absolute else expr
        if e.numel() > 1:
            m = e[0]
            for k in range(1, e.numel()):
                m = ca.fmax(m, e[k])
            e = m
        b = v.bounds[name]
        Xr, sub, idx, _ = restrict(ca.SX(expr), Q.X, op.lo, op.hi)
        # A regular grid of about 10^6 points over the variables it depends on.
        k = max(2, int(round(n_points ** (1.0 / idx.size))))
        axes = [np.linspace(op.lo[i], op.hi[i], k) for i in idx]
        pts = np.tile(0.5 * (op.lo + op.hi), (k ** idx.size, 1))
        pts[:, idx] = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, idx.size)
        f = ca.Function("f", [Q.X], [e]).map(pts.shape[0], "serial")
        t0 = time.perf_counter()
        vals = np.array(f(pts.T)).ravel()
        t_dense = time.perf_counter() - t0
        F = float_engine.FloatFunction.from_expr(sub, Xr)
        out = list(range(sub.numel())) if sub.numel() > 1 else None
        res = float_engine.certified_max(F, op.lo[idx], op.hi[idx], output=out, absolute=absolute, gap=0.0,
                                 work=10**9, max_seconds=max(b.seconds, 0.05), method="natural")
        plain_gap = (res.upper - b.lower) / abs(b.lower)
        lines.append(f"  {name:<20} {vals.max():>14.7g} {t_dense:>6.2f} {str(vals.max() <= b.upper):>9}"
                     f" {res.upper:>16.7g} {plain_gap:>10.2%} {b.gap:>12.2%}")
    return "\n".join(lines)


def main():
    ok = True
    print(f"casadi {ca.__version__}, numpy {np.__version__}")
    print("\n== yuan-book-1988 (2 joints): target every gap <= 1 % within 5 s ==")
    result, v, secs = run_case("yuan-book-1988", 0.01)
    print(table(v))
    worst = _worst_gap(v)
    hit = worst <= 0.01 and secs <= 5.0
    ok &= hit
    cells = sum(b.work for b in v.bounds.values())
    print(f"  total {secs:.2f} s, {cells} cells, worst gap {worst:.2%}: {'PASS' if hit else 'FAIL'}")
    print("\n  baselines in the same run (same quantities, paper's arm):")
    print(dense_and_plain(result, v))

    print("\n== planar-3-link (3 joints): target every gap <= 5 % within 60 s ==")
    _, v3, secs3 = run_case("planar-3-link", 0.05)
    print(table(v3))
    worst3 = _worst_gap(v3)
    hit3 = worst3 <= 0.05 and secs3 <= 60.0
    ok &= hit3
    cells3 = sum(b.work for b in v3.bounds.values())
    print(f"  total {secs3:.2f} s, {cells3} cells, worst gap {worst3:.2%}: {'PASS' if hit3 else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
