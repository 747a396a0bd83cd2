"""Motor armature and joint friction (design.robot.Drive, issue 10).

References are independent of the code under test: the armature J_m G^2
computed here from the published numbers, closed-form friction, numpy
solves for fd and D, finite differences of the energy for the power
balance, an integrated energy budget, Weyl's inequality for the eigenvalues.
Each tolerance is stated at its assert; every RNG is seeded.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dracon.design import models
from dracon.design.config import loads_design
from dracon.design.dynamics import derive, derive_sympy
from dracon.design.robot import Drive
from dracon.design.synthesis import compute_design
from dracon.errors import DesignError
from dracon.verify.operating import quantities

# Corke, Robotics Toolbox for MATLAB, models/mdl_puma560akb.m: L(i).Jm, L(i).G.
CORKE_JM = [291e-6, 409e-6, 299e-6, 35e-6, 35e-6, 35e-6]
CORKE_G = [-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686]

DRIVES = [Drive(0.4, 0.3, 0.0), Drive(0.0, 0.0, 0.7), Drive.from_motor(2e-4, 40.0, 0.05, 0.2)]


def chain3():
    return models.planar_n_link(3).with_drives(DRIVES)


def f_ref(dq):
    """Closed-form friction of DRIVES."""
    b = np.array([0.3, 0.0, 0.05])
    fc = np.array([0.0, 0.7, 0.2])
    return b * dq + fc * np.sign(dq)


def test_puma_armature_is_jm_g_squared():
    chain = models.puma560()
    # J_m G^2 from the published values: exact up to one rounding (1e-14 relative)
    expected = np.array(CORKE_JM) * np.array(CORKE_G) ** 2
    np.testing.assert_allclose(chain.armature, expected, rtol=1e-14)
    np.testing.assert_allclose(models.puma560_nomotor().armature, 0.0, atol=0)
    assert not chain.has_friction  # the source gives no friction


def test_armature_is_the_diagonal_difference():
    with_m, without = derive(models.puma560()), derive(models.puma560_nomotor())
    rng = np.random.default_rng(3)
    for q in rng.uniform(-np.pi, np.pi, (20, 6)):
        diff = np.array(with_m.M(q)) - np.array(without.M(q))
        # M_motor - M = diag(J_m G^2): 1e-12 absolute (entries are O(1))
        np.testing.assert_allclose(diff, np.diag(models.puma560().armature), atol=1e-12)
        # Weyl: lambda_min(M + A) >= lambda_min(M) + min(A)  (1e-12 slack)
        lo_with = np.linalg.eigvalsh(np.array(with_m.M(q)))[0]
        lo_without = np.linalg.eigvalsh(np.array(without.M(q)))[0]
        assert lo_with >= lo_without + models.puma560().armature.min() - 1e-12


def test_sympy_face_carries_the_armature():
    chain = models.planar_n_link(2).with_drives([Drive(0.4), Drive.from_motor(1e-4, 50.0)])
    s = derive_sympy(chain)
    d = derive(chain)
    q = [0.3, -1.1]
    Ms = np.array(s.M.subs({s.q[0]: q[0], s.q[1]: q[1]}).evalf(), float)
    # sympy vs CasADi of the same Lagrangian: 1e-12 relative
    np.testing.assert_allclose(Ms, np.array(d.M(q)), rtol=1e-12)


def test_friction_closed_form_and_zero_velocity():
    d = derive(chain3())
    for dq in ([1.0, -2.0, 0.5], [-0.3, 0.2, -4.0]):
        # B dq + F_c sign(dq): exact up to one rounding (1e-15 absolute)
        np.testing.assert_allclose(np.array(d.friction(dq)).ravel(), f_ref(np.array(dq)), atol=1e-15)
    # sign(0) = 0: no friction torque at rest (sliding law, no stiction)
    np.testing.assert_array_equal(np.array(d.friction([0.0, 0.0, 0.0])).ravel(), 0.0)


def test_fd_and_D_include_friction():
    d = derive(chain3())
    beta = np.array([0.5, 1.5, 3.0])
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 3)
        dq = rng.normal(size=3)
        tau = rng.normal(size=3)
        M = np.array(d.M(q))
        load = np.array(d.c(q, dq)).ravel() + np.array(d.g(q)).ravel() + f_ref(dq)
        # M q'' + c + g + f = tau, numpy solve: 1e-10 relative
        ddq = np.linalg.solve(M, tau - load)
        np.testing.assert_allclose(np.array(d.fd(q, dq, tau)).ravel(), ddq, rtol=1e-10, atol=1e-12)
        # D = -beta^-1 M^-1 (c + g + f) (docs/method.md s.2): 1e-10 relative
        D = -np.linalg.solve(M, load) / beta
        np.testing.assert_allclose(np.array(d.D(q, dq, beta)).ravel(), D, rtol=1e-10, atol=1e-12)


def test_power_balance_pointwise():
    # dE/dt = dq^T (tau - f) along the flow; central differences of E(q, dq)
    # with step h along (dq, ddq).
    d = derive(chain3())
    rng = np.random.default_rng(5)
    h = 1e-6
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 3)
        dq = rng.normal(size=3) + 0.5 * np.sign(rng.normal(size=3))  # away from dq = 0
        tau = rng.normal(size=3)
        ddq = np.array(d.fd(q, dq, tau)).ravel()

        def energy(s):
            T, V = d.energy(q + s * dq, dq + s * ddq)
            return float(T) + float(V)

        dE = (energy(h) - energy(-h)) / (2 * h)
        power = float(dq @ (tau - f_ref(dq)))
        # central difference O(h^2) plus round-off ~ |E| eps / h: 1e-6 relative to the power scale
        scale = abs(power) + float(np.abs(dq) @ np.abs(tau)) + 1.0
        assert abs(dE - power) <= 1e-6 * scale


def test_energy_budget_integrated():
    # Unforced 2-link with viscous friction only (smooth right-hand side):
    # E(t) + int_0^t dq^T f dt = E(0).
    chain = models.planar_n_link(2).with_drives([Drive(0.2, 0.4), Drive(0.1, 0.3)])
    d = derive(chain)
    b = np.array([0.4, 0.3])

    def rhs(_t, x):
        q, dq = x[:2], x[2:4]
        ddq = np.array(d.fd(q, dq, [0.0, 0.0])).ravel()
        return np.r_[dq, ddq, dq @ (b * dq)]

    sol = solve_ivp(rhs, (0.0, 3.0), [0.3, -0.5, 1.0, -1.5, 0.0], rtol=1e-11, atol=1e-12)
    E = [float(sum(d.energy(x[:2], x[2:4]))) for x in sol.y.T]
    budget = np.array(E) + sol.y[4]
    # conserved within the integrator's tolerance: 1e-7 relative to the initial kinetic energy
    T0 = float(d.energy(sol.y[:2, 0], sol.y[2:4, 0])[0])
    assert np.abs(budget - budget[0]).max() <= 1e-7 * T0
    assert E[-1] < E[0] - 0.1 * T0  # and energy really was dissipated


_FRICTION_DESIGN = """
name = "fric2"
beta = [0.5, 2.0]
[robot]
name = "fric2"
kind = "planar"
viscous = [0.3, 0.1]
coulomb = [0.5, 0.2]
armature = [0.2, 0.1]
links = [
  {{ name = "a", length = 1.0, mass = 1.0, com = 0.5, inertia = 0.08 }},
  {{ name = "b", length = 1.0, mass = 1.0, com = 0.5, inertia = 0.08 }},
]
[defaults]
reference = {{ a1 = -4.0, a2 = -4.0, beta_m = 4.0 }}
Q = [[1.0, 0.0], [0.0, 1.0]]
rho = 50.0
delta = 0.05
alpha = 10.0
position = [-0.2, 1.2]
velocity = [-1.2, 1.2]
trajectory = {{ kind = "quintic", q0 = 0.0, qf = 1.0, duration = 2.0 }}
[[joints]]
[[joints]]
{extra}
"""


@pytest.fixture(scope="module")
def fric2():
    """The design step of _FRICTION_DESIGN, shared by the tests that read it."""
    return compute_design(loads_design(_FRICTION_DESIGN.format(extra="")))


def test_design_file_drives_and_verifier_quantities_keep_friction(fric2):
    design = loads_design(_FRICTION_DESIGN.format(extra=""))
    assert design.robot.has_friction
    np.testing.assert_array_equal(design.robot.armature, [0.2, 0.1])
    result = fric2
    np.testing.assert_array_equal(result.design.robot.armature, [0.2, 0.1])
    qs = quantities(result)
    Dq = ca.Function("D", [qs.X], [qs.D])
    rng = np.random.default_rng(6)
    for _ in range(5):
        q = rng.uniform(-0.2, 1.2, 2)
        dq = rng.uniform(-1.2, 1.2, 2)
        x = np.r_[q, dq, 0.0, 0.0]
        M = np.array(result.dynamics.M(q))
        load = (np.array(result.dynamics.c(q, dq)).ravel() + np.array(result.dynamics.g(q)).ravel()
                + np.array([0.3, 0.1]) * dq + np.array([0.5, 0.2]) * np.sign(dq))
        # the verifier's D carries friction: numpy reference, 1e-10 relative
        np.testing.assert_allclose(np.array(Dq(x)).ravel(), -np.linalg.solve(M, load) / result.beta,
                                   rtol=1e-10, atol=1e-12)


def test_unknown_robot_key():
    with pytest.raises(DesignError) as e:
        loads_design(_FRICTION_DESIGN.format(extra="").replace('viscous = [0.3, 0.1]', 'viscos = [0.3, 0.1]'))
    assert any("robot.viscos" in p and "unknown key" in p for p in e.value.problems)


@pytest.mark.parametrize("line,where,what", [
    ('armature = [0.2, 0.1]\nrotor_inertia = [1e-4, 1e-4]\ngear_ratio = [10.0, 10.0]', "robot.armature", "not both"),
    ('armature = [0.2]', "robot.armature", "2 entries"),
    ('armature = [0.2, -0.1]', "robot.armature[1]", ">= 0"),
    ('rotor_inertia = [1e-4, 1e-4]', "robot.gear_ratio", "go together"),
    ('rotor_inertia = [1e-4, 1e-4]\ngear_ratio = [10.0, 0.0]', "robot.gear_ratio[1]", "nonzero"),
    ('armature = [0.2, nan]', "robot.armature[1]", "finite"),
])
def test_drive_key_errors(line, where, what):
    text = _FRICTION_DESIGN.format(extra="").replace("armature = [0.2, 0.1]", line)
    with pytest.raises(DesignError) as e:
        loads_design(text)
    assert any(p.startswith(where) and what in p for p in e.value.problems), e.value.problems


def test_rotor_inertia_and_gear_ratio_give_the_armature():
    text = _FRICTION_DESIGN.format(extra="").replace(
        "armature = [0.2, 0.1]", "rotor_inertia = [1e-4, 2e-4]\ngear_ratio = [-50.0, 20.0]")
    chain = loads_design(text).robot
    # J_m G^2 = 0.25 and 0.08, exact up to rounding (1e-15 relative)
    np.testing.assert_allclose(chain.armature, [0.25, 0.08], rtol=1e-15)


def test_compact_path_carries_the_armature():
    # Armature without friction: n = 2 takes the compact (trigsimp-ed) path,
    # whose M comes from the sympy face; E must include the rotors.
    text = (_FRICTION_DESIGN.format(extra="")
            .replace("viscous = [0.3, 0.1]\n", "").replace("coulomb = [0.5, 0.2]\n", ""))
    result = compute_design(loads_design(text))
    assert not result.dynamics.has_friction
    qs = quantities(result)
    E = ca.Function("E", [qs.X], [qs.E])
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = rng.uniform(-0.2, 1.2, 2)
        M = np.array(result.dynamics.M(q))
        # reference: M with the armature added by hand to the rigid-body M
        M_rigid = np.array(derive(models.planar_n_link(2)).M(q))
        # the design's links differ from planar_n_link only in the stated inertia 0.08 vs 1/12
        M_ref = M_rigid + np.diag([0.2, 0.1]) + (0.08 - 1 / 12) * np.array([[2.0, 1.0], [1.0, 1.0]])
        np.testing.assert_allclose(M, M_ref, rtol=1e-12)  # 1e-12 relative
        # E = beta^-1 M^-1 - I from the compact path: 1e-9 relative (its stated agreement)
        E_ref = np.linalg.inv(M_ref) / result.beta[:, None] - np.eye(2)
        np.testing.assert_allclose(np.array(E(np.r_[q, 0.0, 0.0, 0.0, 0.0])), E_ref, rtol=1e-9, atol=1e-12)


def test_certified_bound_on_D_covers_friction(fric2):
    # The certified upper bound on sup |D_i| (verify) must cover the
    # frictional D sampled here with a numpy reference: friction is not
    # ignored by the certified path. (A design file's way to api.verify: tests/test_api.py.)
    from dracon import api

    res = api.verify(fric2, budget=10.0)
    assert any("D includes joint friction" in nt for nt in res.notes)
    dyn = derive(loads_design(_FRICTION_DESIGN.format(extra="")).robot)
    beta = np.array([0.5, 2.0])
    rng = np.random.default_rng(8)
    Q = rng.uniform(-0.2, 1.2, (400, 2))
    DQ = rng.uniform(-1.2, 1.2, (400, 2))
    sampled = np.zeros(2)
    for q, dq in zip(Q, DQ):
        M = np.array(dyn.M(q))
        load = (np.array(dyn.c(q, dq)).ravel() + np.array(dyn.g(q)).ravel()
                + np.array([0.3, 0.1]) * dq + np.array([0.5, 0.2]) * np.sign(dq))
        sampled = np.maximum(sampled, np.abs(np.linalg.solve(M, load) / beta))
    for i in range(2):
        b = res.bounds[f"d[{i}]"]
        # an enclosure contains every sampled value (no tolerance: outward rounding)
        assert b.upper >= sampled[i]


def test_puma_case_design_lambda_min_respects_the_motors(puma_design):
    # The design step's attained lambda_min(M) over the box is >= the true
    # infimum >= min_i J_m G^2 (Weyl, M_rigid > 0): 0.1811 kg m^2 here,
    # against 3.9e-5 for the arm without motors (README).
    # api.design(case="puma560"), shared (tests/conftest.py).
    r = puma_design
    assert r.eigen.min >= models.puma560().armature.min()
    assert r.matching.satisfied
