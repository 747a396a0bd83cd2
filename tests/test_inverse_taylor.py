"""Second-order Taylor forms from the exact trigonometric forms, and the centred inverse built on them.

References are independent of the code under test: derivatives by hand in
closed form, the Lagrange bound of one frequency (sup |cos'''| = 1), CasADi's
float M of the franka-panda and numpy's inverse of it, and a matrix family
planted singular inside a cell. Each tolerance is stated at its assert;
every RNG is seeded.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from dracon.verify.certify.inverse import MatrixEnclosure, centred_inverse
from dracon.verify.certify.trigpoly import TaylorForms, trig_polynomials

# franka-panda's joint limits q2..q7 (q1 does not enter M): the URDF's
PANDA_LO = np.array([-1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
PANDA_HI = np.array([1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])


def small_forms():
    """TaylorForms of f = [3 sin u0 cos^2 u1 - cos(u0 + u1), 2 cos^2 u0, cos u0] (u in R^2)."""
    u = ca.SX.sym("u", 2)
    f = ca.vertcat(3 * ca.sin(u[0]) * ca.cos(u[1]) ** 2 - (ca.cos(u[0]) * ca.cos(u[1]) - ca.sin(u[0]) * ca.sin(u[1])),
                   2 * ca.cos(u[0]) * ca.cos(u[0]), ca.cos(u[0]))
    return TaylorForms(trig_polynomials(ca.Function("f", [u], [f]))), ca.Function("f", [u], [f])


def closed_forms(u0, u1):
    """(value (3,), gradient (2, 3), Hessian over pairs (0,0), (0,1), (1,1): (3, 3)) by hand."""
    s0, c0, s1, c1 = np.sin(u0), np.cos(u0), np.sin(u1), np.cos(u1)
    cs, sn = np.cos(u0 + u1), np.sin(u0 + u1)
    val = [3 * s0 * c1 ** 2 - cs, 2 * c0 ** 2, c0]
    grad = [[3 * c0 * c1 ** 2 + sn, -2 * np.sin(2 * u0), -s0], [-6 * s0 * c1 * s1 + sn, 0.0, 0.0]]
    hess = [[-3 * s0 * c1 ** 2 + cs, -4 * np.cos(2 * u0), -c0], [-6 * c0 * c1 * s1 + cs, 0.0, 0.0],
            [-6 * s0 * (c1 ** 2 - s1 ** 2) + cs, 0.0, 0.0]]
    return np.array(val), np.array(grad), np.array(hess)


def test_taylor_point_values_hold_the_closed_form_derivatives():
    # at 50 seeded points the point enclosures of the value, the gradient and
    # the Hessian must hold the hand-derived closed forms (slack 1e-13: the
    # closed forms' own float rounding, values of order 10), and be narrow
    # (each below 4e-12 wide: the allowance for the library's sin and cos,
    # 2^-48 relative each, times degree and coefficients of about 10)
    T, _ = small_forms()
    assert T.pairs == [(0, 0), (0, 1), (1, 1)]
    C = np.random.default_rng(0).uniform(-4, 4, (50, 2))
    val, grad, hess, _, _ = T.expand(C, np.zeros((50, 2)))
    for k, (u0, u1) in enumerate(C):
        v, g, h = closed_forms(u0, u1)
        for (lo, hi), ref in ((val, v), (grad, g), (hess, h)):
            assert np.all(lo[..., k] - 1e-13 <= ref) and np.all(ref <= hi[..., k] + 1e-13)
            assert np.all(hi[..., k] - lo[..., k] < 4e-12)


def test_taylor_remainders_bound_the_error_and_are_the_lagrange_bound_for_one_frequency():
    # on 20 seeded cells (half-widths up to 0.4) the third-order remainder of
    # the value and the second-order one of the gradient bound the error of
    # the closed-form Taylor polynomials at 40 seeded points per cell (slack
    # 1e-12, the closed forms' rounding); for cos u0 alone (one frequency) the
    # bound is the Lagrange bound r0^3 / 6 itself (within 1e-12 relative)
    T, _ = small_forms()
    rng = np.random.default_rng(1)
    C = rng.uniform(-3, 3, (20, 2))
    R = rng.uniform(0.0, 0.4, (20, 2))
    _, _, _, r3, rg = T.expand(C, R)
    for k in range(20):
        v0, g0, h0 = closed_forms(*C[k])
        for d in R[k] * rng.uniform(-1, 1, (40, 2)):
            v, g, _ = closed_forms(*(C[k] + d))
            quad = 0.5 * h0[0] * d[0] ** 2 + h0[1] * d[0] * d[1] + 0.5 * h0[2] * d[1] ** 2
            assert np.all(np.abs(v - (v0 + d @ g0 + quad)) <= r3[:, k] + 1e-12)
            gq = np.array([h0[0] * d[0] + h0[1] * d[1], h0[1] * d[0] + h0[2] * d[1]])
            assert np.all(np.abs(g - (g0 + gq)) <= rg[:, :, k] + 1e-12)
        # the fourth-order form: |cos''' (c0)| r0^3 / 6 + r0^4 / 24 (one frequency: |W.d| <= r0), or the
        # third-order bound where smaller (1e-12 relative: the point value of sin c0)
        fourth = abs(np.sin(C[k, 0])) * R[k, 0] ** 3 / 6 + R[k, 0] ** 4 / 24
        assert r3[2, k] == pytest.approx(min(R[k, 0] ** 3 / 6, fourth), rel=1e-12)
    T.triples = []  # the third-order bounds alone: for cos u0 the Lagrange bound itself
    r3 = T.expand(C, R)[3]
    assert np.allclose(r3[2], R[:, 0] ** 3 / 6, rtol=1e-12, atol=0) and np.all(r3[2] >= R[:, 0] ** 3 / 6)


@pytest.fixture(scope="module")
def panda(panda_inertia):
    """franka-panda's M(q2..q7) as a MatrixEnclosure (the session's Taylor forms of it), and its float M."""
    M, x, Mf, taylor = panda_inertia
    Me = MatrixEnclosure(M, x)
    Me.taylor = taylor
    return Me, Mf


def test_panda_taylor_centred_form_holds_numpy_inverse_and_proves_more_cells(panda):
    # on 24 seeded cubes 1/64 of the box in every joint the Taylor form must
    # prove at least 4 cells more than the first-order centred form (the
    # bench's probe at N = 64: 83 % against 47 % of 128 cells; they are
    # different tests, so neither set need contain the other), and every
    # proved enclosure must hold numpy's inverse of CasADi's float M at 8
    # seeded points of its cell (1e-10 relative to the largest entry:
    # cond(M) < 1e4, so the float reference is good to ~1e-12)
    Me, Mf = panda
    rng = np.random.default_rng(2)
    w = (PANDA_HI - PANDA_LO) / 64
    lo = PANDA_LO + (PANDA_HI - PANDA_LO - w) * rng.random((24, 6))
    hi = lo + w
    _, dM, c, d = Me.on_cells(lo, hi)
    m_old = centred_inverse(Me.at_points(c), dM, d)[1]
    Mt, Jt, qt = Me.taylor_centre(c, d)
    (Ylo, Yhi), m_new, _ = centred_inverse(Mt, Jt, d, qt)
    assert np.count_nonzero(m_new > 0) >= np.count_nonzero(m_old > 0) + 4
    for j in np.flatnonzero(m_new > 0):
        S = lo[j] + (hi[j] - lo[j]) * rng.random((8, 6))
        Y = np.linalg.inv(np.asarray(Mf.map(8)(S.T)).T.reshape(8, 7, 7))
        tol = 1e-10 * np.max(np.abs(Y))
        assert np.all(Ylo[j] - tol <= Y) and np.all(Y <= Yhi[j] + tol)


def test_taylor_centred_form_never_proves_a_singular_cell():
    # M(u) = [[1, cos u], [cos u, 1]] is singular at u = 0: no cell containing
    # 0 may be proved (a planted violation), while a cell away from it is and
    # holds the closed-form inverse [[1, -c], [-c, 1]] / (1 - c^2) at 100
    # seeded points (1e-9 relative to its largest entry)
    u = ca.SX.sym("u", 1)
    M = ca.vertcat(ca.horzcat(1.0, ca.cos(u)), ca.horzcat(ca.cos(u), 1.0))
    Me = MatrixEnclosure(M, u)
    lo = np.array([[-0.2], [-1e-3], [1.0], [-1e-6]])
    hi = np.array([[0.2], [0.0], [1.1], [1e-6]])
    c = 0.5 * (lo + hi)
    d = (lo - c, hi - c)  # exact here: the ends and centres are small dyadics or rounding-free
    Mt, Jt, qt = Me.taylor_centre(c, d)
    (Ylo, Yhi), m, _ = centred_inverse(Mt, Jt, d, qt)
    assert not np.any(m[[0, 1, 3]] > 0) and np.all(np.isinf(Ylo[[0, 1, 3]]))
    assert m[2] > 0
    for us in 1.0 + 0.1 * np.random.default_rng(3).random(100):
        cu = np.cos(us)
        Y = np.array([[1.0, -cu], [-cu, 1.0]]) / (1 - cu * cu)
        tol = 1e-9 * np.max(np.abs(Y))
        assert np.all(Ylo[2] - tol <= Y) and np.all(Y <= Yhi[2] + tol)


def test_taylor_centred_form_holds_the_inverse_where_the_quadratic_term_dominates():
    # M(u) = [[2 + cos u, 1/2], [1/2, 1]] on cells centred where dM/du = -sin u
    # vanishes (u = 0, pi): the change of M^-1 over the cell is then all second
    # order, so the enclosure must carry the Hessian term itself (not only in
    # its remainder). Reference: the closed-form 2 x 2 inverse at 200 seeded
    # points per cell (1e-12 relative to its largest entry, far below the
    # change, about 1e-3 of it on these cells)
    u = ca.SX.sym("u", 1)
    M = ca.vertcat(ca.horzcat(2 + ca.cos(u), 0.5), ca.horzcat(0.5, 1.0))
    Me = MatrixEnclosure(M, u)
    lo = np.array([[-0.125], [np.pi - 0.125], [0.5]])
    hi = np.array([[0.125], [np.pi + 0.125], [0.75]])
    c = 0.5 * (lo + hi)
    d = (lo - c, hi - c)  # exact: Sterbenz (the ends within a factor 2 of the centre) or the centre 0
    Mt, Jt, qt = Me.taylor_centre(c, d)
    (Ylo, Yhi), m, _ = centred_inverse(Mt, Jt, d, qt)
    assert np.all(m > 0)
    rng = np.random.default_rng(4)
    for j in range(3):
        for us in lo[j, 0] + (hi[j, 0] - lo[j, 0]) * rng.random(200):
            a = 2 + np.cos(us)
            Y = np.array([[1.0, -0.5], [-0.5, a]]) / (a - 0.25)
            tol = 1e-12 * np.max(np.abs(Y))
            assert np.all(Ylo[j] - tol <= Y) and np.all(Y <= Yhi[j] + tol)


def test_fourier_remainder_is_the_lagrange_bound_of_an_angle_sum_and_half_the_monomials():
    # cos(u0 + u1), built as c0 c1 - s0 s1 (two monomials, one frequency): its
    # third-order remainder is the Lagrange bound of one frequency,
    # (r0 + r1)^3 / 6 (sup |cos'''| = 1 along the segment), within 1e-12
    # relative and never below it; the monomials' bound, two monomials each
    # with Omega = r0 + r1, is twice that (same tolerance)
    u = ca.SX.sym("u", 2)
    f = ca.cos(u[0]) * ca.cos(u[1]) - ca.sin(u[0]) * ca.sin(u[1])
    T = TaylorForms(trig_polynomials(ca.Function("f", [u], [f])))
    T.triples = []  # the third-order bounds (the fourth-order form: the test above)
    R = np.random.default_rng(5).uniform(0.0, 0.5, (30, 2))
    _, _, _, r3, _ = T.expand(np.zeros((30, 2)), R)
    ref = (R[:, 0] + R[:, 1]) ** 3 / 6
    assert np.all(r3[0] >= ref) and np.allclose(r3[0], ref, rtol=1e-12, atol=0)
    T.fourier = None  # the monomials' bound alone
    _, _, _, r3m, _ = T.expand(np.zeros((30, 2)), R)
    assert np.allclose(r3m[0], 2 * ref, rtol=1e-12, atol=0)


def test_panda_fourier_remainder_bounds_the_taylor_error_below_the_monomials_bound(panda):
    # on 12 seeded cubes 1/16 of the box: at 8 seeded points each, CasADi's
    # float M minus the second-order Taylor polynomial at the centre (its
    # point enclosures' midpoints) is within r3 (slack 1e-11: the float M's
    # and the midpoints' rounding, entries of order 1); r3 never exceeds the
    # monomials' bound and is below half of it on most entries (measured
    # median 0.40: the angle sums of the rotations cancel between monomials)
    Me, Mf = panda
    T = Me.taylor
    rng = np.random.default_rng(6)
    w = (PANDA_HI - PANDA_LO) / 16
    C = PANDA_LO + w / 2 + (PANDA_HI - PANDA_LO - w) * rng.random((12, 6))
    R = np.tile(w / 2, (12, 1))
    val, grad, hess, r3, _ = T.expand(C, R)
    fourier, T.fourier = T.fourier, None
    try:
        r3m = T.expand(C, R)[3]
    finally:
        T.fourier = fourier
    assert np.all(r3 <= r3m) and np.median(r3[r3m > 0] / r3m[r3m > 0]) < 0.5
    tri = Me.tri
    mid = [0.5 * (z[0] + z[1]) for z in (val, grad, hess)]
    for k in range(12):
        for d in R[k] * rng.uniform(-1, 1, (8, 6)):
            Mx = np.asarray(Mf(C[k] + d))
            taylor = mid[0][:, k] + d @ mid[1][:, :, k]
            for p, (t, u) in enumerate(T.pairs):
                taylor = taylor + mid[2][p, :, k] * d[t] * d[u] * (0.5 if t == u else 1.0)
            err = np.abs(np.array([Mx[i, j] for i, j in tri]) - taylor)
            assert np.all(err <= r3[:, k] + 1e-11)


def test_fourier_modes_fall_back_to_the_monomials_when_too_many(monkeypatch):
    # with the term limit at 1 no modes are built and r3 is the monomials'
    # bound exactly (the same floats)
    from dracon.verify.certify import trigpoly

    T, _ = small_forms()
    R = np.random.default_rng(7).uniform(0.0, 0.4, (10, 2))
    T.fourier = None
    r3m = T.expand(np.zeros((10, 2)), R)[3]
    monkeypatch.setattr(trigpoly.FourierModes, "MAX_TERMS", 1)
    T2, _ = small_forms()
    assert T2.fourier is None and np.array_equal(T2.expand(np.zeros((10, 2)), R)[3], r3m)
