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
best-first branch and bound to the same 1 % gap, beside dracon's search as
``dracon verify`` runs it: the issue's anchor (codac 2.1: 3.1 s for sup
|(M^-1 c)_1| / beta_1, 0.05 s when q_1 is not split; dracon's d[0]: 0.17 s),
target "dracon at least as fast on every row" (part of the exit status).
Per row: both brackets, gaps and cells, the wall and CPU seconds of the
search alone (min over alternating repeats, the first run of each a warm-up
where there are repeats; the function, tapes and Jacobian built before the
clock, their build times printed), the load average at the start and the
end. The
same expression (restricted to the variables it depends on), the same box,
the same gap, the same kind of certificate on both sides. Without codac the
section prints one line saying it was skipped; ``--codac`` runs it alone.

Run: ``python bench/bench_verify.py`` (about 1.5 minutes). Exit status 1 if a
target is missed.
"""

from __future__ import annotations

import os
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
    """Best-first branch and bound with codac's interval evaluation: (lower, upper, cells, seconds).

    The lower bound is the lower end of codac's enclosure at box midpoints (a
    value attained there), the upper one the largest enclosure over the open
    boxes: the same certificate as dracon's, in IBEX's outward-rounded
    intervals (natural and centred forms, ``AnalyticFunction.eval``)."""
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


class _DraconAlone:
    """dracon's certified max of one quantity as ``dracon verify`` runs it: the
    quadratic path for d[i] (quadratic in q'), the float engine otherwise.
    Built (function, tapes, Jacobian) in ``__init__``: ``build_s`` is that cost;
    ``run()`` is the search alone (seed points, rounds, the witness re-check)."""

    def __init__(self, expr, absolute, Q, op):
        t0 = time.perf_counter()
        Xr, sub, idx, _ = restrict(ca.SX(expr), Q.X, op.lo, op.hi)
        self.lo, self.hi, self.absolute, self.Xr = op.lo[idx], op.hi[idx], absolute, Xr
        self.quad = quadratic.quadratic_variables(sub, Xr) if sub.numel() == 1 else []
        if self.quad and len(self.quad) < Xr.numel():
            self.P = quadratic.QuadraticProblem(sub, Xr, self.quad)
        else:
            self.quad = []
            self.F = float_engine.FloatFunction.from_expr(sub, Xr)
            self.out = list(range(sub.numel())) if sub.numel() > 1 else None
            self.F.kernel(tuple(range(sub.numel())) if self.out else (0,))
        self.build_s = time.perf_counter() - t0

    def run(self):
        if self.quad:
            return quadratic.certified_max_quadratic_in(self.P, self.Xr, self.quad, self.lo, self.hi,
                                                        absolute=self.absolute, gap=0.01)
        return float_engine.certified_max(self.F, self.lo, self.hi, output=self.out, absolute=self.absolute,
                                          gap=0.01)


_LIBM = None


def _round_to_nearest():
    """IBEX leaves the FPU in a directed rounding mode (already on import:
    upward): set round-to-nearest back (dracon's float arithmetic checks the
    mode and refuses to run otherwise; CasADi folds constants while building
    expressions, so they must not be built under another mode either)."""
    global _LIBM
    if _LIBM is None:
        # found once: ctypes.util.find_library runs ldconfig in a subprocess,
        # and the fork leaves this process's pages copy-on-write, which made
        # the next timed run (dracon's, right after this reset) pay a page
        # fault per page it wrote (+0.2-0.4 ms on the 2-cell rows)
        import ctypes
        import ctypes.util

        _LIBM = ctypes.CDLL(ctypes.util.find_library("m"))
    _LIBM.fesetround(0)  # FE_TONEAREST on x86-64 and aarch64


def _repeats(seconds):
    """How many timed runs a search of about ``seconds`` gets (min of them is kept)."""
    return 15 if seconds < 0.01 else 7 if seconds < 0.3 else 3 if seconds < 3.0 else 1


def _timed(fn, reset=None):
    """(result, wall s, CPU s) of one call."""
    t0, c0 = time.perf_counter(), time.process_time()
    r = fn()
    w, c = time.perf_counter() - t0, time.process_time() - c0
    if reset is not None:
        reset()
    return r, w, c


def _codac_quantity(codac, expr, absolute, Q, op):
    """codac's function of one quantity (the max over rows for a vector one) and its box."""
    e = ca.fabs(expr) if absolute else expr
    Xr, sub, idx, _ = restrict(ca.SX(e), Q.X, op.lo, op.hi)
    if sub.numel() > 1:
        m = sub[0]
        for k in range(1, sub.numel()):
            m = ca.fmax(m, sub[k])
        sub = m
    t0 = time.perf_counter()
    fun = sx_to_codac(ca.Function("f", [Xr], [sub]), codac)
    return fun, op.lo[idx], op.hi[idx], time.perf_counter() - t0


def _race(name, expr, absolute, Q, op, codac):
    """One row: both searches run alternately, min wall and min CPU of each over the repeats."""
    fun, lo, hi, c_build = _codac_quantity(codac, expr, absolute, Q, op)
    _round_to_nearest()
    d = _DraconAlone(expr, absolute, Q, op)
    (lo_c, up_c, cells_c, _), cw, cc = _timed(lambda: codac_max(fun, lo, hi, codac), _round_to_nearest)
    rd, dw, dc = _timed(d.run)
    cws, ccs, dws, dcs = [cw], [cc], [dw], [dc]
    reps = _repeats(max(cw, dw))
    if reps > 1:
        # the first run of each is a warm-up when there are repeats: what either builds
        # lazily on first use (dracon: the tapes' schedules and masks, the CasADi buffer)
        # and first-touch page faults are not the search
        cws, ccs, dws, dcs = [], [], [], []
    for _ in range(reps if reps > 1 else 0):
        _, cw, cc = _timed(lambda: codac_max(fun, lo, hi, codac), _round_to_nearest)
        rd, dw, dc = _timed(d.run)
        cws.append(cw), ccs.append(cc), dws.append(dw), dcs.append(dc)
    gap_c = (up_c - lo_c) / max(abs(lo_c), 1e-300)
    faster = min(dws) <= min(cws) and rd.rel_gap <= 0.01
    return faster, (f"  {name:<20} {lo_c:>12.7g} {up_c:>12.7g} {gap_c:>7.2%} {cells_c:>7d} {min(cws):>9.3g}"
                    f" {min(ccs):>8.3g} | {rd.lower:>12.7g} {rd.upper:>12.7g} {rd.rel_gap:>7.2%} {rd.work:>7d}"
                    f" {min(dws):>9.3g} {min(dcs):>8.3g} | {len(dws):>2d}  {'yes' if faster else 'NO'}"
                    f"   (build: codac {1e3 * c_build:.1f} ms, dracon {1e3 * d.build_s:.1f} ms)")


def codac_beside(result):
    """The paper's quantities by codac's intervals beside dracon's, measured in the same run (or a
    line saying why not); returns (text, rows where dracon is at least as fast, rows)."""
    try:
        import codac
    except ImportError:
        return "  codac: skipped (not installed; `pip install codac` or the `bench` extra: pip install -e .[bench])", 0, 0
    _round_to_nearest()  # before any expression is built (see _round_to_nearest)
    op = operating_set(result.design)
    Q, exprs = paper_expressions(result)
    dyn, n = result.dynamics, result.design.n
    # the anchor: sup |(M^-1 c)_1| / beta_1 (derived graph; no gravity)
    Minv_c = ca.solve(dyn.M(Q.X[:n]), dyn.c(Q.X[:n], Q.X[n:2 * n]))[0] / float(result.beta[0])
    load = os.getloadavg()
    rows = [f"  codac {getattr(codac, '__version__', '?')} (IBEX intervals) beside dracon, measured in this run"
            f" (load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}):",
            "  Fair by construction: the same expression (restricted to the variables it depends on), the same box,",
            "  the same target (relative gap <= 1 %), the same certificate (an attained value and an outward-rounded",
            "  upper bound over a cover of the box). Times are the search alone (codac: bisection + evaluation;",
            "  dracon: seed points, rounds, witness re-check), the function/tapes built before the clock (build times",
            "  at the end of each row; no contractor is used). Both run alternately; min over 'runs' repeats.",
            f"  {'':<20} {'codac':-^58} | {'dracon':-^58} |",
            f"  {'quantity':<20} {'lower':>12} {'upper':>12} {'gap':>7} {'cells':>7} {'wall s':>9} {'CPU s':>8} |"
            f" {'lower':>12} {'upper':>12} {'gap':>7} {'cells':>7} {'wall s':>9} {'CPU s':>8} | runs"
            f" dracon at least as fast"]
    extra = [("|(M^-1 c)_1|/beta_1", Minv_c, True)]
    wins = 0
    for name, expr, absolute in exprs + extra:
        faster, line = _race(name, expr, absolute, Q, op, codac)
        wins += faster
        rows.append(line)
    m = len(exprs) + len(extra)
    rows.append(f"  at least as fast per quantity: {wins} of {m} rows (wall time, dracon's gap <= 1 %)")
    rows.append(f"  load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return "\n".join(rows), wins, m


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    ok = True
    print(f"casadi {ca.__version__}, numpy {np.__version__}")
    if "--codac" in argv:  # the codac section alone
        text, wins, m = codac_beside(api.design(case="yuan-book-1988"))
        print(text)
        return 0 if wins == m else 1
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
    text, wins, m = codac_beside(result)
    print(text)
    if m:
        ok &= wins == m
        print(f"  target (issue 9): dracon at least as fast as codac on every row: {'PASS' if wins == m else 'FAIL'}")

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
