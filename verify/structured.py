"""Certified E and d quantities from 3 joints on, each set in one shared search.

For n >= 3 (float arithmetic, derived graph) :func:`dracon.verify.checks.verify`
bounds the entries and norms of E = beta^-1 M^-1 - I on the structured
inverse (:mod:`dracon.verify.certify.inverse`) and every d[i] on the
structured load (:mod:`dracon.verify.certify.loads`), each in one
:func:`dracon.verify.certify.shared.shared_max` search, instead of one
branch and bound per quantity. ``run`` is the verify run of
:mod:`dracon.verify.checks` (its box ``lo``/``hi``, quantities ``Q``, limits,
progress and reporting).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import casadi as ca
import numpy as np

from dracon.errors import DraconError

from .certify import diagnose, inverse, loads, shared, trigpoly
from .local_search import smooth_abs, sup_local
from .operating import restrict
from .rho import pointwise_lhs
from .verdicts import Bound
from .widening import widen

__all__ = ["independent_fixer", "load_problem", "load_problem_on", "inverse_problem", "pointwise_at",
           "pointwise_problem", "structured_E", "structured_d", "structured_ratio",
           "structured_decision"]


def load_problem(run):
    """(LoadProblem, idx, Xr) of D = -beta^-1 M^-1 (c + g + f) on the derived graph, or None where it does not apply.

    It applies in the float arithmetic on the derived graph from 3 joints on
    (on 2 the per-quantity quadratic path already converges in a few hundred
    cells, and keeps the numbers the docs cite) when the load is a
    polynomial in dq (no Coulomb friction).
    """
    if run.arithmetic != "float" or run.Q.compact is not None or run.result.design.n < 3:
        return None
    return load_problem_on(run.result, run.Q, run.lo, run.hi)


def load_problem_on(result, Q, lo, hi):
    """(LoadProblem, idx, Xr) of a design's D on the box [lo, hi] of X = [q, dq, r] (derived graph ``Q``),
    or None when the load is not a polynomial in dq (e.g. Coulomb friction).

    idx: the components of X the problem's variables Xr stand for. The
    Coriolis term is taken as the Christoffel form of M, which is how
    ``derive`` builds it, else the load as given.
    """
    dyn, n = result.dynamics, result.design.n
    q, dq = Q.X[:n], Q.X[n:2 * n]
    rest = dyn.g(q) + (dyn.friction(dq) if dyn.has_friction else 0)
    load = dyn.c(q, dq) + rest
    Xr, _, idx, _ = restrict(ca.vertcat(ca.vec(Q.M), load, Q.D), Q.X, lo, hi)
    sb = lambda e: ca.substitute(e, Q.X[idx.tolist()], Xr)  # noqa: E731 - local one-liner
    vidx = [k for k, i in enumerate(idx) if n <= i < 2 * n]
    where = {int(i): k for k, i in enumerate(idx)}
    args = (sb(Q.M), Xr, vidx, np.asarray(result.beta, float), sb(ca.fabs(Q.D)))
    try:  # c as the Christoffel form of M
        P = loads.LoadProblem(args[0], sb(rest), *args[1:], coriolis_of=[where.get(int(idx[k]) - n, -1) for k in vidx])
    except ValueError:  # a velocity fixed by the box, say: the load as given
        try:
            P = loads.LoadProblem(args[0], sb(load), *args[1:])
        except ValueError:  # e.g. Coulomb friction: the generic path
            return None
    return P, idx, Xr


def inverse_problem(run, rho_d):
    """(InverseProblem, idx, Xr) of every E quantity on the derived graph, or None where it does not apply.

    It applies where :func:`load_problem` does (float arithmetic, derived
    graph, from 3 joints on). Rows: the n^2 entries |E_ij| (row-major), the n
    row sums (``norm_inf_E`` is their max), the n rho-weighted row sums
    ``sum_j |E_ij| rho_j / rho_i`` (``norm_inf_E_weighted``) and ``||E||_F``
    (``norm_F_E``), the quantities and names of the generic path (``checks._model_specs``).
    """
    if run.arithmetic != "float" or run.Q.compact is not None or run.result.design.n < 3:
        return None
    Q, n = run.Q, run.result.design.n
    fix = independent_fixer(Q.M, Q.X, run.lo, run.hi, n)
    Xr, _, idx, _ = restrict(fix(Q.M), Q.X, run.lo, run.hi)
    sb = lambda e: ca.substitute(fix(e), Q.X[idx.tolist()], Xr)  # noqa: E731 - local one-liner
    W, objs = [], []
    for i in range(n):
        for j in range(n):
            w = np.zeros((n, n))
            w[i, j] = 1.0
            W.append(w)
            objs.append(ca.fabs(Q.E[i, j]))
    for scale in (np.ones(n), np.asarray(rho_d, float)):
        for i in range(n):
            w = np.zeros((n, n))
            w[i, :] = scale / scale[i]
            W.append(w)
            objs.append(sum(ca.fabs(Q.E[i, j]) * float(w[i, j]) for j in range(n)))
    objs.append(ca.sqrt(ca.sumsqr(Q.E)))
    try:
        P = inverse.InverseProblem(sb(Q.M), Xr, np.asarray(run.result.beta, float), sb(ca.vertcat(*objs)),
                                   weights=np.array(W), frobenius=True)
    except ValueError:  # M with jumps: the generic path
        return None
    return P, idx, Xr


def independent_fixer(M, X, lo, hi, n):
    """A map of SX expressions: the joint positions ``X[:n]`` that M does not depend on in truth (its
    exact reduced trigonometric forms, :func:`dracon.verify.certify.trigpoly.independent_positions`)
    replaced by the box's midpoint. The real function of M (and of E, built from M alone) is unchanged,
    and :func:`dracon.verify.operating.restrict` then leaves those positions out of the box (puma560: q6,
    its link 6 symmetric about the axis)."""
    cand = [i for i in range(n) if hi[i] > lo[i] and ca.depends_on(M, X[i])]
    drop = trigpoly.independent_positions(M, X, cand)
    if not drop:
        return lambda e: e
    mid = ca.DM(0.5 * (np.asarray(lo, float)[drop] + np.asarray(hi, float)[drop]))
    return lambda e: ca.substitute(ca.SX(e), X[drop], mid)


def structured_E(run, built):
    """Ebar[i,j], norm_inf_E, norm_inf_E_weighted and norm_F_E in one shared search on the structured inverse.

    ``built``: what :func:`inverse_problem` returned (not None). The search
    (:func:`dracon.verify.certify.shared.shared_max`) gets n times the
    per-quantity work. A norm that is a max over rows takes the largest
    attained and the largest certified value of its rows. Independent
    re-check: the derived graph's float values at 256 seeded points of the
    box must not exceed any certified bound.
    """
    P, idx, Xr = built
    t0, n = time.perf_counter(), run.result.design.n
    run.say("certifying Ebar and the norms of E (one shared search, structured inverse) ...")
    lo, hi = run.lo[idx], run.hi[idx]
    work = n * run.limits.work
    res = shared.shared_max(P, lo, hi, gap=run.gap, work=work, max_seconds=run.limits.seconds_left(),
                            progress=run.ticker("E", work), evaluator=run.evaluator)
    S = lo + (hi - lo) * np.random.default_rng(0).random((256, lo.size))
    seen = np.max([P.eval_float(x) for x in S], axis=0)
    ups = np.array([r.upper for r in res])
    if np.any(seen > ups + 1e-12 * np.abs(ups)):  # 1e-12: the float samples' own rounding
        k = int(np.argmax(seen - ups))
        raise DraconError(f"E row {k}: sampled value {seen[k]!r} exceeds the certified upper bound {ups[k]!r}: "
                          "inconsistent certificate, please report")
    names = [f"Ebar[{i},{j}]" for i in range(n) for j in range(n)]
    groups = [(nm, [k]) for k, nm in enumerate(names)]
    m = n * n
    groups += [("norm_inf_E", list(range(m, m + n))), ("norm_inf_E_weighted", list(range(m + n, m + 2 * n))),
               ("norm_F_E", [m + 2 * n])]
    for name, rows in groups:
        lows = [res[k].lower if res[k].witness is not None else -math.inf for k in rows]
        k_lo, k_up = rows[int(np.argmax(lows))], rows[int(np.argmax([res[k].upper for k in rows]))]
        r = res[k_lo]
        w = 0.5 * (run.lo + run.hi)
        if r.witness is not None:
            w[idx] = r.witness
        b = Bound(name, float(r.lower), float(res[k_up].upper), w, run.limits.status(res[k_up]),
                  time.perf_counter() - t0, int(r.work), "float", "")
        why = run.why(name, b.lower, res[k_up], P.Menc.fun, Xr, idx,
                      diag=lambda: diagnose.diagnose_inverse(P, lo, hi), work=work)
        run.bounds[name] = replace(b, why=why)
        run.report(run.bounds[name])
    return True


def structured_d(run, built):
    """d[i] = sup |D_i| for every i in one shared search on the structured load (:mod:`.certify.loads`).

    ``built``: what :func:`load_problem` returned (not None). Attained
    values: the search's and a local optimizer's per row (which must lie
    below the certified bound: an independent re-check). The search gets n
    times the per-quantity work.
    """
    P, idx, Xr = built
    t0, n, Q = time.perf_counter(), run.result.design.n, run.Q
    run.say("certifying d[0..] (one shared search, structured load) ...")
    lo, hi = run.lo[idx], run.hi[idx]
    locs = []
    for i in range(n):
        Xi, sub, ii, _ = restrict(Q.D[i], Q.X, run.lo, run.hi)
        loc = sup_local(Xi, ca.fabs(sub), run.lo[ii], run.hi[ii], smooth=smooth_abs(sub, 1e-9), n_samples=512,
                        n_starts=6)
        full = 0.5 * (run.lo + run.hi)
        full[ii] = loc.witness
        locs.append((loc.value, full))
    hints = np.array([w[idx] for _, w in locs])
    work = n * run.limits.work
    res = shared.shared_max(P, lo, hi, gap=run.gap, work=work, max_seconds=run.limits.seconds_left(),
                            lower_hint=hints, progress=run.ticker("d[0..]", work), evaluator=run.evaluator)
    for i, r in enumerate(res):
        val, wloc = locs[i]
        if val > r.upper:
            raise DraconError(f"d[{i}]: attained value {val!r} exceeds the certified upper bound {r.upper!r}: "
                              "inconsistent certificate, please report")
        better = r.witness is not None and r.lower >= val
        w = 0.5 * (run.lo + run.hi)
        if better:
            w[idx] = r.witness
        lower = float(r.lower) if better else float(val)
        b = Bound(f"d[{i}]", lower, float(r.upper), w if better else wloc, run.limits.status(r), time.perf_counter() - t0,
                  int(r.work), "float", "")
        why = run.why(b.name, lower, r, P.ingredients, Xr, idx, diag=lambda: diagnose.diagnose_inverse(P, lo, hi),
                      work=work)
        run.bounds[b.name] = replace(b, why=why)
        run.report(run.bounds[b.name])
    return True


def pointwise_problem(run, rho_d):
    """(PointwiseProblem, idx, Xr) of the pointwise ratios at ``rho_d`` on the derived graph, or None
    where it does not apply: from 4 joints on, where :func:`load_problem` applies. On 3 joints the
    generic search on the derived graph (the symbolic 3 x 3 inverse) converges faster: on
    planar-3-link this one's sums of sups were still at [1.49, 2.69] after 30000 cells (5.6 s),
    while the generic one closes to 5 % within verify's 10 s; on puma560 this one closes to 4.3 %
    in 421 cells, where the generic one was at 8.4 % after 33388 cells (689 s)."""
    if run.arithmetic != "float" or run.Q.compact is not None or run.result.design.n < 4:
        return None
    return pointwise_problem_on(run.result, run.Q, run.lo, run.hi, rho_d)


def pointwise_problem_on(result, Q, lo, hi, rho_d):
    """:func:`pointwise_problem` of a design on the box [lo, hi] of X = [q, dq, r] (derived graph ``Q``)."""
    dyn, n = result.dynamics, result.design.n
    q, dq = Q.X[:n], Q.X[n:2 * n]
    rest = dyn.g(q) + (dyn.friction(dq) if dyn.has_friction else 0)
    lhs = pointwise_lhs(Q, rho_d)
    Xr, _, idx, _ = restrict(ca.vertcat(lhs, ca.vec(Q.M), rest), Q.X, lo, hi)
    sb = lambda e: ca.substitute(e, Q.X[idx.tolist()], Xr)  # noqa: E731 - local one-liner
    vidx = [k for k, i in enumerate(idx) if n <= i < 2 * n]
    where = {int(i): k for k, i in enumerate(idx)}
    kcoef = [[g.K_x[0], g.K_x[1], g.K_b] for g in result.joints]
    kvars = [[where.get(j, -1), where.get(n + j, -1), where.get(2 * n + j, -1)] for j in range(n)]
    try:
        load = loads.LoadProblem(sb(Q.M), sb(rest), Xr, vidx, np.asarray(result.beta, float), sb(ca.fabs(Q.D)),
                                 coriolis_of=[where.get(int(idx[k]) - n, -1) for k in vidx])
        P = loads.PointwiseProblem(load, kcoef, kvars, rho_d, sb(lhs))
    except ValueError:  # Coulomb friction, a velocity fixed by the box: the generic path
        return None
    return P, idx, Xr


def pointwise_at(run, built, rho):
    """:func:`pointwise_problem`'s result for another rho (the same structured load, not rebuilt)."""
    P, idx, Xr = built
    obj = ca.substitute(pointwise_lhs(run.Q, rho), run.Q.X[idx.tolist()], Xr)
    return loads.PointwiseProblem(P.load, P.kcoef, P.kvars, rho, obj), idx, Xr


def _sample_check(P, lo, hi, res, name):
    """The row of the largest certified bound, after checking it against 256 seeded float samples."""
    S = lo + (hi - lo) * np.random.default_rng(0).random((256, lo.size))
    seen = float(np.max([P.eval_float(x) for x in S]))
    k_up = int(np.argmax([r.upper for r in res]))
    if seen > res[k_up].upper * (1 + 1e-12):  # 1e-12: the float samples' own rounding
        raise DraconError(f"{name}: sampled value {seen!r} exceeds the certified upper bound "
                          f"{res[k_up].upper!r}: inconsistent certificate, please report")
    return k_up


def structured_decision(run, built, threshold, work, name, hints=None):
    """Is max_i sup ratio_i <= ``threshold``? :func:`structured_ratio`'s search in decision mode.

    ``built``: :func:`pointwise_at`'s result; ``work``: most cells;
    ``hints``: (k, len(idx)) points seeding the attained values. The search
    (:func:`~.certify.shared.shared_max` with ``threshold``) stops at a point
    certainly above it, drops the cells at most it, else ends at the gap or
    the budget; its bounds are re-checked against seeded float samples as in
    :func:`structured_ratio`.

    Returns
    -------
    tuple of MaxResult
        One per row ratio_i.
    """
    P, idx, _ = built
    lo, hi = run.lo[idx], run.hi[idx]
    res = shared.shared_max(P, lo, hi, gap=run.gap, work=work, max_seconds=run.limits.seconds_left(),
                            lower_hint=hints, progress=run.ticker(name, work), evaluator=run.evaluator,
                            threshold=threshold)
    _sample_check(P, lo, hi, res, name)
    return res


def structured_ratio(run, built, slack, name="pointwise_ratio"):
    """pointwise_ratio = max_i sup ratio_i in one shared search on :class:`~.certify.loads.PointwiseProblem`.

    ``built``: what :func:`pointwise_problem` returned (not None); ``slack``
    as in ``run.bracket``. The largest attained and the largest certified
    value over the rows; the search gets n times the per-quantity work.
    Independent re-check: the derived graph's float values at 256 seeded
    points must not exceed the certified bound.
    """
    P, idx, Xr = built
    t0, n = time.perf_counter(), run.result.design.n
    run.say(f"certifying {name} (one shared search, structured load and inverse) ...")
    lo, hi = run.lo[idx], run.hi[idx]
    work = n * run.limits.work
    res = shared.shared_max(P, lo, hi, gap=run.gap, work=work, max_seconds=run.limits.seconds_left(),
                            progress=run.ticker(name, work), evaluator=run.evaluator)
    k_up = _sample_check(P, lo, hi, res, name)
    lows = [r.lower if r.witness is not None else -math.inf for r in res]
    r = res[int(np.argmax(lows))]
    w = 0.5 * (run.lo + run.hi)
    if r.witness is not None:
        w[idx] = r.witness
    low, upper = float(r.lower), float(res[k_up].upper)
    done = r.witness is not None and upper - low <= run.gap * abs(low)
    b = Bound(name, low, upper, w, "converged" if done else run.limits.status(res[k_up]),
              time.perf_counter() - t0, int(r.work), "float", "")
    why = run.why(b.name, b.lower, res[k_up], P.load.ingredients, Xr, idx,
                  diag=lambda: diagnose.diagnose_inverse(P.load, lo, hi), work=work)
    if why:  # which row holds the upper end, and why a small rho_i makes it hard
        why += (f"; the upper end is row ratio[{k_up}] = (|D_{k_up}| + sum_j |E_{k_up}j| (|k_j| + rho_j)) / "
                f"rho_{k_up} with rho_{k_up} = {P.rho[k_up]:.4g} (the smallest rho is {float(np.min(P.rho)):.4g}): "
                f"its gap needs |D_{k_up}| and every |E_{k_up}j| (|k_j| + rho_j) to a fraction of rho_{k_up}, "
                "so more cells in the positions (where [M^-1] spreads) would help")
    b = widen(replace(b, why=why), slack)
    run.bounds[b.name] = b
    run.report(b)
    return b
