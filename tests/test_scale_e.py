"""The E side of certification at scale: cell enclosures of M^-1 and E, row signs, the shared search.

References are independent of the code under test: numpy's inverse of
CasADi's float M at random points of each cell, CasADi's float values of
the derived graph (the symbolic LDL^T inverse), the arb arithmetic on the
derived graph, and a fake clock for the time cap.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from dracon.verify.certify import arb_engine
from dracon.verify.certify.inverse import InverseProblem, inverse_enclosure
from dracon.verify.certify.shared import shared_max
from dracon.verify.checks import restrict
from dracon.verify.operating import operating_set, quantities


def _e_problem(result, entries=None, box=None):
    """InverseProblem of the entries |E_ij| (all if None), the row sums and ||E||_F; its box; float M."""
    Q = quantities(result, compact=False)
    op = operating_set(result.design)
    n = result.design.n
    Xr, _, idx, _ = restrict(Q.M, Q.X, op.lo, op.hi)
    sb = lambda e: ca.substitute(e, Q.X[idx.tolist()], Xr)  # noqa: E731 - local one-liner
    entries = [(i, j) for i in range(n) for j in range(n)] if entries is None else entries
    W, objs = [], []
    for i, j in entries:
        w = np.zeros((n, n))
        w[i, j] = 1.0
        W.append(w)
        objs.append(ca.fabs(Q.E[i, j]))
    for i in range(n):
        w = np.zeros((n, n))
        w[i, :] = 1.0
        W.append(w)
        objs.append(sum(ca.fabs(Q.E[i, j]) for j in range(n)))
    objs.append(ca.sqrt(ca.sumsqr(Q.E)))
    P = InverseProblem(sb(Q.M), Xr, np.asarray(result.beta, float), sb(ca.vertcat(*objs)), weights=np.array(W),
                       frobenius=True)
    Mf = ca.Function("M", [Xr], [sb(Q.M)])
    return P, op.lo[idx], op.hi[idx], Mf, sb(Q.E), Xr


def _cells(lo, hi, fracs, seed):
    """Seeded cells of the given fractions of the box."""
    rng = np.random.default_rng(seed)
    out = []
    for f in fracs:
        w = f * (hi - lo)
        a = lo + (hi - lo - w) * rng.random(lo.size)
        out.append((a, a + w))
    return np.array([c[0] for c in out]), np.array([c[1] for c in out])


@pytest.fixture(scope="module")
def planar3(planar3_design):
    return _e_problem(planar3_design)


@pytest.fixture(scope="module")
def puma(puma_design):
    return _e_problem(puma_design, entries=[(4, 5)])


@pytest.mark.parametrize("arm", ["planar3", "puma"])
def test_cell_enclosures_contain_numpy_inverse(arm, request):
    # M^-1 (numpy's inverse of CasADi's float M) and E = beta^-1 M^-1 - I at
    # 100 seeded points of each of 4 cells (1 % to the whole box) lie in the
    # cell enclosures; 1e-12 relative to the largest entry covers the float
    # reference's own rounding (its condition number is below 1e3).
    P, lo0, hi0, Mf, _, _ = request.getfixturevalue(arm)
    lo, hi = _cells(lo0, hi0, [0.01, 0.1, 0.4, 1.0], seed=1)
    (Elo, Ehi), _, _, _ = P.enclose_E(lo, hi)
    (Xlo, Xhi), ok = inverse_enclosure(P.Menc.on_cells(lo, hi)[0])
    assert ok[0]  # the Krawczyk test holds at least on the smallest cell (elsewhere the enclosure may be inf)
    rng = np.random.default_rng(2)
    for c in range(lo.shape[0]):
        S = lo[c] + (hi[c] - lo[c]) * rng.random((100, lo.shape[1]))
        Minv = np.linalg.inv(np.asarray(Mf.map(100)(S.T)).T.reshape(100, P.p, P.p).transpose(0, 2, 1))
        E = Minv / P.beta[None, :, None] - np.eye(P.p)
        tol = 1e-12 * np.max(np.abs(Minv))
        assert np.all(Xlo[c] - tol <= Minv) and np.all(Minv <= Xhi[c] + tol)
        assert np.all(Elo[c] - tol <= E) and np.all(E <= Ehi[c] + tol)


def test_small_entries_of_the_inverse_are_enclosed_tightly(puma):
    # puma560's |E[4,5]| is about 1e-8 on a cell of 20 % of the box, against
    # entries of 0.3: its enclosure there must be within 5 times the largest
    # of 2000 float samples of the cell (two contractions of the Krawczyk
    # box gave 85 to 250 times on such cells, six give 2 to 4).
    P, lo0, hi0, Mf, _, _ = puma
    lo, hi = _cells(lo0, hi0, [0.2], seed=3)
    (Elo, Ehi), _, _, _ = P.enclose_E(lo, hi)
    S = lo[0] + (hi[0] - lo[0]) * np.random.default_rng(4).random((2000, lo.shape[1]))
    Minv = np.linalg.inv(np.asarray(Mf.map(2000)(S.T)).T.reshape(2000, P.p, P.p).transpose(0, 2, 1))
    smax = np.max(np.abs(Minv[:, 4, 5] / P.beta[4]))
    assert max(abs(Elo[0, 4, 5]), abs(Ehi[0, 4, 5])) <= 5.0 * smax


def test_row_signs_hold_between_samples(planar3):
    # Where a row is certified increasing (decreasing) in x_t on a cell, its
    # float value (derived graph) at 50 seeded pairs of points of the cell
    # that differ only in x_t is ordered that way (1e-12 absolute: float
    # rounding of the derived graph). Some signs must be certain on small cells.
    P, lo0, hi0, _, _, Xr = planar3
    lo, hi = _cells(lo0, hi0, [0.02, 0.05, 0.1, 0.2] * 3, seed=5)
    E, _, G, _ = P.enclose_E(lo, hi)
    mono = P.row_signs(E, G)
    assert np.count_nonzero(mono) > 0
    rng = np.random.default_rng(6)
    for c, r, t in zip(*np.nonzero(mono)):
        A = lo[c] + (hi[c] - lo[c]) * rng.random((50, lo.shape[1]))
        B = A.copy()
        B[:, t] = lo[c, t] + (hi[c, t] - lo[c, t]) * rng.random(50)
        fa = np.array([P.eval_float(x)[r] for x in A])
        fb = np.array([P.eval_float(x)[r] for x in B])
        assert np.all(mono[c, r, t] * (fb - fa) * np.sign(B[:, t] - A[:, t]) >= -1e-12)


def test_local_search_never_descends_and_stays_in_the_box(planar3):
    # Projected gradient ascent: from 12 seeded starts, each row's float value
    # at the point reached is at least its value at the start (exact
    # comparison: a step is taken only if it increases the value).
    P, lo, hi, _, _, _ = planar3
    rng = np.random.default_rng(7)
    X0 = lo + (hi - lo) * rng.random((12, lo.size))
    rows = rng.integers(0, P.m, 12)
    X = P.local_max(X0, rows, lo, hi)
    assert np.all(lo <= X) and np.all(X <= hi)
    f0 = np.array([P.eval_float(x)[r] for x, r in zip(X0, rows)])
    f1 = np.array([P.eval_float(x)[r] for x, r in zip(X, rows)])
    assert np.all(f1 >= f0 - 1e-12)  # 1e-12: the derived graph's rounding vs the local search's numpy floats


def test_shared_E_search_holds_and_agrees_with_arb(planar3):
    # Every row of the 3-link E on a quarter of the box, one shared search
    # at a 2 % gap: each certified upper end is >= the largest of 4000 float
    # samples of the derived graph (1e-12 relative: the samples' own
    # rounding), each lower end <= upper <= lower * 1.02, and |E[0,0]|'s bracket
    # overlaps the arb arithmetic's on the same box.
    P, lo0, hi0, _, Es, Xr = planar3
    lo, hi = _cells(lo0, hi0, [0.25], seed=8)
    lo, hi = lo[0], hi[0]
    res = shared_max(P, lo, hi, gap=0.02, work=40000)
    S = lo + (hi - lo) * np.random.default_rng(9).random((4000, lo.size))
    vals = np.array([P.eval_float(x) for x in S])
    for r, m in enumerate(res):
        assert m.status == "converged" and m.lower <= m.upper <= m.lower * 1.02 + 1e-15
        assert np.max(vals[:, r]) <= m.upper * (1 + 1e-12)
    a = arb_engine.certified_max(arb_engine.ArbFunction.from_expr(Es[0, 0], Xr), lo, hi, absolute=True, gap=0.02,
                                 work=3000)
    assert max(a.lower, res[0].lower) <= min(a.upper, res[0].upper)


class _Counting:
    """An evaluator that counts the cells it bounds (in this process)."""

    def __init__(self):
        self.cells = 0

    def evaluate(self, backend, lo, hi, comp):
        self.cells += comp.size
        return backend.evaluate(lo, hi, comp)


class _FakeClock:
    """0 s until the evaluator has bounded ``at`` cells, then 100 s."""

    def __init__(self, ev, at):
        self.ev, self.at = ev, at

    def __call__(self):
        return 0.0 if self.ev.cells < self.at else 100.0


def test_time_cap_is_honoured_within_a_round(planar3):
    # The clock jumps past the 50 s cap once 10000 cells are bounded, inside
    # a round that bisects up to 4096 cells: the search stops within one
    # 512-cell chunk (1024 cells, plus the re-bounded faces of that chunk),
    # not at the end of the round (14355 cells when the clock is read only
    # between rounds). Its notes name the time cap and the bracket
    # still holds against 2000 float samples (1e-12 relative: their rounding).
    P, lo, hi, _, _, _ = planar3
    ev = _Counting()
    res = shared_max(P, lo, hi, gap=1e-9, work=10**7, max_seconds=50.0, evaluator=ev, clock=_FakeClock(ev, 10000))
    assert 10000 <= res[0].work < 12500 and any("time cap" in nt for nt in res[0].notes)
    S = lo + (hi - lo) * np.random.default_rng(10).random((2000, lo.size))
    vals = np.array([P.eval_float(x) for x in S])
    for r, m in enumerate(res):
        assert m.lower <= m.upper and np.max(vals[:, r]) <= m.upper * (1 + 1e-12)


def test_scaled_krawczyk_test_encloses_an_ill_scaled_inverse():
    # M in [Mc - D, Mc + D], Mc = diag(1, 1e-3): the rows of |I - Mc^-1 M|
    # differ by 1e3 and the second sums to about 2 (the unscaled test r < 1
    # fails), while its spectral radius is about 0.03. The enclosure must be
    # finite and hold the numpy inverses of 500 seeded members (1e-12
    # relative: their rounding, condition number below 1e4).
    Mc = np.diag([1.0, 1e-3])
    D = np.array([[1e-4, 5e-4], [2e-3, 1e-7]])
    assert np.max(np.sum(np.abs(np.linalg.inv(Mc)) @ D, axis=1)) > 1.0
    (Xlo, Xhi), ok = inverse_enclosure(((Mc - D)[None], (Mc + D)[None]))
    assert ok[0] and np.all(np.isfinite(Xlo)) and np.all(np.isfinite(Xhi))
    rng = np.random.default_rng(11)
    for M in Mc + D * (2 * rng.random((500, 2, 2)) - 1):
        Y = np.linalg.inv(M)
        tol = 1e-12 * np.max(np.abs(Y))
        assert np.all(Xlo[0] - tol <= Y) and np.all(Y <= Xhi[0] + tol)


def test_entries_zero_by_block_structure_are_exact():
    # M(x) = blockdiag(A(x0), b(x1)) (a permuted block diagonal: rows 0, 2
    # and row 1): E_01, E_10, E_12, E_21 are 0 for every x, so their bounds
    # are exactly 0 on every cell; the other entries still hold numpy's
    # inverse at 100 seeded points (1e-12 relative: its rounding).
    x = ca.SX.sym("x", 2)
    M = ca.SX.zeros(3, 3)
    M[0, 0], M[2, 2], M[0, 2] = 2 + ca.cos(x[0]), 1.5 + 0.5 * ca.sin(x[0]), 0.3 * ca.cos(x[0])
    M[2, 0] = M[0, 2]
    M[1, 1] = 1 + 0.5 * ca.cos(x[1]) ** 2
    E = ca.solve(M, ca.SX.eye(3)) - ca.SX.eye(3)
    W = np.zeros((1, 3, 3))
    W[0, 0, :] = 1.0
    P = InverseProblem(M, x, [1.0, 1.0, 1.0], ca.sum2(ca.fabs(E[0, :])), weights=W)
    lo, hi = np.array([[-1.0, -1.0], [0.0, 0.5]]), np.array([[1.0, 1.0], [0.2, 0.6]])
    (Elo, Ehi), _, _, _ = P.enclose_E(lo, hi)
    for i, j in ((0, 1), (1, 0), (1, 2), (2, 1)):
        assert np.all(Elo[:, i, j] == 0.0) and np.all(Ehi[:, i, j] == 0.0)
    Mf = ca.Function("M", [x], [M])
    rng = np.random.default_rng(12)
    for c in range(2):
        for s in lo[c] + (hi[c] - lo[c]) * rng.random((100, 2)):
            Y = np.linalg.inv(np.asarray(Mf(s))) - np.eye(3)
            assert np.all(Elo[c] - 1e-12 <= Y) and np.all(Y <= Ehi[c] + 1e-12)
