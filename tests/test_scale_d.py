"""Issue 9.3 at scale: saying why a bound is not certified, and the structured d bounds.

Independent references: planted blow-ups whose place is known by
construction (a pole at a known coordinate, a matrix singular at a known
point), dense sampling (a certified bound is never below a sampled value),
and the arb arithmetic against the float one on a small box.
"""


import casadi as ca
import numpy as np
import pytest

from dracon.verify.certify import diagnose
from dracon.verify.certify.float_engine import FloatFunction, certified_max
from dracon.verify.certify.inverse import InverseProblem


@pytest.fixture(scope="module")
def paper(paper_design):
    return paper_design  # api.design(case="yuan-book-1988"), once per process (tests/conftest.py)


def test_diagnosis_names_a_planted_division_by_zero():
    # y = sin(a) + 1 / (b - 0.3) on [0, 1]^2: every cell touching b = 0.3 has
    # no finite enclosure, so the certified max stays inf; the diagnosis must
    # name the division and its denominator (which contains 0 there).
    x = ca.SX.sym("x", 2)
    fun = FloatFunction.from_expr(ca.sin(x[0]) + 1 / (x[1] - 0.3), x)
    lo, hi = np.zeros(2), np.ones(2)
    res = certified_max(fun, lo, hi, work=200)
    assert res.upper == np.inf
    d = diagnose.diagnose_function(fun, lo, hi, names=["a", "b"])
    assert "division by an interval containing 0" in d.cause
    assert "b" in d.operand and "x_1" not in d.operand
    lo_, hi_ = d.operand_range
    assert lo_ < 0 < hi_
    # 1024 test cells, 32 pieces of b: the cells touching b = 0.3 are 1/32 or 2/32 of them
    assert 1 / 32 <= d.infinite <= 2 / 32 + 1e-12
    why = diagnose.explain("y", res.lower, res.upper, 0.01, res.work, "the work budget", d, "a, b")
    assert f"no finite upper bound after {res.work} cells" in why and "division" in why and "more --work" in why


def test_diagnosis_of_the_inverse_names_small_eigenvalues():
    # M(x) = [[1, x], [x, 1]] has eigenvalues 1 -+ x: singular at x = 1 in the
    # box [0, 1.5]. The Krawczyk test must fail on the test cells next to it,
    # and the diagnosis must report lambda_min near 0 there.
    x = ca.SX.sym("x", 1)
    M = ca.vertcat(ca.horzcat(1, x[0]), ca.horzcat(x[0], 1))
    P = InverseProblem(M, x, [1.0, 1.0], ca.fabs(M[0, 0]), weights=np.array([[[1.0, 0], [0, 0]]]))
    d = diagnose.diagnose_inverse(P, np.array([0.0]), np.array([1.5]), cells=64)
    assert 0 < d.infinite < 1 and "Krawczyk" in d.cause
    # test cells of width 1.5/64: their centres are within 0.75/64 + ... of x = 1 -> lambda_min ~ 0.
    lam_bad = float(d.detail.split("is ")[1].split(" to ")[0])
    assert abs(lam_bad) < 0.1


# Why a bound stopped by the work is wider than the gap (text and JSON):
# tests/test_verify.py::test_work_cap_is_counted (the same 50-cell run of the paper's case).


# ---------------------------------------------------------------------------
# The structured d bounds (verify/certify/loads.py)


@pytest.fixture(scope="module")
def paper_load(paper):
    """The paper's arm on its derived graph: LoadProblem, box, derived |D|."""
    from dracon.verify.certify.loads import LoadProblem
    from dracon.verify.checks import restrict
    from dracon.verify.operating import operating_set, quantities

    Q, op, n, dyn = quantities(paper, compact=False), operating_set(paper.design), 2, paper.dynamics
    q, dq = Q.X[:n], Q.X[n:2 * n]
    load = dyn.c(q, dq) + dyn.g(q)
    Xr, _, idx, _ = restrict(ca.vertcat(ca.vec(Q.M), load, Q.D), Q.X, op.lo, op.hi)
    sb = lambda e: ca.substitute(e, Q.X[idx.tolist()], Xr)  # noqa: E731
    vidx = [k for k, i in enumerate(idx) if n <= i < 2 * n]
    D = sb(ca.fabs(Q.D))
    P = LoadProblem(sb(Q.M), sb(load), Xr, vidx, np.asarray(paper.beta, float), D)
    return P, op.lo[idx], op.hi[idx], Xr, D, vidx


def _samples(Xr, D, lo, hi, vidx, k, seed):
    # uniform in the box, half of them with the velocities at their ends
    # (where |D|, quadratic in them, tends to peak)
    rng = np.random.default_rng(seed)
    S = lo + (hi - lo) * rng.random((k, lo.size))
    S[::2][:, vidx] = np.where(rng.random((S[::2].shape[0], len(vidx))) < 0.5, lo[vidx], hi[vidx])
    return np.max(np.asarray(ca.Function("f", [Xr], [D]).map(k)(S.T)), axis=1)


def test_structured_d_is_never_below_dense_sampling(paper_load):
    # Certified means: no sampled value above the upper bound (10^4 samples,
    # tolerance 1e-12 relative for the float evaluation), and the bracket
    # closes to the 1 % asked for.
    from dracon.verify.certify.shared import shared_max

    P, lo, hi, Xr, D, vidx = paper_load
    res = shared_max(P, lo, hi, gap=0.01, work=20_000)
    smax = _samples(Xr, D, lo, hi, vidx, 10_000, 0)
    for r, s in zip(res, smax):
        assert s <= r.upper * (1 + 1e-12)
        assert r.status == "converged" and r.rel_gap <= 0.01
        assert r.lower <= r.upper


def test_structured_d_agrees_with_arb_on_a_small_box(paper_load):
    # The arb engine on the derived graph (independent arithmetic, no
    # structure) and the structured float bound on a box of 2 % of the set:
    # each one's attained value lies below the other's certified bound
    # (relative tolerance 1e-9), and both gaps close to 1 %.
    from dracon.verify.certify import arb_engine
    from dracon.verify.certify.shared import shared_max

    P, lo, hi, Xr, D, vidx = paper_load
    c = lo + 0.37 * (hi - lo)
    slo, shi = c - 0.01 * (hi - lo), c + 0.01 * (hi - lo)
    res = shared_max(P, slo, shi, gap=0.01, work=2000)
    for i, r in enumerate(res):
        a = arb_engine.certified_max(arb_engine.ArbFunction.from_expr(D[i], Xr), slo, shi, gap=0.01, work=2000)
        assert r.lower <= a.upper * (1 + 1e-9) and a.lower <= r.upper * (1 + 1e-9)
        assert r.rel_gap <= 0.01 and a.rel_gap <= 0.01


def test_structured_load_rejects_coulomb_friction():
    # sign(dq) is not a polynomial in dq: the structure check must refuse it.
    from dracon.verify.certify.loads import load_coefficients

    x = ca.SX.sym("x", 2)
    with pytest.raises(ValueError, match="Coulomb"):
        load_coefficients(ca.vertcat(ca.sin(x[0]) * x[1] ** 2 + 0.1 * ca.sign(x[1]), x[1]), x, [1])


# ---------------------------------------------------------------------------
# The residual form with the Christoffel coefficients, at 3 and 6 joints


def _chain_load(chain, qr, vr, ldl=False):
    """LoadProblem with coriolis_of for a chain on the box q in [-qr, qr], dq in [-vr, vr] (q_1 dropped
    where M does not depend on it); beta = the diagonal of M(0) (any positive beta will do here)."""
    from dracon.design.dynamics import derive
    from dracon.verify.certify.loads import LoadProblem
    from dracon.verify.checks import restrict

    dyn = derive(chain)
    n = chain.n
    q, dq = dyn.q, dyn.dq
    beta = np.diag(np.asarray(dyn.M(np.zeros(n)), float)).copy()
    D = dyn.D(q, dq, ca.DM(beta))
    rest, load = dyn.g(q), dyn.c(q, dq) + dyn.g(q)
    X = ca.vertcat(q, dq)
    lo, hi = np.r_[-qr * np.ones(n), -vr * np.ones(n)], np.r_[qr * np.ones(n), vr * np.ones(n)]
    Xr, _, idx, _ = restrict(ca.vertcat(ca.vec(dyn.M(q)), load, D), X, lo, hi)
    sb = lambda e: ca.substitute(e, X[idx.tolist()], Xr)  # noqa: E731
    vidx = [k for k, i in enumerate(idx) if n <= i < 2 * n]
    where = {int(i): k for k, i in enumerate(idx)}
    P = LoadProblem(sb(dyn.M(q)), sb(rest), Xr, vidx, beta, sb(ca.fabs(D)),
                    coriolis_of=[where.get(int(idx[k]) - n, -1) for k in vidx], ldl=ldl)
    return P, Xr, sb(load), sb(ca.fabs(D)), vidx, lo[idx], hi[idx]


@pytest.fixture(scope="module", params=["3-link", "puma560"])
def chain_load(request):
    from dracon.design.models import planar_n_link, puma560

    chain = planar_n_link(3) if request.param == "3-link" else puma560()
    return _chain_load(chain, 0.5, 1.0)


def test_christoffel_coefficients_are_the_derived_loads(chain_load):
    # The coefficients built from dM/du (Christoffel) against those of the
    # derived graph of c + g (load_coefficients, CasADi floats) at 20 seeded
    # points: each float value lies in the enclosure, widened by 1e-9 of the
    # largest coefficient (the two graphs round differently).
    from dracon.verify.certify.loads import load_coefficients

    P, Xr, load, _, vidx, lo, hi = chain_load
    F, _ = load_coefficients(load, Xr, vidx)
    f = ca.Function("F", [Xr], [F])
    X = lo + (hi - lo) * np.random.default_rng(5).random((20, lo.size))
    flo, fhi = P.coefficients(X)
    for k, x in enumerate(X):
        ref = np.asarray(f(x), float)
        tol = 1e-9 * np.max(np.abs(ref))
        assert np.all(flo[k] - tol <= ref) and np.all(ref <= fhi[k] + tol)


def test_residual_form_contains_dense_samples(chain_load):
    # Two cells of 3 %, 10 % and 30 % of the box each, at seeded places: every |D_i| of
    # the derived graph (CasADi floats) at 400 points of a cell (half at
    # velocity vertices) is at most the cell's bound (relative 1e-12 for the
    # float evaluation), and every value the cell reports as attained is at
    # most the derived value at its point.
    P, Xr, _, D, vidx, lo0, hi0 = chain_load
    rng = np.random.default_rng(7)
    fD = ca.Function("D", [Xr], [D])
    finite = 0
    for frac in (0.03, 0.1, 0.3):
        w = frac * (hi0 - lo0)
        a = lo0 + (hi0 - lo0 - w) * rng.random((2, lo0.size))
        ub, pts, vals, _ = P.rows_on_cells(a, a + w, np.zeros(2, dtype=int))
        for c in range(2):
            S = a[c] + w * rng.random((400, lo0.size))
            S[::2][:, vidx] = np.where(rng.random((200, len(vidx))) < 0.5, a[c][vidx], (a[c] + w)[vidx])
            y = np.max(np.asarray(fD.map(400)(S.T), float), axis=1)
            assert np.all(y <= ub[c] * (1 + 1e-12) + 1e-300)
            finite += int(frac == 0.03 and np.all(np.isfinite(ub[c])))
        ref = np.asarray(fD.map(pts.shape[0])(pts.T), float).T
        assert np.all(vals <= ref * (1 + 1e-12) + 1e-300)
    assert finite == 2  # the 3 % cells have finite bounds (else the test would check nothing)


def test_ldl_enclosure_only_tightens_and_stays_sound():
    # ldl=True intersects the symbolic LDL^T tape's enclosure with the
    # residual form: on 3-link cells of 3 % of the box its bounds are at most
    # those without it, below on some (an intersection with the same residual form),
    # and at least every |D_i| of the derived graph at 300 points of the cell
    # (relative 1e-12 for the float evaluation).
    from dracon.design.models import planar_n_link

    P, Xr, _, D, vidx, lo0, hi0 = _chain_load(planar_n_link(3), 0.5, 1.0)
    Q = _chain_load(planar_n_link(3), 0.5, 1.0, ldl=True)[0]
    rng = np.random.default_rng(11)
    w = 0.03 * (hi0 - lo0)
    a = lo0 + (hi0 - lo0 - w) * rng.random((3, lo0.size))
    comp = np.zeros(3, dtype=int)
    ub0, ub1 = P.rows_on_cells(a, a + w, comp)[0], Q.rows_on_cells(a, a + w, comp)[0]
    assert np.all(ub1 <= ub0) and np.any(ub1 < ub0)
    fD = ca.Function("D", [Xr], [D]).map(300)
    for c in range(3):
        y = np.max(np.asarray(fD((a[c] + w * rng.random((300, lo0.size))).T), float), axis=1)
        assert np.all(y <= ub1[c] * (1 + 1e-12))


# ---------------------------------------------------------------------------
# Exact trigonometric-polynomial forms (verify/certify/trigpoly.py)


def test_trig_forms_find_identities_and_reject_what_they_cannot_represent():
    # sin^2 + cos^2 - 1 is 0 and sin cos^2 + sin^3 is sin (closed forms); the
    # reduced forms must say so exactly; 3 sin(a) cos(b)^2 keeps a and b; sqrt,
    # a division by a variable and a raw variable have no exact form.
    from dracon.verify.certify.trigpoly import trig_polynomials

    x = ca.SX.sym("x", 2)
    s0, c0, c1 = ca.sin(x[0]), ca.cos(x[0]), ca.cos(x[1])
    f = ca.Function("f", [x], [ca.vertcat(s0 ** 2 + c0 * c0 - 1, s0 * c0 ** 2 + s0 ** 3, 3 * s0 * c1 ** 2 / 2)])
    T = trig_polynomials(f)
    assert T.is_zero().tolist() == [True, False, False]
    s, cb = T.ctx.gens()[0], T.ctx.gens()[3]  # generators s0, s1, c0, c1
    assert T.polys[1] == s
    assert T.polys[2] == s * (3 * cb ** 2) / 2 and T.depends().tolist() == [True, True]
    assert trig_polynomials(ca.Function("g", [x], [s0 + c1 ** 2 - c1 * c1])).depends().tolist() == [True, False]
    for bad in (ca.sqrt(2 + s0), s0 / (2 + c1), x[0] * c1):
        with pytest.raises(ValueError):
            trig_polynomials(ca.Function("h", [x], [bad]))


def test_exact_ingredients_equal_the_derived_graph(chain_load):
    # The rebuilt ingredients (M, dM/du, F from the reduced forms, coefficients
    # rounded to doubles) against the derived graph at 20 seeded points of the
    # box: every float value lies in the widened point enclosure, up to 1e-12
    # of the largest ingredient (the two graphs round differently).
    P, Xr = chain_load[0], chain_load[1]
    lo, hi = chain_load[5], chain_load[6]
    assert P.ing.exact
    xu = ca.vertcat(*[Xr[i] for i in np.r_[P.uidx, P.dropped].astype(int)])
    f = ca.Function("ing", [xu], [P._ing])
    X = lo + (hi - lo) * np.random.default_rng(9).random((20, lo.size))
    order = np.r_[P.uidx, P.dropped].astype(int)
    ref = np.asarray(f.map(20)(X[:, order].T), float)  # (N, 20)
    N = ref.shape[0]
    elo, ehi = P.ing.points(X[:, P.uidx].T.copy())
    tol = 1e-12 * np.max(np.abs(ref))
    assert np.all(elo[:N] - tol <= ref) and np.all(ref <= ehi[:N] + tol)


def test_puma560_mass_matrix_and_gravity_do_not_depend_on_q6(chain_load):
    # Link 6 of puma560 is symmetric about its axis, with its centre of mass on
    # it: M and g do not depend on q6, so the exact forms drop it (and only
    # it). Independent check: the derived graph of |D| moves by at most 1e-12
    # relative when only q6 moves, at 10 seeded points.
    P, Xr, _, D, _, lo, hi = chain_load
    if P.p != 6:
        assert P.dropped.size == 0  # the planar 3-link arm depends on both of its positions
        return
    assert P.dropped.tolist() == [4]  # Xr = [q2..q6, dq1..dq6]: position 4 is q6
    fD = ca.Function("D", [Xr], [D])
    rng = np.random.default_rng(2)
    for x in lo + (hi - lo) * rng.random((10, lo.size)):
        y = x.copy()
        y[4] = lo[4] + (hi[4] - lo[4]) * rng.random()
        a, b = np.asarray(fD(x), float), np.asarray(fD(y), float)
        assert np.all(np.abs(a - b) <= 1e-12 * np.max(np.abs(a)) + 1e-300)


def test_independent_fixer_drops_only_positions_m_does_not_depend_on():
    # M(q) = [[2 + sin(q2)^2 + cos(q2)^2, cos(q1)], [cos(q1), 1]] names q1 and
    # q2, but in truth depends on q1 alone (its (0, 0) entry is 3). The fixer must drop q2, keep q1, and the fixed M must
    # equal M at 20 seeded points of the box (1e-15: the float evaluation).
    from dracon.verify.operating import restrict
    from dracon.verify.structured import independent_fixer

    X = ca.SX.sym("X", 6)  # q1..q3, dq1..dq3
    q = X[:3]
    M = ca.vertcat(ca.horzcat(2 + ca.sin(q[1]) ** 2 + ca.cos(q[1]) ** 2, ca.cos(q[0])), ca.horzcat(ca.cos(q[0]), 1))
    lo, hi = -np.ones(6), np.ones(6)
    fix = independent_fixer(M, X, lo, hi, 3)
    _, _, idx, _ = restrict(fix(M), X, lo, hi)
    assert idx.tolist() == [0]
    f, g = ca.Function("f", [X], [M]), ca.Function("g", [X], [fix(M)])
    for x in lo + (hi - lo) * np.random.default_rng(4).random((20, 6)):
        assert np.max(np.abs(np.asarray(f(x)) - np.asarray(g(x)))) <= 1e-15
    # a position M does depend on in truth is never dropped, whatever its graph
    M2 = M + ca.DM([[0, 0], [0, 1]]) * ca.sin(q[1]) * ca.cos(q[1])
    _, _, idx2, _ = restrict(independent_fixer(M2, X, lo, hi, 3)(M2), X, lo, hi)
    assert idx2.tolist() == [0, 1]


# ---------------------------------------------------------------------------
# The pointwise ratios on the structured load and inverse (loads.PointwiseProblem)


@pytest.fixture(scope="module")
def planar3_pointwise(planar3_design):
    from dracon.verify.operating import operating_set, quantities
    from dracon.verify.structured import pointwise_problem_on

    Q, op = quantities(planar3_design, compact=False), operating_set(planar3_design.design)
    rho = np.array([j.rho for j in planar3_design.design.joints])
    P, idx, Xr = pointwise_problem_on(planar3_design, Q, op.lo, op.hi, rho)
    return P, Xr, op.lo[idx], op.hi[idx]


def test_pointwise_cells_contain_dense_samples(planar3_pointwise):
    # Cells of 3 % and 20 % of the box at seeded places (on the 20 % ones
    # M^-1 is not enclosed: inf, which must still pass): the derived graph's
    # ratios (CasADi floats) at 300 points of a cell (half at velocity
    # corners) are at most the cell's bounds, the values reported as attained
    # are at most the derived values at their points, and point enclosures
    # contain the float values (all relative 1e-12: the float evaluation).
    P, Xr, lo0, hi0 = planar3_pointwise
    vidx = P.load.vidx
    f = ca.Function("r", [Xr], [P._ffun(Xr)])
    rng = np.random.default_rng(13)
    finite = 0
    for frac in (0.03, 0.2):
        w = frac * (hi0 - lo0)
        a = lo0 + (hi0 - lo0 - w) * rng.random((2, lo0.size))
        ub, pts, vals, _ = P.rows_on_cells(a, a + w, np.zeros(2, dtype=int))
        finite += int(np.all(np.isfinite(ub[:, 0]))) if frac == 0.03 else 0
        for c in range(2):
            S = a[c] + w * rng.random((300, lo0.size))
            S[::2][:, vidx] = np.where(rng.random((150, vidx.size)) < 0.5, a[c][vidx], (a[c] + w)[vidx])
            y = np.asarray(f.map(300)(S.T), float).T
            assert np.all(y <= ub[c] * (1 + 1e-12))
            plo, phi = P.eval_points(S[:20])
            assert np.all(plo <= y[:20] * (1 + 1e-12)) and np.all(y[:20] <= phi * (1 + 1e-12))
        ref = np.asarray(f.map(pts.shape[0])(pts.T), float).T
        assert np.all(vals <= ref * (1 + 1e-12))
    assert finite == 1  # the 3 % cells have finite bounds (else the test would check little); 20 % ones need not


def test_pointwise_search_closes_the_max_and_never_below_samples(planar3_pointwise):
    # max_of_rows on a sub-box of 4 % of the set: the search stops when the
    # largest row is within the gap (5 %), and its bound is never below 10^4
    # seeded samples of the derived graph on the sub-box (relative 1e-12).
    from dracon.verify.certify.shared import shared_max

    P, Xr, lo0, hi0 = planar3_pointwise
    lo = lo0 + 0.3 * (hi0 - lo0)
    hi = lo + 0.04 * (hi0 - lo0)
    res = shared_max(P, lo, hi, gap=0.05, work=20_000)
    low, up_ = max(r.lower for r in res), max(r.upper for r in res)
    assert up_ - low <= 0.05 * low
    S = lo + (hi - lo) * np.random.default_rng(1).random((10_000, lo.size))
    seen = np.max(np.asarray(ca.Function("r", [Xr], [P._ffun(Xr)]).map(10_000)(S.T), float))
    assert seen <= up_ * (1 + 1e-12)
