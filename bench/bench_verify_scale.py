"""Benchmark of certification at 6 and 7 joints, and of its workers.

Targets (issue 9, parts 3 and 4):

- ``puma560``: every quantity within 5 % in at most 120 s on this machine;
- the 7-joint arm (``--arm7``, default the built-in ``franka-panda``; a design
  file too, e.g. ``bench/franka-task-box.toml``, the same arm on a box 0.4 rad
  wide per joint) within 10 % in at most 600 s;
- speed-up from 1 to 2 local workers of at least 1.7x (wall time; the CPU
  time of the driver is printed beside it, the machine may be shared), and
  the cost of the Dask path (a ``LocalCluster`` of 2 processes) against
  local processes.

What it runs, per arm:

1. the entries of ``E = beta^-1 M^-1 - I``, their row sums (``||E||_inf``)
   and the Frobenius norm in ONE shared search on the structured inverse
   (``dracon.verify.certify.shared.shared_max`` over
   ``dracon.verify.certify.inverse.InverseProblem``, what ``dracon verify``
   runs for n >= 3; the joint positions M does not depend on in truth, by
   its exact trigonometric forms, are fixed first: ``independent_fixer`` of
   ``dracon.verify.structured``, q6 on puma560), its attained values from its own local search
   (``--e-hints``: seeded with the sampled maximizers too), capped at the
   arm's target time (``--e-seconds``);
2. ``d[i] = |D_i|`` for every i in ONE shared search on the structured load
   (``dracon.verify.certify.loads.LoadProblem``: the Coriolis coefficients
   as the Christoffel form of ``dM/dq``, ``K = -beta^-1 M^-1 F(q)`` as a
   linear model from float solves at the cell's centre plus
   ``-beta^-1 [M^-1] R`` for the second-order residual ``R = F + M beta K~``,
   the quadratic in dq bounded at the vertices of the velocity cell, every
   ingredient rebuilt from its exact reduced trigonometric form, the
   positions it does not depend on dropped; today's
   ``dracon verify`` path for n >= 3), ``--d-work`` cells in all, seeded
   with the sampled maximizers polished by L-BFGS-B (counted);
3. the pointwise ratio ``max_i sup ratio_i`` at the design's rho (what
   ``dracon verify``'s rho check certifies) in ONE shared search on the
   structured load and inverse (``dracon.verify.certify.loads.PointwiseProblem``,
   the rows ``(|D_i| + sum_j |E_ij| (|k_j| + rho_j)) / rho_i`` from one
   ``[M^-1]`` per cell; ``--skip-ratio`` leaves it out), with the time the
   E and d searches left;
4. beside every bracket, the maximum over ``--samples`` (default 10^5)
   seeded random states of the operating set, measured in the same run
   (CasADi float evaluation of the derived graph; a value reached, no
   certificate): it must never exceed the certified upper bound;
4. where an arm's E bounds stay infinite (today the 7-joint arm), why: on
   the same seeded cells (cubes 1/16 to 1/256 of the box in every joint),
   how often the hull's Krawczyk test and the centred test
   (``dracon.verify.certify.inverse.centred_inverse``: M in the frame of
   M(c)'s Cholesky factor; first order from ``[dM/dq]`` over the cell, and
   the second-order Taylor form of ``MatrixEnclosure.taylor_centre`` that
   the searches use) prove M nonsingular, how many cells the centred
   test needs (``MatrixEnclosure.centred_estimate``) and ``dracon verify``'s
   diagnosis (timed apart, not counted in the target time).

Run: ``python bench/bench_verify_scale.py`` (long on a loaded machine; see
``--help`` for smaller settings). Exit status 1 if a target is missed or a
sampled value exceeds a certified bound.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import casadi as ca
import numpy as np

from dracon import api
from dracon.verify.certify import parallel
from dracon.verify.certify.inverse import InverseProblem
from dracon.verify.certify.shared import shared_max
from dracon.verify.checks import restrict
from dracon.verify.operating import operating_set, quantities
from dracon.verify.rho import pointwise_lhs
from dracon.verify.structured import independent_fixer, load_problem_on, pointwise_problem_on


def e_problem(result):
    """(names, InverseProblem, idx, box) of the E-quantities of a design."""
    Q = quantities(result, compact=False)
    op = operating_set(result.design)
    n = result.design.n
    fix = independent_fixer(Q.M, Q.X, op.lo, op.hi, n)  # as dracon verify: positions M does not depend on
    Xr, _, idx, _ = restrict(fix(Q.M), Q.X, op.lo, op.hi)
    sb = lambda e: ca.substitute(fix(e), Q.X[idx.tolist()], Xr)  # noqa: E731 - local one-liner
    names, W, objs = [], [], []
    for i in range(n):
        for j in range(n):
            w = np.zeros((n, n))
            w[i, j] = 1.0
            names.append(f"Ebar[{i},{j}]")
            W.append(w)
            objs.append(ca.fabs(Q.E[i, j]))
    for i in range(n):
        w = np.zeros((n, n))
        w[i, :] = 1.0
        names.append(f"row_sum_E[{i}]")
        W.append(w)
        objs.append(sum(ca.fabs(Q.E[i, j]) for j in range(n)))
    names.append("norm_F_E")
    objs.append(ca.sqrt(ca.sumsqr(Q.E)))
    P = InverseProblem(sb(Q.M), Xr, np.asarray(result.beta, float), sb(ca.vertcat(*objs)), weights=np.array(W),
                       frobenius=True)
    return names, P, idx, op, Q


def run_e(P, op, idx, gap, hints, args, target_s):
    """(results, wall s, CPU s) of the shared E search (CPU: this process and its local workers),
    capped at ``--e-seconds`` (default: the arm's target time)."""
    t0, c0 = time.perf_counter(), _cpu()
    cap = target_s if args.e_seconds is None else args.e_seconds
    with parallel.make_workers(args.workers) as ev:
        res = shared_max(P, op.lo[idx], op.hi[idx], gap=gap, work=args.e_work, lower_hint=hints,
                         max_seconds=cap, evaluator=ev)
    return res, time.perf_counter() - t0, _cpu() - c0


def _cpu():
    """CPU seconds of this process and its waited-for children (the local workers, once closed)."""
    import resource

    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def d_problem(result, Q, op):
    """(LoadProblem, idx) of the d-quantities of a design: the problem ``dracon verify`` builds for
    n >= 3 (:func:`dracon.verify.structured.load_problem_on`)."""
    built = load_problem_on(result, Q, op.lo, op.hi)
    if built is None:
        raise SystemExit(f"{result.design.name}: the load is not a polynomial in dq; no structured d search")
    return built[0], built[1]


def sampled_max(expr, X, op, n_samples, seed=0, point=False):
    """Max of a scalar expression over seeded random states (float, no certificate); with
    ``point``, also the state where it is reached."""
    rng = np.random.default_rng(seed)
    S = op.lo + (op.hi - op.lo) * rng.random((n_samples, op.lo.size))
    # half of the points with the velocities at the ends of their ranges (|D|
    # is quadratic in them and peaks there)
    n = op.n
    half = S[::2]
    half[:, n:2 * n] = np.where(rng.random((half.shape[0], n)) < 0.5, op.lo[n:2 * n], op.hi[n:2 * n])
    S[::2] = half
    f = ca.Function("f", [X], [expr]).map(n_samples)
    vals = np.asarray(f(S.T)).ravel()
    j = int(np.argmax(vals))
    return (float(vals[j]), S[j]) if point else float(vals[j])


def sampled_hints(exprs, names, X, op, n_samples, idx):
    """(k, len(idx)) the sampled maximizers of the rows ``names``: points of the box given to the
    searches as ``lower_hint`` (their values are then certified attained by the search itself)."""
    return np.array([sampled_max(exprs[nm], X, op, n_samples, point=True)[1][idx] for nm in names])


def run_arm(case, gap, target_s, args):
    """Brackets of an arm's E- and d-quantities, with sampled maxima."""
    t_design = time.perf_counter()
    result = api.design(case) if case.endswith(".toml") else api.design(case=case)
    t_design = time.perf_counter() - t_design
    names, P, idx, op, Q = e_problem(result)
    n = result.design.n
    exprs = _sample_exprs(Q, names, n)
    # with --e-hints the sampled maximizers seed the E search's attained values
    # (the sampling is timed apart: it is the baseline printed beside the brackets)
    t_s = time.perf_counter()
    e_hints = sampled_hints(exprs, names, Q.X, op, args.samples, idx) if args.e_hints else None
    t_s = time.perf_counter() - t_s
    res, e_s, e_cpu = run_e(P, op, idx, gap, e_hints, args, target_s)
    rows = [(nm, r.lower, r.upper, r.status, r.work) for nm, r in zip(names, res)]
    # the d search gets what is left of the arm's target time (or --d-seconds)
    d_cap = args.d_seconds if args.d_seconds is not None else max(target_s - e_s, 1.0)
    dres, d_s, d_cpu = d_search(result, Q, op, exprs, gap, args, d_cap)
    rows += [(f"d[{i}]", r.lower, r.upper, r.status, r.work) for i, r in enumerate(dres)]
    total, ratio_line = e_s + d_s, ""
    if not args.skip_ratio:  # the pointwise ratio at the design's rho, what dracon verify's rho check certifies
        r_cap = max(target_s - total, 1.0)
        rr, r_s, r_cpu, rexpr = ratio_search(result, Q, op, gap, args, r_cap)
        exprs["pointwise_ratio"] = rexpr
        rows.append(("pointwise_ratio", rr[0], rr[1], rr[2], rr[3]))
        total += r_s
        ratio_line = f"; pointwise_ratio {r_s:.1f} s wall / {r_cpu:.1f} s CPU, {rr[3]} cells"
    ok = True
    print(f"\n{case}: design {t_design:.1f} s; E-quantities (one shared search) {e_s:.1f} s wall / {e_cpu:.1f} s "
          f"CPU, {res[0].work} cells; d-quantities (one shared search) {d_s:.1f} s wall / {d_cpu:.1f} s CPU, "
          f"{dres[0].work} cells{ratio_line}; all {total:.1f} s (CPU of E and d {e_cpu + d_cpu:.1f} s; load average "
          f"{os.getloadavg()[0]:.1f}; the sampled maximizers seed the d search's attained values, and the E "
          f"search's with --e-hints; sampling {t_s:.1f} s not counted)")
    print(f"  {'quantity':<16} {'lower':>12} {'upper':>12} {'gap':>8} {'sampled max':>12} {'status':>9}")
    worst = 0.0
    for nm, lo_, up_, st, _ in rows:
        smax = sampled_max(exprs[nm], Q.X, op, args.samples)
        gp = (up_ - lo_) / max(abs(lo_), 1e-300)
        worst = max(worst, gp)
        bad = smax > up_ * (1 + 1e-9) + 1e-15
        ok &= not bad
        print(f"  {nm:<16} {lo_:>12.6g} {up_:>12.6g} {gp:>8.2%} {smax:>12.6g} {st:>9}" + ("  SAMPLE > UPPER" if bad else ""))
    for cls, pre in (("E", ("Ebar", "row_sum", "norm_F")), ("d", ("d[",)), ("rho", ("pointwise",))):
        gaps = [(up_ - lo_) / max(abs(lo_), 1e-300) for nm, lo_, up_, _, _ in rows if nm.startswith(pre)]
        if not gaps:
            continue
        print(f"  class {cls}: {sum(g <= gap for g in gaps)} of {len(gaps)} within {gap:.0%}, worst gap "
              f"{max(gaps):.2%}")
    hit = worst <= gap and total <= target_s
    print(f"  target: every gap <= {gap:.0%} within {target_s:.0f} s: {'met' if hit else 'NOT met'} "
          f"(worst gap {worst:.2%}, {total:.0f} s)")
    if case != "puma560" and not all(np.isfinite(r.upper) for r in res):
        inverse_probe(P, op.lo[idx], op.hi[idx], [f"q{int(i) + 1}" for i in idx])  # E depends on q only
    return ok and hit


def inverse_probe(P, lo, hi, names, k=128, seed=0):
    """Why the E bounds of an arm stay infinite: the hull's Krawczyk test against the centred test
    (:func:`dracon.verify.certify.inverse.centred_inverse`) on the same seeded cells, the cells the
    centred test needs (:meth:`MatrixEnclosure.centred_estimate`), and ``dracon verify``'s diagnosis
    (not counted in the target time)."""
    from dracon.verify.certify.diagnose import diagnose_inverse
    from dracon.verify.certify.inverse import centred_inverse, imatmul, inverse_enclosure

    t0, c0 = time.perf_counter(), time.process_time()
    rng = np.random.default_rng(seed)
    print(f"  why (the enclosure of M^-1; {k} seeded cells per size, each a cube 1/N of the box in every joint):")
    tay = P.Menc.taylor is not None
    print(f"    {'N':>5} {'hull holds':>11} {'centred holds':>14} {'Taylor holds':>13} {'hull r (median)':>16} "
          f"{'centred m (median)':>19} {'Taylor m (median)':>18}")
    for frac in (16, 32, 64, 256):
        w = (hi - lo) / frac
        L = lo + (hi - lo - w) * rng.random((k, lo.size))
        Mcell, dM, c, d = P.Menc.on_cells(L, L + w)
        _, hull = inverse_enclosure(Mcell)
        C = np.linalg.inv(0.5 * (Mcell[0] + Mcell[1]))
        clo, chi = imatmul((C, C), Mcell)
        eye = np.eye(P.p)
        r = np.max(np.sum(np.maximum(np.abs(eye - clo), np.abs(eye - chi)), axis=2), axis=1)
        _, m, _ = centred_inverse(P.Menc.at_points(c), dM, d)
        if tay:
            Mt, Jt, qt = P.Menc.taylor_centre(c, d)
            mt = centred_inverse(Mt, Jt, d, qt)[1]
        else:
            mt = np.full(k, np.nan)
        print(f"    {frac:>5} {np.mean(hull):>11.0%} {np.mean(m > 0):>14.0%} {np.mean(mt > 0):>13.0%} "
              f"{np.median(r):>16.3g} {np.median(m):>19.3g} {np.median(mt):>18.3g}")
    cells, pieces = P.Menc.centred_estimate(lo, hi)
    print("    hull r = || |I - C [M]| ||_inf (must be < 1); centred m = certified lambda_min of M(c)^-1/2 M M(c)^-1/2 "
          "on the cell (must be > 0), from [dM/dq] over the cell (first order) or, Taylor, from the exact "
          "dM/dq and d2M/dq2 at the centre and a third-order remainder (what the searches use)")
    print(f"    the centred test needs about {cells:.2g} cells from M's first-order variation alone (pieces per "
          "joint: " + ", ".join(f"{nm} {v:.3g}" for nm, v in zip(names, pieces)) + "); its remainder needs more")
    if P.Menc.taylor is not None and all(np.isfinite(pieces)):
        for mode in ("first-order", "Taylor", "exact"):
            sc, need = cells_needed(P.Menc, lo, hi, np.asarray(pieces), mode)
            label = ("the Taylor test if its third-order remainder were exact (left out: an estimate, not a "
                     "certificate)" if mode == "exact" else f"the {mode} centred test")
            print(f"    {label} holds on cells of that shape scaled by {np.median(sc):.3g} (median of 48 seeded "
                  f"centres; least {np.min(sc):.3g}): about {np.mean(need):.2g} cells (median {np.median(need):.2g})")
    dg = diagnose_inverse(P, lo, hi)
    print(f"    dracon verify's diagnosis: {dg.text()}")
    print(f"    (probe {time.perf_counter() - t0:.1f} s wall / {time.process_time() - c0:.1f} s CPU, not counted)")


def cells_needed(Me, lo, hi, pieces, mode, k=48, seed=7, steps=12):
    """Per seeded centre, the largest scale ``s`` (bisection in log s on [1e-3, 1]) at which the centred
    test holds on the cell of widths ``s (hi - lo) / pieces`` around it, and the cells of that size the
    box would take: ((k,), (k,)). ``mode``: "first-order" (``[dM/dq]`` over the cell), "Taylor"
    (``MatrixEnclosure.taylor_centre``, what the searches use) or "exact" (the same without its
    third-order remainder and rounding: what a perfect remainder would reach; not sound)."""
    from dracon.verify.certify.inverse import centred_inverse

    W = hi - lo
    P = lo + W * np.random.default_rng(seed).random((k, lo.size))
    a, b = np.full(k, 1e-3), np.ones(k)
    for _ in range(steps):
        m = np.sqrt(a * b)
        w = W / pieces * m[:, None]
        _, dM, c, d = Me.on_cells(P - w / 2, P + w / 2)
        if mode != "first-order":
            Mt, Jt, qt = Me.taylor_centre(c, d)
            if mode == "exact":
                mid = 0.5 * (Mt[0] + Mt[1])
                Mt = (mid, mid)
            ok = centred_inverse(Mt, Jt, d, qt)[1] > 0
        else:
            ok = centred_inverse(Me.at_points(c), dM, d)[1] > 0
        a, b = np.where(ok, m, a), np.where(ok, b, m)
    return a, np.prod(pieces) / a ** lo.size


def d_search(result, Q, op, exprs, gap, args, cap):
    """The shared d search (problem build and local searches counted, the sampled hints not):
    (results, wall s, CPU s)."""
    n = result.design.n
    d_t, d_c = time.perf_counter(), _cpu()
    P, didx = d_problem(result, Q, op)  # building the structured problem counts
    h_t, h_c = time.perf_counter(), _cpu()
    d_hints = sampled_hints(exprs, [f"d[{i}]" for i in range(n)], Q.X, op, args.samples, didx)
    # the hints' sampling does not count (it is the baseline printed beside the brackets)
    d_t, d_c = d_t + time.perf_counter() - h_t, d_c + _cpu() - h_c
    d_hints = np.vstack([d_hints, local_maxima(P, op.lo[didx], op.hi[didx], d_hints)])
    with parallel.make_workers(args.workers) as ev:
        dres = shared_max(P, op.lo[didx], op.hi[didx], gap=gap, work=args.d_work, max_seconds=cap,
                          lower_hint=d_hints, evaluator=ev)
    return dres, time.perf_counter() - d_t, _cpu() - d_c


def ratio_search(result, Q, op, gap, args, cap):
    """pointwise_ratio at the design's rho in one shared search on the structured load and inverse
    (``dracon.verify.structured.pointwise_problem_on``, what dracon verify runs from 4 joints on):
    ((lower, upper, status, cells), wall s, CPU s, the ratio's derived expression max_i ratio_i)."""
    t0, c0 = time.perf_counter(), _cpu()
    rho = np.array([j.rho for j in result.design.joints])
    P, idx, Xr = pointwise_problem_on(result, Q, op.lo, op.hi, rho)
    with parallel.make_workers(args.workers) as ev:
        res = shared_max(P, op.lo[idx], op.hi[idx], gap=gap, work=args.d_work, max_seconds=cap, evaluator=ev)
    low, up_ = max(r.lower for r in res), max(r.upper for r in res)
    status = "converged" if up_ - low <= gap * abs(low) else res[0].status
    expr = ca.mmax(pointwise_lhs(Q, rho))  # the derived graph's ratios, for the sampled maximum
    return (low, up_, status, res[0].work), time.perf_counter() - t0, _cpu() - c0, expr


def local_maxima(P, lo, hi, starts):
    """(k, n) local maximizers of each row ``|D_i|`` of ``P`` from ``starts`` (row i from start i; SciPy's
    L-BFGS-B on CasADi floats, finite-difference gradients): points of the box, certified by the search."""
    from scipy.optimize import minimize

    out = []
    for i, x0 in enumerate(starts):
        r = minimize(lambda x, i=i: -P.eval_float(x)[i], x0, method="L-BFGS-B", bounds=list(zip(lo, hi)),
                     options=dict(maxiter=60))
        out.append(np.clip(r.x, lo, hi))
    return np.array(out)


def _sample_exprs(Q, names, n):
    out = {}
    for i in range(n):
        for j in range(n):
            out[f"Ebar[{i},{j}]"] = ca.fabs(Q.E[i, j])
        out[f"row_sum_E[{i}]"] = sum(ca.fabs(Q.E[i, j]) for j in range(n))
        out[f"d[{i}]"] = ca.fabs(Q.D[i])
    out["norm_F_E"] = ca.sqrt(ca.sumsqr(Q.E))
    return out


def workers_speedup(case, work):
    """Wall and CPU time of one fixed E search on 1 and 2 local workers and on Dask."""
    from distributed import LocalCluster

    result = api.design(case=case)
    names, P, idx, op, _ = e_problem(result)
    out = {}
    for label, make in (("1 worker", lambda: parallel.Serial()), ("2 workers", lambda: parallel.LocalWorkers(2))):
        t0, c0 = time.perf_counter(), time.process_time()
        with make() as ev:
            r = shared_max(P, op.lo[idx], op.hi[idx], gap=1e-9, work=work, evaluator=ev)
        out[label] = (time.perf_counter() - t0, time.process_time() - c0, [x.upper for x in r])
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        t0, c0 = time.perf_counter(), time.process_time()
        with parallel.DaskWorkers(cl.scheduler_address) as ev:
            r = shared_max(P, op.lo[idx], op.hi[idx], gap=1e-9, work=work, evaluator=ev)
        out["Dask (LocalCluster, 2)"] = (time.perf_counter() - t0, time.process_time() - c0, [x.upper for x in r])
    same = all(v[2] == out["1 worker"][2] for v in out.values())
    print(f"\nworkers, {case}, the E search with {work} cells (gap 0: the budget ends it):")
    for k, (w, c, _) in out.items():
        print(f"  {k:<24} wall {w:7.1f} s   driver CPU {c:7.1f} s")
    sp = out["1 worker"][0] / out["2 workers"][0]
    print(f"  speed-up 1 -> 2 workers: {sp:.2f}x (target 1.7x); Dask / local: "
          f"{out['Dask (LocalCluster, 2)'][0] / out['2 workers'][0]:.2f}x; identical bounds: {same}")
    return same and sp >= 1.7


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arm7", default="franka-panda",
                    help="the 7-joint arm: a built-in case or a design file (bench/franka-task-box.toml: the same arm "
                         "on a box 0.4 rad wide per joint)")
    ap.add_argument("--skip-arm7", action="store_true")
    ap.add_argument("--workers", type=int, default=None, help="local workers (default: the cores)")
    ap.add_argument("--e-work", type=int, default=2_000_000, help="cells of the shared E search")
    ap.add_argument("--e-seconds", type=float, default=None,
                    help="clock cap of the E search (default: the arm's target, 120 or 600 s)")
    ap.add_argument("--e-hints", action="store_true",
                    help="seed the E search with the sampled maximizers (default: its own local search)")
    ap.add_argument("--d-work", type=int, default=600_000, help="cells of the shared d search")
    ap.add_argument("--d-seconds", type=float, default=None, help="clock cap of the d search (default: what the E search left of the arm's target time)")
    ap.add_argument("--skip-ratio", action="store_true", help="no pointwise_ratio search")
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--speedup-work", type=int, default=40_000)
    ap.add_argument("--skip-speedup", action="store_true")
    args = ap.parse_args(argv)
    ok = run_arm("puma560", 0.05, 120.0, args)
    if not args.skip_arm7:
        ok &= run_arm(args.arm7, 0.10, 600.0, args)
    if not args.skip_speedup:
        ok &= workers_speedup("puma560", args.speedup_work)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
