"""The control law Function (design/law.py) against closed forms of (3-5), (3-6), (3-15)."""

import casadi as ca
import numpy as np
import pytest

from dracon.design.gains import ReferenceModel, joint_gains
from dracon.design.law import arm_law, arm_step, joint_law, joint_step
from dracon.errors import DesignError


@pytest.fixture(scope="module")
def gains():
    return joint_gains(0.001, ReferenceModel(-1.0, -2.0, 1.0), 2 * np.eye(2))


def _reference(g, rho, delta, alpha, q, dq, qm, dqm, r, w):
    """(3-5)/(3-6)/(3-15) written from docs/method.md s.4 with numpy."""
    e = np.array([qm - q, dqm - dq])
    s = np.array([0.0, g.beta]) @ g.P @ e
    psi = rho * s / max(abs(s), delta)
    u = g.K_x @ np.array([q, dq]) + g.K_b * r + psi + w
    return u, s, psi, alpha * s


def test_law_matches_closed_form(gains):
    # tolerance: 1e-12 relative to the output's scale (same operations, other order)
    rho, delta, alpha = 1000.0, 5.0, 2000.0
    f = joint_law(gains, rho, delta, alpha)
    rng = np.random.default_rng(1)
    for x in rng.uniform(-1e4, 1e4, (200, 6)):
        got = [float(v) for v in f(*x)]
        want = _reference(gains, rho, delta, alpha, *x)
        for a, b in zip(got, want):
            assert abs(a - b) <= 1e-12 * max(1.0, abs(b))


def test_boundary_layer_edges(gains):
    # exact: s = 0 gives psi = 0; |s| = delta gives psi = +-rho; far outside psi -> rho sign(s)
    rho, delta = 1000.0, 5.0
    f = joint_law(gains, rho, delta, 1.0)
    assert float(f(0, 0, 0, 0, 0, 0)[2]) == 0.0
    # s = beta P[1,1] e_dq: choose e_dq so that s = delta exactly (a power of two scale)
    e_dq = delta / (gains.beta * gains.P[1, 1])
    s = float(f(0, 0, 0, e_dq, 0, 0)[1])
    psi = float(f(0, 0, 0, e_dq, 0, 0)[2])
    assert psi == pytest.approx(rho * s / max(abs(s), delta), rel=0, abs=0)
    assert abs(abs(psi) - rho) <= 1e-12 * rho
    assert float(f(0, 0, 0, -1e9, 0, 0)[2]) == -rho


def test_psi_off_and_step(gains):
    # tolerance: exact (the step is w + h w_dot of the same Function)
    f = joint_law(gains, 1000.0, 5.0, 3.0)
    g = joint_law(gains, 1000.0, 5.0, 3.0, psi=False)
    x = [0.1, -0.2, 0.3, 0.4, 0.5, 0.6]
    u, s, psi, wd = (float(v) for v in f(*x))
    assert float(g(*x)[0]) == pytest.approx(u - psi, rel=1e-15)
    st = joint_step(f, 1e-3)
    assert float(st(*x)[3]) == x[5] + 1e-3 * wd
    assert float(joint_step(f, 1e-3, integral=False)(*x)[3]) == x[5]


def test_bad_parameters(gains):
    with pytest.raises(DesignError) as exc:
        joint_law(gains, float("nan"), 0.0, -1.0)
    text = str(exc.value)
    assert "rho" in text and "delta" in text and "alpha" in text
    with pytest.raises(DesignError, match="period"):
        joint_step(joint_law(gains, 1.0, 1.0, 1.0), 0.0)


def test_arm_law_is_decentralized(paper_design):
    # structural: output i of the arm law depends only on joint i's inputs
    r = paper_design  # api.design(case="yuan-book-1988"), shared (tests/conftest.py)
    for F in (arm_law(r), arm_step(r, 1e-3)):
        n = r.design.n
        for out in range(F.n_out()):
            for k in range(F.n_in()):
                sp = F.sparsity_jac(k, out)
                dense = np.array(ca.DM(sp, 1).full()) != 0
                assert not np.any(dense & ~np.eye(n, dtype=bool)), (F.name_out(out), F.name_in(k))
