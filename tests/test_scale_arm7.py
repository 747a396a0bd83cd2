"""The centred (Cholesky-frame) enclosure of M^-1 for ill-conditioned M (issue 9 part 3, 7 joints).

References are independent of the code under test: a closed-form inverse
(a rotated diag(1, eps)), numpy's inverse of CasADi's float M of the
franka-panda, and a matrix family planted singular inside a cell. Each
tolerance is stated at its assert; every RNG is seeded.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from dracon.verify.certify.diagnose import diagnose_inverse
from dracon.verify.certify.inverse import InverseProblem, MatrixEnclosure, centred_inverse, certify_pd, inverse_enclosure

EPS = 1e-3

# franka-panda's joint limits q2..q7 (q1 does not enter M): the URDF's
PANDA_LO = np.array([-1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
PANDA_HI = np.array([1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])


def rotated(x):
    """M(x) = R(x) diag(1, EPS) R(x)^T (CasADi) and its inverse in closed form (numpy, x a float)."""
    c, s = ca.cos(x[0]), ca.sin(x[0])
    R = ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))
    return R @ ca.diag(ca.vertcat(1.0, EPS)) @ R.T


def rotated_inverse(x):
    c, s = np.cos(x), np.sin(x)
    R = np.array([[c, -s], [s, c]])
    return R @ np.diag([1.0, 1.0 / EPS]) @ R.T


def centred_on(Me, lo, hi):
    Mcell, dM, c, d = Me.on_cells(lo, hi)
    return inverse_enclosure(Mcell), centred_inverse(Me.at_points(c), dM, d)[:2]


@pytest.fixture(scope="module")
def panda(panda_inertia):
    """franka-panda's M(q2..q7) (q1 does not enter), an InverseProblem of row 6 of
    E = M^-1 / 60 - I (beta = 60 for every joint, about the case's; the session's Taylor
    forms of M), and float M."""
    M, x, Mf, taylor = panda_inertia
    W = np.zeros((1, 7, 7))
    W[0, 6, :] = 1.0
    E = ca.solve(M, ca.SX.eye(7)) / 60.0 - ca.SX.eye(7)
    P = InverseProblem(M, x, np.full(7, 60.0), ca.sum2(ca.fabs(E[6, :])), weights=W)
    P.Menc.taylor = taylor
    return P, Mf


def panda_cells(frac, k, seed):
    rng = np.random.default_rng(seed)
    w = (PANDA_HI - PANDA_LO) / frac
    c = PANDA_LO + (PANDA_HI - PANDA_LO - w) * rng.random((k, 6)) + w / 2
    return c - w / 2, c + w / 2


def test_centred_form_holds_the_closed_form_inverse_where_the_hull_fails():
    # cond(M) = 1e3 and M turns with x: on cells 0.01 wide the hull [M] varies by
    # 1e-2 against lambda_min 1e-3 (Krawczyk fails), while in the frame of the
    # Cholesky factor M varies by about 0.3 (the centred test holds). The
    # enclosure must hold the closed-form inverse at 200 seeded points per cell
    # (1e-9 relative to 1/EPS: the closed form's own rounding is far below).
    x = ca.SX.sym("x", 1)
    Me = MatrixEnclosure(rotated(x), x)
    lo = np.array([[0.3], [1.1], [-2.0], [2.9]])
    hi = lo + 0.01
    (_, hull_ok), ((Ylo, Yhi), m) = centred_on(Me, lo, hi)
    assert not np.any(hull_ok) and np.all(m > 0)
    rng = np.random.default_rng(0)
    for j in range(lo.shape[0]):
        for xs in lo[j, 0] + 0.01 * rng.random(200):
            Y = rotated_inverse(xs)
            tol = 1e-9 / EPS
            assert np.all(Ylo[j] - tol <= Y) and np.all(Y <= Yhi[j] + tol)
        # and finite and useful: the second-order remainder u_i u_j / m is about
        # 0.18 / EPS wide on these cells (the inverse itself varies by 0.02 / EPS)
        assert np.max(Yhi[j] - Ylo[j]) < 0.25 / EPS


def test_centred_form_never_proves_a_singular_cell():
    # M(x) = [[1, x], [x, 1]] is singular at x = 1: no cell containing 1 may be
    # proved (a planted violation), while a cell away from it is, and holds the
    # closed-form inverse [[1, -x], [-x, 1]] / (1 - x^2) at 100 seeded points
    # (1e-9 relative to its largest entry).
    x = ca.SX.sym("x", 1)
    M = ca.vertcat(ca.horzcat(1.0, x), ca.horzcat(x, 1.0))
    Me = MatrixEnclosure(M, x)
    lo = np.array([[0.9], [0.999], [0.5], [0.99999]])
    hi = np.array([[1.1], [1.0], [0.6], [1.00001]])
    _, ((Ylo, Yhi), m) = centred_on(Me, lo, hi)
    assert not np.any(m[[0, 1, 3]] > 0) and np.all(np.isinf(Ylo[[0, 1, 3]]))
    assert m[2] > 0
    for xs in 0.5 + 0.1 * np.random.default_rng(1).random(100):
        Y = np.array([[1.0, -xs], [-xs, 1.0]]) / (1 - xs * xs)
        assert np.all(Ylo[2] - 1e-9 * 4 <= Y) and np.all(Y <= Yhi[2] + 1e-9 * 4)


def test_panda_centred_enclosure_holds_numpy_inverse_and_beats_the_hull(panda):
    # franka-panda (lambda_min(M) about 0.005): on 40 seeded cells 1/64 of the
    # box in every joint, the centred test must prove some cells the hull's
    # Krawczyk test cannot, and never fail where the hull holds... is not
    # claimed (they are different tests); every proved enclosure holds numpy's
    # inverse at 10 seeded points of its cell (1e-10 relative to the largest
    # entry: cond(M) < 1e4, so the float reference is good to ~1e-12).
    P, Mf = panda
    lo, hi = panda_cells(64, 40, seed=2)
    ((_, _), hull_ok), ((Ylo, Yhi), m) = centred_on(P.Menc, lo, hi)
    proved = m > 0
    assert np.count_nonzero(proved & ~hull_ok) >= 5
    assert np.count_nonzero(proved) > np.count_nonzero(hull_ok)
    rng = np.random.default_rng(3)
    for j in np.flatnonzero(proved):
        S = lo[j] + (hi[j] - lo[j]) * rng.random((10, 6))
        Y = np.linalg.inv(np.asarray(Mf.map(10)(S.T)).T.reshape(10, 7, 7))
        tol = 1e-10 * np.max(np.abs(Y))
        assert np.all(Ylo[j] - tol <= Y) and np.all(Y <= Yhi[j] + tol)


def test_panda_E_on_cells_where_only_the_centred_form_holds(panda):
    # InverseProblem uses the centred form where the hull fails: E = beta^-1
    # M^-1 - I is finite on the cells the centred test proves and holds the
    # float E at 10 seeded points per cell (1e-10 relative to the largest
    # entry, as above).
    P, Mf = panda
    lo, hi = panda_cells(64, 12, seed=4)
    (Elo, Ehi), _, G, _ = P.enclose_E(lo, hi)
    tried = ~np.isnan(G.split_hint[:, 0])  # the hull failed there and the centred form was tried
    only = np.flatnonzero(tried & np.all(np.isfinite(Elo) & np.isfinite(Ehi), axis=(1, 2)))
    assert only.size >= 1
    rng = np.random.default_rng(5)
    for j in only:
        i = j
        S = lo[j] + (hi[j] - lo[j]) * rng.random((10, 6))
        Ef = np.linalg.inv(np.asarray(Mf.map(10)(S.T)).T.reshape(10, 7, 7)) / 60.0 - np.eye(7)
        tol = 1e-10 * np.max(np.abs(Ef))
        assert np.all(Elo[i] - tol <= Ef) and np.all(Ef <= Ehi[i] + tol)


def test_diagnosis_counts_cells_the_centred_form_proves():
    # rotated(x) on [0, 0.16] cut into 16 test cells of 0.01: the hull's test
    # fails on all of them (see the first test), the centred one holds, so the
    # diagnosis finds no cell without a finite enclosure of M^-1.
    x = ca.SX.sym("x", 1)
    Mx = rotated(x)
    E = ca.solve(Mx, ca.SX.eye(2)) - ca.SX.eye(2)
    P = InverseProblem(Mx, x, [1.0, 1.0], ca.fabs(E[0, 0]), weights=np.array([[[1.0, 0.0], [0.0, 0.0]]]))
    assert diagnose_inverse(P, np.array([0.0]), np.array([0.16]), cells=16).infinite == 0.0
    P.centred = False
    dg = diagnose_inverse(P, np.array([0.0]), np.array([0.16]), cells=16)
    assert dg.infinite >= 0.5  # the scaled Krawczyk test rescues a few
    # the note gives the cells the centred test needs: 0.16 a / 2 = 2.5 (see the next test)
    assert "about 2.5 cells" in dg.text()


def test_cell_estimate_matches_the_closed_form():
    # rotated(x): in the frame of M's Cholesky factor dM/dx is [[0, a], [a, 0]]
    # up to sign, a = (1 - EPS) / sqrt(EPS), at every x, so the linear part
    # stays PD on cells up to 2 / a wide: (hi - lo) a / 2 pieces (1e-9
    # relative: float eigenvalues of 2 x 2 matrices).
    x = ca.SX.sym("x", 1)
    cells, pieces = MatrixEnclosure(rotated(x), x).centred_estimate(np.array([0.0]), np.array([1.0]), points=16)
    expected = (1 - EPS) / np.sqrt(EPS) / 2
    assert cells == pytest.approx(expected, rel=1e-9) and pieces[0] == pytest.approx(expected, rel=1e-9)


def test_certify_pd_brackets_the_closed_form_eigenvalues():
    # M(u) = [[2 + cos u, 1/2], [1/2, 1]] on u in [0, pi]: lambda_min and lambda_max in closed
    # form on a 20001-point grid (their extrema are at the ends, the grid holds both); a shift 1 %
    # inside either is proved, 1 % outside fails with a witness where numpy's eigenvalue is on the
    # wrong side of the shift
    u = ca.SX.sym("u", 1)
    Me = MatrixEnclosure(ca.vertcat(ca.horzcat(2 + ca.cos(u), 0.5), ca.horzcat(0.5, 1.0)), u)
    g = np.linspace(0.0, np.pi, 20001)
    a = 2 + np.cos(g)
    disc = np.sqrt(((a - 1) / 2) ** 2 + 0.25)
    lmin, lmax = np.min((a + 1) / 2 - disc), np.max((a + 1) / 2 + disc)
    lo, hi = np.array([0.0]), np.array([np.pi])
    for sign, ext in ((1.0, lmin), (-1.0, lmax)):
        inside, outside = ext * (1 - 0.01 * sign), ext * (1 + 0.01 * sign)
        res = certify_pd(Me, lo, hi, (np.full(2, inside), np.full(2, inside)), sign, work=5000)
        assert res.verdict == "pass" and res.work < 5000
        res = certify_pd(Me, lo, hi, (np.full(2, outside), np.full(2, outside)), sign, work=5000)
        assert res.verdict == "fail"
        (uw,) = res.witness
        ev = np.linalg.eigvalsh([[2 + np.cos(uw), 0.5], [0.5, 1.0]])
        assert (ev[0] <= outside) if sign > 0 else (ev[1] >= outside)


def test_panda_certify_pd_on_a_task_box(panda):
    # franka-panda's M on a box 0.2 rad wide per joint at the centre of bench/franka-task-box.toml's
    # (q2..q7): lambda_min(M) >= 0.9 times the least of 400 seeded samples is proved (49 cells), and
    # 1.02 times it fails with a witness at which numpy's lambda_min is below the shift
    P, Mf = panda
    c = np.array([0.25, 0.25, -1.25, 0.25, 1.75, 0.25])
    lo, hi = c - 0.1, c + 0.1
    S = lo + (hi - lo) * np.random.default_rng(8).random((400, 6))
    lam = min(np.linalg.eigvalsh(np.asarray(Mf(x)))[0] for x in S)
    res = certify_pd(P.Menc, lo, hi, (np.full(7, 0.9 * lam), np.full(7, 0.9 * lam)), 1.0, work=20000)
    assert res.verdict == "pass"
    res = certify_pd(P.Menc, lo, hi, (np.full(7, 1.02 * lam), np.full(7, 1.02 * lam)), 1.0, work=20000)
    assert res.verdict == "fail" and np.linalg.eigvalsh(np.asarray(Mf(res.witness)))[0] <= 1.02 * lam


def test_load_bound_uses_the_centred_form_where_the_hull_fails():
    # D = -beta^-1 M^-1 b with M = rotated(x) (the hull's Krawczyk test fails on cells 0.01 wide,
    # the centred one holds: test_centred_form_holds_the_closed_form_inverse_where_the_hull_fails)
    # and b = [v^2, v]: every row's bound on those cells must be finite and at least |D_i| from the
    # closed-form inverse at 100 seeded points per cell (slack 1e-9 relative to 1/EPS)
    from dracon.verify.certify.loads import LoadProblem

    x = ca.SX.sym("x", 2)  # (position, velocity)
    M = rotated(x)
    b = ca.vertcat(x[1] ** 2, x[1])
    beta = np.array([1.0, 1.0])
    D = -ca.solve(M, b)
    P = LoadProblem(M, b, x, [1], beta, ca.fabs(D))
    lo = np.array([[0.3, -1.0], [1.1, 0.5], [-2.0, -0.2], [2.9, 1.0]])
    hi = lo + np.array([0.01, 0.5])
    ub = P.rows_on_cells(lo, hi, np.zeros(4, dtype=int))[0]
    assert np.all(np.isfinite(ub))
    rng = np.random.default_rng(9)
    for j in range(lo.shape[0]):
        for xs, vs in lo[j] + (hi[j] - lo[j]) * rng.random((100, 2)):
            d = np.abs(rotated_inverse(xs) @ np.array([vs * vs, vs]))
            assert np.all(d <= ub[j] + 1e-9 / EPS)
