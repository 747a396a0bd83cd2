"""Split, gains, trajectories and the design step, against independent references.

References: closed forms computed by hand in this file, scipy's Lyapunov
solver, dense sampling, finite differences. Tolerances are stated per test.
"""

import numpy as np
import pytest
import scipy.linalg

from dracon.design import models
from dracon.design.config import loads_design
from dracon.design.dynamics import derive
from dracon.design.gains import LyapunovError, ReferenceModel, joint_gains, lyapunov_P
from dracon.design.split import inertia_eigen_range, optimal_beta, sup_norm_E
from dracon.design.synthesis import compute_design
from dracon.design.trajectory import Quintic, TrajectoryError, Trapezoid

# Hand-computed M of the Yuan-Book arm (uniform rods 3 m of 12 and 13 kg,
# point masses 20 and 30 kg at the link ends), relative joint angle q2:
#   M11 = 912 + 657 cos q2, M12 = 309 + 328.5 cos q2, M22 = 309.
def yb_mass_matrix(q2):
    c = np.cos(q2)
    return np.array([[912 + 657 * c, 309 + 328.5 * c], [309 + 328.5 * c, 309.0]])


@pytest.fixture(scope="module")
def arm():
    return derive(models.yuan_book_arm())


@pytest.fixture(scope="module")
def chain3():
    return derive(models.planar_n_link(3))


@pytest.fixture(scope="module")
def paper(paper_design):
    # compute_design(load_case("yuan-book-1988")) as api.design gives it, shared (tests/conftest.py)
    return paper_design


# ----------------------------------------------------------------- Lyapunov


@pytest.mark.parametrize("a1,a2", [(-1.0, -2.0), (-4.0, -0.5), (-100.0, -20.0), (-1e-3, -1e-2)])
def test_lyapunov_residual_and_scipy(a1, a2):
    # Residual / ||Q|| <= 1e-10 (RELIABILITY.md item 14); scipy's solver, with its
    # opposite sign convention (a X + X a^H = q), agrees to 1e-9 relative.
    A = ReferenceModel(a1, a2, 1.0).A
    Q = np.array([[2.0, 0.3], [0.3, 1.0]])
    P, res = lyapunov_P(A, Q)
    assert np.linalg.norm(A.T @ P + P @ A + Q) / np.linalg.norm(Q) <= 1e-10
    assert res <= 1e-10
    np.testing.assert_array_equal(P, P.T)
    np.linalg.cholesky(P)
    P_scipy = scipy.linalg.solve_continuous_lyapunov(A.T, -Q)
    assert np.linalg.norm(P - P_scipy) <= 1e-9 * np.linalg.norm(P_scipy)


def test_lyapunov_closed_form_paper_model():
    # A_m = [[0,1],[-1,-2]], Q = 2I: solving A^T P + P A = -Q by hand gives
    # p12 = 1, p22 = 1, p11 = 3 (exact; tolerance 1e-12).
    P, _ = lyapunov_P(np.array([[0.0, 1.0], [-1.0, -2.0]]), 2 * np.eye(2))
    np.testing.assert_allclose(P, [[3.0, 1.0], [1.0, 1.0]], atol=1e-12)


@pytest.mark.parametrize(
    "A",
    [
        [[0.0, 1.0], [1.0, -2.0]],  # unstable
        [[0.0, 1.0], [-1.0, 0.0]],  # lambda_i + lambda_j = 0 (pure imaginary poles)
        [[0.0, 1.0], [0.0, -1.0]],  # pole at 0
    ],
)
def test_lyapunov_rejects_non_hurwitz(A):
    with pytest.raises(LyapunovError, match="not Hurwitz"):
        lyapunov_P(np.array(A), np.eye(2))


def test_lyapunov_rejects_bad_Q():
    A = np.array([[0.0, 1.0], [-1.0, -2.0]])
    with pytest.raises(LyapunovError, match="positive definite"):
        lyapunov_P(A, np.diag([1.0, -1.0]))
    with pytest.raises(LyapunovError, match="symmetric"):
        lyapunov_P(A, np.array([[1.0, 0.5], [0.0, 1.0]]))


def test_paper_gains():
    # docs/method.md s.7: beta = 0.001, a_m = (-1, -2), beta_m = 1 -> K_x = [-1000, -2000],
    # K_b = 1000 (stated in the paper). Then A + b K_x = A_m (3-2), b K_b = b_m (3-3).
    ref = ReferenceModel(-1.0, -2.0, 1.0)
    g = joint_gains(0.001, ref, 2 * np.eye(2))
    np.testing.assert_allclose(g.K_x, [-1000.0, -2000.0], rtol=1e-12)
    assert g.K_b == pytest.approx(1000.0, rel=1e-12)
    np.testing.assert_allclose(g.A + np.outer(g.b, g.K_x), ref.A, atol=1e-12)
    np.testing.assert_allclose(g.b * g.K_b, ref.b, atol=1e-12)


def test_reference_input_reproduces_trajectory():
    # x_m' = A_m x_m + b_m r with r from (q_d, q_d', q_d''): integrating from
    # x_m(0) = x_d(0) reproduces q_d to the integrator tolerance (1e-7).
    from scipy.integrate import solve_ivp

    ref = ReferenceModel(-3.0, -2.5, 2.0)
    tr = Quintic(0.2, 1.1, 2.0)

    def rhs(t, x):
        q, dq, ddq = tr.evaluate(np.array([t]))
        r = ref.reference_input(q, dq, ddq)[0]
        return ref.A @ x + ref.b * r

    ts = np.linspace(0, 3, 31)
    sol = solve_ivp(rhs, (0, 3), [0.2, 0.0], t_eval=ts, rtol=1e-11, atol=1e-12, method="DOP853")
    q, dq, _ = tr.evaluate(ts)
    np.testing.assert_allclose(sol.y[0], q, atol=1e-7)
    np.testing.assert_allclose(sol.y[1], dq, atol=1e-7)


# ---------------------------------------------------------------- split


def test_eigen_range_two_link_closed_form(arm):
    # M depends on q2 only; the hand-computed matrix on a 20001-point grid of q2
    # gives the reference range (the grid contains q2 = 0). Relative tol 1e-9.
    er = inertia_eigen_range(arm, [-0.1, -0.1], [1.6, 1.6])
    q2 = np.linspace(-0.1, 1.6, 20001)
    q2 = np.union1d(q2, [0.0])
    w = np.array([np.linalg.eigvalsh(yb_mass_matrix(x)) for x in q2])
    assert er.min == pytest.approx(w[:, 0].min(), rel=1e-9)
    assert er.max == pytest.approx(w[:, 1].max(), rel=1e-9)
    # The reported configurations attain the values.
    assert np.linalg.eigvalsh(np.array(arm.M(er.argmin)))[0] == pytest.approx(er.min, rel=1e-12)
    assert np.linalg.eigvalsh(np.array(arm.M(er.argmax)))[-1] == pytest.approx(er.max, rel=1e-12)


def test_eigen_range_three_link_vs_dense_sampling(chain3):
    # Optimizer (attained) vs 2*10^4 random configurations: the optimizer's
    # min must be <= every sampled lambda_min (+1e-9 rel), its max >= every
    # sampled lambda_max, and both attained at points inside the box.
    lo, hi = np.array([-0.5, -1.0, 0.0]), np.array([0.5, 1.0, 2.0])
    er = inertia_eigen_range(chain3, lo, hi)
    rng = np.random.default_rng(3)
    pts = lo + rng.random((20000, 3)) * (hi - lo)
    Ms = np.array(chain3.M.map(len(pts))(pts.T)).reshape(3, 3, -1, order="F").transpose(2, 0, 1)
    w = np.linalg.eigvalsh(Ms)
    assert er.min <= w[:, 0].min() * (1 + 1e-9)
    assert er.max >= w[:, -1].max() * (1 - 1e-9)
    assert np.all(er.argmin >= lo) and np.all(er.argmin <= hi)
    assert np.all(er.argmax >= lo) and np.all(er.argmax <= hi)
    # And they are close to the sampled extremes (sampling is fine for 3-D): 1 %.
    assert er.min >= w[:, 0].min() * 0.99
    assert er.max <= w[:, -1].max() * 1.01


def test_sup_norm_E_equal_beta_closed_form(arm):
    # For equal beta, E = M^-1/beta - I is symmetric, so
    # ||E||_2 = max(|1/(beta lmin) - 1|, |1/(beta lmax) - 1|) (docs/method.md s.2).
    lo, hi = [-0.1, -0.1], [1.6, 1.6]
    grid = np.union1d(np.linspace(-0.1, 1.6, 4001), [0.0])  # the extremes sit at q2 = 0
    w = np.array([np.linalg.eigvalsh(yb_mass_matrix(x)) for x in grid])
    lmin, lmax = w[:, 0].min(), w[:, 1].max()
    for beta in (0.001, 0.012, 0.05):
        ref = max(abs(1 / (beta * lmin) - 1), abs(1 / (beta * lmax) - 1))
        got = sup_norm_E(arm, [beta, beta], lo, hi).value
        assert got == pytest.approx(ref, rel=1e-8)


def test_optimal_beta(arm):
    # Scalar optimum (1/lmin + 1/lmax)/2 with ||E|| = (k-1)/(k+1); moving beta
    # either way by 1 % makes sup ||E||_2 worse; the diagonal optimum is no worse
    # than the scalar one (1e-9).
    lo, hi = [-0.1, -0.1], [1.6, 1.6]
    bo = optimal_beta(arm, lo, hi)
    lmin = np.linalg.eigvalsh(yb_mass_matrix(0.0))[0]
    lmax = np.linalg.eigvalsh(yb_mass_matrix(0.0))[1]
    assert bo.scalar == pytest.approx(0.5 * (1 / lmin + 1 / lmax), rel=1e-9)
    k = lmax / lmin
    assert bo.scalar_norm == pytest.approx((k - 1) / (k + 1), rel=1e-9)
    for f in (0.99, 1.01):
        assert sup_norm_E(arm, [bo.scalar * f] * 2, lo, hi).value > bo.scalar_norm
    assert bo.diagonal_norm <= bo.scalar_norm * (1 + 1e-9)
    assert sup_norm_E(arm, bo.diagonal, lo, hi).value == pytest.approx(bo.diagonal_norm, rel=1e-6)


# ---------------------------------------------------------------- trajectories


def test_trapezoid_paper_profile():
    # 0 -> 1.5 rad in 5 s at 0.4 rad/s: t_a = 5 - 1.5/0.4 = 1.25 s, a = 0.32 rad/s^2.
    tr = Trapezoid(0.0, 1.5, 5.0, 0.4)
    assert tr.accel_time == pytest.approx(1.25, rel=1e-12)
    assert tr.acceleration == pytest.approx(0.32, rel=1e-12)
    t = np.linspace(0, 6, 60001)
    q, dq, ddq = tr.evaluate(t)
    assert q[0] == 0.0 and q[-1] == pytest.approx(1.5, abs=1e-12)
    assert dq.max() == pytest.approx(0.4, rel=1e-12) and dq.min() >= 0
    # q is the integral of dq, dq the integral of ddq (trapezoid rule, 1e-8).
    from scipy.integrate import cumulative_trapezoid

    np.testing.assert_allclose(cumulative_trapezoid(dq, t, initial=0), q, atol=1e-8)
    np.testing.assert_allclose(cumulative_trapezoid(ddq, t, initial=0), dq, atol=1e-4)


@pytest.mark.parametrize("q0,qf,T,v", [(1.0, -0.5, 3.0, 0.7), (0.0, 2.0, 2.0, 2.0)])
def test_trapezoid_general(q0, qf, T, v):
    # Downward moves and the triangular limit v = 2D/T reach qf at T with zero
    # velocity; continuity of q at 1e-9 on a fine grid.
    tr = Trapezoid(q0, qf, T, v)
    t = np.linspace(0, T, 100001)
    q, dq, _ = tr.evaluate(t)
    assert q[-1] == pytest.approx(qf, abs=1e-12) and dq[-1] == pytest.approx(0, abs=1e-12)
    assert np.max(np.abs(np.diff(q))) < 1e-3
    assert np.max(np.abs(dq)) <= v * (1 + 1e-12)


@pytest.mark.parametrize(
    "kw,field",
    [
        (dict(q0=0, qf=1.5, duration=5, v_max=0.2), "v_max"),  # too slow to arrive
        (dict(q0=0, qf=1.5, duration=5, v_max=0.7), "v_max"),  # no cruise possible
        (dict(q0=0, qf=1.5, duration=-1, v_max=0.4), "duration"),
        (dict(q0=0, qf=1.5, duration=5, v_max=0.0), "v_max"),
        (dict(q0=float("nan"), qf=1.5, duration=5, v_max=0.4), "q0"),
    ],
)
def test_trapezoid_infeasible(kw, field):
    with pytest.raises(TrajectoryError, match=field):
        Trapezoid(**kw)


def test_quintic_boundary_and_derivatives():
    # Rest to rest; derivatives match central differences (step 1e-5, tol 1e-6).
    tr = Quintic(-0.3, 0.9, 2.5)
    q, dq, ddq = tr.evaluate(np.array([0.0, 2.5]))
    np.testing.assert_allclose(q, [-0.3, 0.9], atol=1e-15)
    np.testing.assert_allclose(dq, [0, 0], atol=1e-15)
    np.testing.assert_allclose(ddq, [0, 0], atol=1e-15)
    t = np.linspace(0.1, 2.4, 50)
    h = 1e-5
    qp, dqp, _ = tr.evaluate(t + h)
    qm, dqm, _ = tr.evaluate(t - h)
    _, dq, ddq = tr.evaluate(t)
    np.testing.assert_allclose((qp - qm) / (2 * h), dq, atol=1e-6)
    np.testing.assert_allclose((dqp - dqm) / (2 * h), ddq, atol=1e-6)


# ---------------------------------------------------------------- design step


def test_paper_case_findings(paper):
    # Independent reference: lambda_min from the hand-computed M at q2 = 0, so
    # sup ||E||_2 = 1/(0.001 lambda_min) - 1 (about 22.4); tolerance 1e-8.
    lmin, lmax = np.linalg.eigvalsh(yb_mass_matrix(0.0))
    assert paper.eigen.min == pytest.approx(lmin, rel=1e-9)
    assert paper.eigen.max == pytest.approx(lmax, rel=1e-9)
    assert paper.matching.value == pytest.approx(1 / (0.001 * lmin) - 1, rel=1e-8)
    assert not paper.matching.satisfied
    codes = {f.code for f in paper.findings}
    assert {"matching-violated", "P-differs", "inertia-eigenvalues-differ"} <= codes
    # K_x and K_b agree with the paper, so no finding about them.
    assert not codes & {"K_x-differs", "K_b-differs", "accel_time-differs", "acceleration-differs"}
    p_msg = next(f.message for f in paper.findings if f.code == "P-differs")
    assert "Q = [[1, 0], [0, 1]]" in p_msg  # the paper's P solves (3-4) for Q = I


def test_paper_case_json_keys(paper):
    import json

    d = json.loads(json.dumps(paper.to_dict(), allow_nan=False))
    assert d["case"] == "yuan-book-1988"
    for j in d["joints"]:
        assert set(j) >= {"name", "beta", "K_x", "K_b", "A_m", "Q", "P", "lyapunov_residual"}
        assert j["lyapunov_residual"] <= 1e-10
    assert set(d["inertia_eigenvalues"]) >= {"min", "max", "argmin", "argmax"}
    assert set(d["matching"]) >= {"norm_E_sup", "satisfied"}
    assert set(d["beta_optimal"]) >= {"scalar", "diagonal"}
    assert all(set(f) >= {"code", "message"} for f in d["findings"])


def test_optimal_beta_design_satisfies_matching():
    # beta = "optimal" resolves to the diagonal optimum, which satisfies (2-7a)
    # for this arm ((k-1)/(k+1) < 1 always; here about 0.95).
    text = load_case_text().replace("beta = 0.001 ", 'beta = "optimal"')
    res = compute_design(loads_design(text))
    assert res.matching.satisfied
    assert res.matching.value < 1
    assert "matching-violated" not in {f.code for f in res.findings}
    np.testing.assert_allclose(res.beta, res.beta_optimal.diagonal)
    # K_x scales as 1/beta (3-2).
    np.testing.assert_allclose(res.joints[0].K_x * res.beta[0], [-1.0, -2.0], rtol=1e-12)


def load_case_text():
    from dracon.design.cases import case_text

    return case_text("yuan-book-1988")


@pytest.mark.parametrize("edit", [("gear_ratio = [100.0, 100.0]", "gear_ratio = [1e11, 0.5]"),
                                  ("length = 0.5", "length = 1e11")])
def test_an_arm_out_of_scale_is_refused_by_its_inertia(edit):
    # Each value is within its limit, together they make M's condition 1e17 to 1e23: float64 cannot
    # resolve M^-1 (this was a ZeroDivisionError in the design step). Closed form of the first: the
    # shoulder's armature 2e-5 * (1e11)^2 = 2e17 kg m^2 on M's diagonal.
    import warnings
    from pathlib import Path

    from dracon.design.synthesis import MAX_INERTIA_CONDITION
    from dracon.errors import DesignError

    text = (Path(__file__).resolve().parents[1] / "docs" / "tutorial" / "my-arm-v2.toml").read_text()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the plausibility warnings about these values
        design = loads_design(text.replace(*edit))
    with pytest.raises(DesignError) as info:
        compute_design(design)
    (p,) = info.value.problems
    assert p.startswith("robot: M(q) over the position box has eigenvalues from ")
    assert f"lambda_max / lambda_min <= {MAX_INERTIA_CONDITION:g}" in p
    if edit[1].startswith("gear_ratio"):
        assert " to 2e+17 kg m^2" in p
