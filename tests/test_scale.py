"""Certification at 6 joints (the structured inverse, soundness) and on workers.

References are independent of the code under test: numpy's inverse of
CasADi's float M, CasADi's float evaluation of the derived graph, the arb
arithmetic, and the serial evaluation for the parallel paths.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from dracon import api
from dracon.errors import DesignError
from dracon.verify.certify import arb_engine, float_engine, parallel
from dracon.verify.certify.inverse import InverseProblem
from dracon.verify.certify.shared import shared_max
from dracon.verify.checks import restrict
from dracon.verify.operating import operating_set, quantities
from dracon.verify.rho import pointwise_lhs


@pytest.fixture(scope="module")
def puma(puma_design):
    # api.design(case="puma560"), computed once for this group (tests/conftest.py).
    result = puma_design
    Q = quantities(result)
    op = operating_set(result.design)
    Xr, _, idx, _ = restrict(Q.M, Q.X, op.lo, op.hi)
    return result, Q, op, Xr, idx


def _small_box(op, idx, frac, seed):
    """A box of ``frac`` of each side of the q-part, at a seeded place."""
    rng = np.random.default_rng(seed)
    lo0, hi0 = op.lo[idx], op.hi[idx]
    w = frac * (hi0 - lo0)
    a = lo0 + (hi0 - lo0 - w) * rng.random(lo0.size)
    return a, a + w


def _entry_problem(puma, i, j):
    result, Q, op, Xr, idx = puma
    n = result.design.n
    sb = lambda e: ca.substitute(e, Q.X[idx.tolist()], Xr)  # noqa: E731
    W = np.zeros((1, n, n))
    W[0, i, j] = 1.0
    return InverseProblem(sb(Q.M), Xr, np.asarray(result.beta, float), sb(ca.fabs(Q.E[i, j])), weights=W)


def test_inverse_encloses_numpy_inverse(puma):
    # Every sampled E(x) (numpy inverse of CasADi's float M, beta^-1 M^-1 - I)
    # lies in the cell enclosure, up to 1e-12 for the float reference's own rounding.
    result, Q, op, Xr, idx = puma
    n = result.design.n
    beta = np.asarray(result.beta, float)
    P = _entry_problem(puma, 0, 0)
    Mf = ca.Function("M", [Xr], [ca.substitute(Q.M, Q.X[idx.tolist()], Xr)])
    lo, hi = _small_box(op, idx, 0.1, 1)
    (Elo, Ehi), _, _, _ = P.enclose_E(lo[None], hi[None])
    rng = np.random.default_rng(2)
    for x in lo + (hi - lo) * rng.random((200, lo.size)):
        E = np.diag(1 / beta) @ np.linalg.inv(np.asarray(Mf(x))) - np.eye(n)
        assert np.all(Elo[0] - 1e-12 <= E) and np.all(E <= Ehi[0] + 1e-12)
    # the enclosure shrinks at least linearly with the cell: half the cell,
    # at most 0.6 of the width (1/2 for a first-order form, plus 0.1 slack)
    c, w = 0.5 * (lo + hi), 0.25 * (hi - lo)
    (Hlo, Hhi), _, _, _ = P.enclose_E((c - w)[None], (c + w)[None])
    assert np.max(Hhi - Hlo) <= 0.6 * np.max(Ehi - Elo)


def test_inverse_agrees_with_generic_and_arb(puma):
    # Ebar[0,2] on a small box by three routes: structured inverse (float),
    # the derived graph (float engine) and the derived graph in arb. The
    # brackets must overlap (each upper >= each lower), and each reaches the
    # 1 % gap asked (a bracket of width <= 1 % of its lower end).
    result, Q, op, Xr, idx = puma
    lo, hi = _small_box(op, idx, 0.05, 3)
    P = _entry_problem(puma, 0, 2)
    r1 = float_engine.certified_max(P, lo, hi, output=[0], gap=0.01, work=20000)
    sub = ca.substitute(Q.E[0, 2], Q.X[idx.tolist()], Xr)
    r2 = float_engine.certified_max(float_engine.FloatFunction.from_expr(sub, Xr), lo, hi, absolute=True,
                                    gap=0.01, work=20000)
    r3 = arb_engine.certified_max(arb_engine.ArbFunction.from_expr(sub, Xr), lo, hi, absolute=True, gap=0.01,
                                  work=3000)
    brackets = [(r.lower, r.upper) for r in (r1, r2, r3)]
    assert max(b[0] for b in brackets) <= min(b[1] for b in brackets)
    for r in (r1, r2):
        assert r.status == "converged" and r.upper - r.lower <= 0.01 * r.lower


def test_shared_search_matches_single(puma):
    # One shared search for two rows gives brackets that overlap those of
    # two separate searches (same quantity, different cell sequences).
    result, Q, op, Xr, idx = puma
    n = result.design.n
    sb = lambda e: ca.substitute(e, Q.X[idx.tolist()], Xr)  # noqa: E731
    W = np.zeros((2, n, n))
    W[0, 1, 1] = 1.0
    W[1, 0, :] = 1.0
    objs = ca.vertcat(ca.fabs(Q.E[1, 1]), sum(ca.fabs(Q.E[0, j]) for j in range(n)))
    P = InverseProblem(sb(Q.M), Xr, np.asarray(result.beta, float), sb(objs), weights=W)
    lo, hi = _small_box(op, idx, 0.1, 4)
    shared = shared_max(P, lo, hi, gap=0.01, work=30000)
    for r, res in enumerate(shared):
        single = float_engine.certified_max(P, lo, hi, output=[r], gap=0.01, work=30000)
        assert max(res.lower, single.lower) <= min(res.upper, single.upper)
        assert res.status == "converged"


def test_planted_matching_violation_fails_with_witness(puma):
    # beta at 40 % of the design's: E_ii = M^-1_ii / beta_i - 1 grows, and
    # ||E||_inf <= 1 must fail with a witness in the set whose float value is > 1.
    result, Q, op, Xr, idx = puma
    n = result.design.n
    beta = 0.4 * np.asarray(result.beta, float)
    E = result.dynamics.E(Q.X[:n], ca.DM(beta))  # the derived graph at the planted beta
    rows = ca.vertcat(*[sum(ca.fabs(E[i, j]) for j in range(n)) for i in range(n)])
    Xr, rows, idx, _ = restrict(rows, Q.X, op.lo, op.hi)
    f = float_engine.FloatFunction.from_expr(rows, Xr)
    res = float_engine.certify_le(f, op.lo[idx], op.hi[idx], 1.0, output=list(range(n)), work=20000)
    assert res.verdict == "fail"
    w = np.asarray(res.witness)
    assert np.all(op.lo[idx] <= w) and np.all(w <= op.hi[idx])
    assert float(np.max(np.asarray(ca.Function("r", [Xr], [rows])(w)))) > 1.0


def test_planted_rho_violation_fails_with_witness(puma):
    # rho = 0.98 of what the worst of 4000 seeded states needs (a uniform
    # scale of the design's rho): the pointwise ratio <= 1 must fail, with a
    # witness in the set whose float ratio is > 1 (float values at a point: no tolerance).
    result, Q, op, _, _ = puma
    rho_d = np.array([j.rho for j in result.design.joints])
    rng = np.random.default_rng(5)
    S = op.lo + (op.hi - op.lo) * rng.random((4000, op.lo.size))
    # ratio_i(s rho) = a_i / s + b_i with a_i = (|D_i| + sum |E_ij| |k_j|) / rho_i, b_i = sum |E_ij| rho_j / rho_i
    n = rho_d.size
    a_e = ca.vertcat(*[(ca.fabs(Q.D[i]) + sum(ca.fabs(Q.E[i, j]) * ca.fabs(Q.k[j]) for j in range(n))) / rho_d[i]
                       for i in range(n)])
    b_e = ca.vertcat(*[sum(ca.fabs(Q.E[i, j]) * rho_d[j] / rho_d[i] for j in range(n)) for i in range(n)])
    F = ca.Function("ab", [Q.X], [a_e, b_e]).map(S.shape[0])
    A, B = (np.asarray(v) for v in F(S.T))
    assert np.all(B < 1)  # the scalar needed is finite
    need = np.max(A / (1 - B), axis=0)  # s needed at each state
    k = int(np.argmax(need))
    rho = 0.98 * need[k] * rho_d
    # The joint whose ratio sets need[k]: its output alone must fail (so must the max over the
    # six). One output compiles in a sixth of the time of six; the pool of several outputs that
    # fail is test_planted_matching_violation_fails_with_witness's.
    i = int(np.argmax(A[:, k] / (1 - B[:, k])))
    lhs = pointwise_lhs(Q, rho)[i]
    Xr, sub, idx, _ = restrict(lhs, Q.X, op.lo, op.hi)
    f = float_engine.FloatFunction.from_expr(sub, Xr)
    res = float_engine.certify_le(f, op.lo[idx], op.hi[idx], 1.0, work=5000, lower_hint=S[k][idx])
    assert res.verdict == "fail"
    w = np.asarray(res.witness)
    assert np.all(op.lo[idx] <= w) and np.all(w <= op.hi[idx])
    assert float(np.max(np.asarray(ca.Function("l", [Xr], [sub])(w)))) > 1.0


def _farmed_problem():
    # many near-equal maxima: the pool grows and some rounds exceed one piece (CHUNK cells)
    x = ca.SX.sym("x", 4)
    y = ca.cos(3 * x[0]) * ca.cos(3 * x[1]) * ca.cos(3 * x[2]) * ca.cos(3 * x[3]) + 0.1 * ca.sin(x[0] + x[1])
    return float_engine.FloatFunction.from_expr(y, x), -2.0 * np.ones(4), 2.0 * np.ones(4)


def _run(f, lo, hi, evaluator=None):
    # a gap that cannot be reached: the work budget ends it, rounds are full (split among workers)
    return float_engine.certified_max(f, lo, hi, gap=1e-12, work=30000, evaluator=evaluator)


@pytest.fixture(scope="module")
def farmed():
    """(f, lo, hi, the serial run of _run): one serial reference for the pool tests."""
    f, lo, hi = _farmed_problem()
    return f, lo, hi, _run(f, lo, hi)


def _same(a, b):
    return (a.lower, a.upper, a.work, a.status, tuple(a.witness)) == (b.lower, b.upper, b.work, b.status,
                                                                        tuple(b.witness))


def test_local_workers_same_numbers(farmed):
    # 2 local processes give bit-identical results to the serial evaluation
    f, lo, hi, ref = farmed
    with parallel.LocalWorkers(2) as pool:
        got = _run(f, lo, hi, pool)
        st = pool.stats()
    assert st.split > 0 and st.cells_away > 0  # batches were split: the worker bounded some cells
    assert _same(ref, got)


def test_dask_cluster_same_numbers(farmed):
    # a LocalCluster of 2 worker processes: bit-identical to the serial evaluation
    distributed = pytest.importorskip("distributed")
    f, lo, hi, ref = farmed
    # worker threads (cheaper to start than processes): the parts still travel as pickled bytes
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        with parallel.DaskWorkers(cluster.scheduler_address) as dask:
            got = _run(f, lo, hi, dask)
            assert dask.stats().cells_away > 0
    assert _same(ref, got)


# The paper's verify on 1 and 2 workers: tests/test_verify.py::test_verify_workers_same_verdict
# (in the paper's group, where the one-process run is already computed).


def _square_or_fail(i):
    if i == 1:
        raise ValueError("task 1 fails")
    return i * i


def test_forked_tasks_give_each_outcome_and_raise_where_asked():
    # outcomes by index whatever worker ran them; a task's exception is raised by get(i)
    with parallel.ForkedTasks(_square_or_fail, 5, 2) as tasks:
        assert [tasks.get(i) for i in (4, 0, 3)] == [16, 0, 9]
        with pytest.raises(ValueError, match="task 1 fails"):
            tasks.get(1)
        assert tasks.get(2) == 4


def test_scheduler_that_does_not_answer():
    # nothing listens on port 9 of this host: a DesignError naming the parameter
    with pytest.raises(DesignError, match="scheduler"):
        api.verify(case="yuan-book-1988", scheduler="tcp://127.0.0.1:9")


def test_bad_workers_value():
    with pytest.raises(DesignError, match="workers"):
        api.verify(case="yuan-book-1988", workers=0)


def test_time_cap_stops_a_search_with_a_valid_bracket():
    # a cap far below what the budget needs: the search stops early ("budget" with most of
    # the work unused) and its bracket still holds: the max of 20000 seeded samples is
    # <= the certified upper end (no tolerance: certified bound vs float values at points
    # of the box, whose rounding the enclosure covers) and the lower end is attained
    f, lo, hi = _farmed_problem()
    res = float_engine.certified_max(f, lo, hi, gap=1e-12, work=10**8, max_seconds=0.05)
    assert res.status == "budget" and res.work < 10**8
    S = lo + (hi - lo) * np.random.default_rng(3).random((20000, lo.size))
    vals = f.eval_float_many(S)[:, 0]
    assert np.max(vals) <= res.upper and res.lower <= res.upper


def test_verify_time_cap_through_the_cli(capsys):
    # a cap shorter than verify's set-up: every certified quantity is marked "time cap" with a
    # bracket that still holds (inf where nothing was bounded), the run says it was capped, no
    # check passes on a capped quantity, and --progress prints progress beside the JSON
    import json

    from dracon.cli import main

    code = main(["verify", "--case", "yuan-book-1988", "--json", "--progress", "--max-seconds", "0.01",
                 "--workers", "1"])
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert code == 1 and out["time_capped"] is True
    assert any("time cap" in n for n in out["notes"])
    capped = [q for q in out["quantities"] if q["status"] == "time cap"]
    assert capped and all(q["upper"] == "inf" or float(q["lower"]) <= float(q["upper"]) for q in capped)
    assert {c["name"]: c["verdict"] for c in out["checks"]}["matching"] != "pass"
    assert "certifying" in cap.err
