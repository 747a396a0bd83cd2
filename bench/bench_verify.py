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

And, when ``codac`` (2.x, IBEX intervals; the ``bench`` extra) is installed,
the same quantities on the paper's arm certified by codac's interval
evaluation (``AnalyticFunction.eval``, natural and centred forms) in a plain
best-first branch and bound to the same 1 % gap, with per-quantity times
beside dracon's: the issue's anchor (codac 2.1: 3.1 s for sup |(M^-1 c)_1| /
beta_1, 0.05 s when q_1 is not split; dracon's d[0]: 0.17 s). Without codac
the section prints one line saying it was skipped.

Run: ``python bench/bench_verify.py`` (about 1.5 minutes). Exit status 1 if a
target is missed.
"""

from __future__ import annotations

import sys
import time

import casadi as ca
import numpy as np

from dracon import api
from dracon.verify.certify import float_engine, quadratic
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
        rows.append(f"  {b.name:<28} {b.lower:>14.7g} {b.upper:>14.7g} {b.gap_text():>8} {b.work:>7d}"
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


def sx_to_codac(f, codac):
    """A codac AnalyticFunction computing the scalar SX function ``f`` (one dense input)."""
    x = codac.VectorVar(f.size1_in(0))
    w = {}
    unary = {ca.OP_NEG: lambda a: -a, ca.OP_SQ: codac.sqr, ca.OP_SQRT: codac.sqrt, ca.OP_SIN: codac.sin,
             ca.OP_COS: codac.cos, ca.OP_FABS: codac.abs, ca.OP_TWICE: lambda a: 2.0 * a,
             ca.OP_INV: lambda a: 1.0 / a, ca.OP_EXP: codac.exp, ca.OP_LOG: codac.log, ca.OP_ATAN: codac.atan,
             ca.OP_TANH: codac.tanh, ca.OP_ASSIGN: lambda a: a}
    binary = {ca.OP_ADD: lambda a, b: a + b, ca.OP_SUB: lambda a, b: a - b, ca.OP_MUL: lambda a, b: a * b,
              ca.OP_DIV: lambda a, b: a / b, ca.OP_FMAX: codac.max,
              ca.OP_POW: lambda a, b: codac.sqr(a) if b == 2 else codac.pow(a, b),
              ca.OP_CONSTPOW: lambda a, b: codac.sqr(a) if b == 2 else codac.pow(a, b)}
    out = None
    for k in range(f.n_instructions()):
        op, ins, o = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            w[o[0]] = x[ins[1]]
        elif op == ca.OP_CONST:
            w[o[0]] = float(f.instruction_constant(k))
        elif op == ca.OP_OUTPUT:
            out = w[ins[0]]
        elif op in unary:
            w[o[0]] = unary[op](w[ins[0]])
        else:
            w[o[0]] = binary[op](w[ins[0]], w[ins[1]])
    return codac.AnalyticFunction([x], out)


def codac_max(fun, lo, hi, codac, gap=0.01, max_cells=200_000, max_seconds=30.0):
    """Best-first branch and bound with codac's interval evaluation: (lower, upper, cells, seconds)."""
    import heapq

    t0 = time.perf_counter()
    box = codac.IntervalVector([[float(a), float(b)] for a, b in zip(lo, hi)])
    best = fun.eval(codac.IntervalVector(box.mid())).lb()
    heap, cells, seq = [(-fun.eval(box).ub(), 0, box)], 1, 1
    while heap:
        ub = -heap[0][0]
        if ub - best <= gap * abs(best) or cells >= max_cells or time.perf_counter() - t0 > max_seconds:
            break
        _, _, b = heapq.heappop(heap)
        for child in b.bisect(b.max_diam_index(), 0.5):
            cells += 1
            best = max(best, fun.eval(codac.IntervalVector(child.mid())).lb())
            u = fun.eval(child).ub()
            if u > best:
                heapq.heappush(heap, (-u, seq, child))
                seq += 1
    upper = max(-heap[0][0], best) if heap else best
    return best, upper, cells, time.perf_counter() - t0


def _dracon_alone(name, expr, absolute, Q, op):
    """(gap, seconds) of dracon's certified max of one quantity as ``dracon verify`` runs it
    (the quadratic path for d[i], the float engine otherwise), compiled before the clock starts."""
    Xr, sub, idx, _ = restrict(ca.SX(expr), Q.X, op.lo, op.hi)
    lo, hi = op.lo[idx], op.hi[idx]
    quad = quadratic.quadratic_variables(sub, Xr) if sub.numel() == 1 else []
    if quad and len(quad) < Xr.numel():
        P = quadratic.QuadraticProblem(sub, Xr, quad)
        t0 = time.perf_counter()
        r = quadratic.certified_max_quadratic_in(P, Xr, quad, lo, hi, absolute=absolute, gap=0.01)
    else:
        F = float_engine.FloatFunction.from_expr(sub, Xr)
        out = list(range(sub.numel())) if sub.numel() > 1 else None
        F.kernel(tuple(range(sub.numel())) if out else (0,))
        t0 = time.perf_counter()
        r = float_engine.certified_max(F, lo, hi, output=out, absolute=absolute, gap=0.01)
    return r.rel_gap, time.perf_counter() - t0


def _round_to_nearest():
    """IBEX leaves the FPU in a directed rounding mode: set round-to-nearest back
    (dracon's float arithmetic checks the mode and refuses to run otherwise)."""
    import ctypes
    import ctypes.util

    ctypes.CDLL(ctypes.util.find_library("m")).fesetround(0)  # FE_TONEAREST on x86-64 and aarch64


def codac_beside(result, v):
    """The paper's quantities by codac's intervals, beside dracon's times (or a line saying why not)."""
    try:
        import codac
    except ImportError:
        return "  codac: skipped (not installed; `pip install codac` or the `bench` extra: pip install -e .[bench])"
    op = operating_set(result.design)
    Q, exprs = paper_expressions(result)
    dyn, n = result.dynamics, result.design.n
    # the anchor: sup |(M^-1 c)_1| / beta_1 (derived graph; no gravity)
    Minv_c = ca.solve(dyn.M(Q.X[:n]), dyn.c(Q.X[:n], Q.X[n:2 * n]))[0] / float(result.beta[0])
    rows = [f"  codac {getattr(codac, '__version__', '?')} (IBEX intervals), best-first branch and bound to 1 %:",
            f"  {'quantity':<20} {'codac upper':>14} {'gap':>8} {'cells':>8} {'s':>7} {'dracon s':>9} "
            f"{'dracon gap':>10}  dracon at least as fast",
            "  (both: the branch and bound alone on the same expression, compiled before the clock starts; "
            "dracon as verify calls it, without its local search)"]
    extra = [("|(M^-1 c)_1|/beta_1", Minv_c, True)]
    for name, expr, absolute in exprs + extra:
        e = ca.fabs(expr) if absolute else expr
        Xr, sub, idx, _ = restrict(ca.SX(e), Q.X, op.lo, op.hi)
        if sub.numel() > 1:
            m = sub[0]
            for k in range(1, sub.numel()):
                m = ca.fmax(m, sub[k])
            sub = m
        f = ca.Function("f", [Xr], [sub])
        lo_c, up_c, cells, secs = codac_max(sx_to_codac(f, codac), op.lo[idx], op.hi[idx], codac)
        _round_to_nearest()
        d_gap, d_s = _dracon_alone(name, expr, absolute, Q, op)
        gap_c = (up_c - lo_c) / max(abs(lo_c), 1e-300)
        rows.append(f"  {name:<20} {up_c:>14.7g} {gap_c:>8.2%} {cells:>8d} {secs:>7.2f} {d_s:>9.2f} {d_gap:>10.2%}"
                    f"  {'yes' if d_s <= secs and d_gap <= max(gap_c, 0.01) else 'NO'}")
    return "\n".join(rows)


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
    print(codac_beside(result, v))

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
