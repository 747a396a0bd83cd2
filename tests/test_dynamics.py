"""Tests of dracon.design.dynamics (docs/method.md s.1; RELIABILITY.md items 15-17).

Every numeric check compares with a reference built here independently of the
code under test (closed forms, numpy forward kinematics, finite differences
of M, the sympy face), never with a second output of the same code path
unless the test is explicitly an internal-consistency identity (fd vs M, c, g).
Each tolerance is stated next to its assert. Every RNG is
``np.random.default_rng(seed)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from dracon.design import models
from dracon.design.dynamics import derive, derive_sympy
from dracon.design.robot import (
    DHLink,
    PlanarLink,
    PointMass,
    dh_chain,
    planar_chain,
    rot_x,
)

G0 = 9.81

MODEL_FACTORIES = {
    "pendulum": models.pendulum,
    "yuan_book_arm": models.yuan_book_arm,
    "planar_3_link": lambda: models.planar_n_link(3),
    "puma560": models.puma560,
    "spatial_7dof": models.spatial_7dof,
}
MODEL_NAMES = list(MODEL_FACTORIES)

_DERIVED = {}


def dyn(name):
    """Derived CasADi model, cached per module run (derivation is pure)."""
    if name not in _DERIVED:
        _DERIVED[name] = derive(MODEL_FACTORIES[name]())
    return _DERIVED[name]


def ev(f, *args):
    """Evaluate a casadi.Function with numpy inputs; numpy output(s)."""
    out = f(*[np.asarray(a, dtype=float) for a in args])
    if isinstance(out, tuple):
        return tuple(np.array(o.full()) for o in out)
    return np.array(out.full())


def M_(d, q):
    return ev(d.M, q)


def C_(d, q, dq):
    return ev(d.C, q, dq)


def c_(d, q, dq):
    return ev(d.c, q, dq).ravel()


def g_(d, q):
    return ev(d.g, q).ravel()


def rel_err(a, b):
    """max |a - b| / max |b| (both as arrays)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.max(np.abs(b))
    return np.max(np.abs(a - b)) / (scale if scale > 0 else 1.0)


def random_states(rng, n, count):
    q = rng.uniform(-math.pi, math.pi, size=(count, n))
    dq = rng.normal(size=(count, n))
    return q, dq


# --------------------------------------------------------------------------
# Independent numpy reference: forward kinematics and the composite-body
# (Jacobian) inertia matrix M = sum_b m_b Jv^T Jv + Jw^T R I R^T Jw.
# --------------------------------------------------------------------------


def axis_rot4(axis, angle):
    """4x4 rotation about a unit axis, via scipy's rotation vector (not the
    Rodrigues code in dynamics.py)."""
    t = np.eye(4)
    t[:3, :3] = Rotation.from_rotvec(np.asarray(axis, float) * angle).as_matrix()
    return t


def ref_kinematics(chain, q):
    """For each body: (R_b, p_com_b, z_j list, o_j list) in the base frame."""
    pose = np.eye(4)
    zs, os_ = [], []
    out = []
    for k, j in enumerate(chain.joints):
        pose = pose @ j.origin
        zs.append(pose[:3, :3] @ j.axis)  # joint axis in base frame
        os_.append(pose[:3, 3].copy())  # a point on the joint axis
        pose = pose @ axis_rot4(j.axis, q[k] + j.offset) @ j.post
        R = pose[:3, :3].copy()
        p = R @ j.body.com + pose[:3, 3]
        out.append((R, p, list(zs), list(os_)))
    return out


def ref_jacobians(chain, q):
    """Per body: (mass, R, inertia, p_com, Jv (3,n), Jw (3,n))."""
    n = chain.n
    res = []
    for b, (R, p, zs, os_) in enumerate(ref_kinematics(chain, q)):
        Jv = np.zeros((3, n))
        Jw = np.zeros((3, n))
        for j in range(b + 1):
            Jv[:, j] = np.cross(zs[j], p - os_[j])
            Jw[:, j] = zs[j]
        body = chain.joints[b].body
        res.append((body.mass, R, np.asarray(body.inertia), p, Jv, Jw))
    return res


def ref_M(chain, q):
    n = chain.n
    # Rotors: armature J_m G^2 on the diagonal (Drive's model; 0 without motors).
    M = np.diag(chain.armature).astype(float)
    for m, R, I, _p, Jv, Jw in ref_jacobians(chain, q):
        M += m * Jv.T @ Jv + Jw.T @ (R @ I @ R.T) @ Jw
    return M


def ref_V(chain, q):
    """Potential energy V = -sum_b m_b g^T p_com_b."""
    gvec = np.asarray(chain.gravity)
    return -sum(
        j.body.mass * gvec @ p for j, (_R, p, _z, _o) in zip(chain.joints, ref_kinematics(chain, q))
    )


def ref_g_jacobian(chain, q):
    """g = dV/dq = -sum_b m_b Jv_b^T g (exact, from the reference Jacobians)."""
    gvec = np.asarray(chain.gravity)
    return -sum(m * Jv.T @ gvec for m, _R, _I, _p, Jv, _Jw in ref_jacobians(chain, q))


def fd_grad(f, q, h):
    """Central finite-difference gradient of a scalar function."""
    q = np.asarray(q, float)
    out = np.zeros_like(q)
    for i in range(q.size):
        e = np.zeros_like(q)
        e[i] = h
        out[i] = (f(q + e) - f(q - e)) / (2 * h)
    return out


def fd_Mdot(d, q, dq, h=1e-6):
    """dM/dt = (M(q + h dq) - M(q - h dq)) / 2h (central difference along dq)."""
    return (M_(d, q + h * dq) - M_(d, q - h * dq)) / (2 * h)


# --------------------------------------------------------------------------
# 1. M = M^T > 0
# --------------------------------------------------------------------------


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_M_symmetric_positive_definite(name):
    d = dyn(name)
    rng = np.random.default_rng(1)
    qs, _ = random_states(rng, d.n, 60)  # >= 50 states
    for q in qs:
        M = M_(d, q)
        # symmetry: exact up to round-off, 1e-14 relative to max |M_ij|
        assert np.max(np.abs(M - M.T)) <= 1e-14 * np.max(np.abs(M))
        # positive definite: Cholesky succeeds (raises LinAlgError otherwise)
        L = np.linalg.cholesky(M)
        assert np.all(np.diag(L) > 0)


# --------------------------------------------------------------------------
# 2. x^T (Mdot - 2C) x = 0 and skew-symmetry, Mdot by finite differences
# --------------------------------------------------------------------------


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_Mdot_minus_2C_skew(name):
    d = dyn(name)
    rng = np.random.default_rng(2)
    qs, dqs = random_states(rng, d.n, 20)
    for q, dq in zip(qs, dqs):
        Mdot = fd_Mdot(d, q, dq, h=1e-6)
        N = Mdot - 2 * C_(d, q, dq)
        # scale: ||M||_2 ||dq|| (Mdot and C are linear in dq); tolerance 1e-4
        scale = np.linalg.norm(M_(d, q), 2) * np.linalg.norm(dq)
        assert np.max(np.abs(N + N.T)) <= 1e-4 * scale
        for _ in range(5):
            x = rng.normal(size=d.n)
            assert abs(x @ N @ x) <= 1e-4 * scale * (x @ x)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_c_matches_lagrange_from_fd_of_M(name):
    # Independent form of the Coriolis/centrifugal vector from Lagrange's
    # equations: c = Mdot dq - (1/2) d/dq (dq^T M(q) dq), both terms by
    # central finite differences of M (step 1e-6). Tolerance 1e-6 relative to
    # ||M||_2 ||dq||^2.
    d = dyn(name)
    rng = np.random.default_rng(3)
    qs, dqs = random_states(rng, d.n, 10)
    for q, dq in zip(qs, dqs):
        Mdot = fd_Mdot(d, q, dq, h=1e-6)
        grad_quad = fd_grad(lambda x: dq @ M_(d, x) @ dq, q, 1e-6)
        c_ref = Mdot @ dq - 0.5 * grad_quad
        scale = np.linalg.norm(M_(d, q), 2) * (dq @ dq)
        assert np.max(np.abs(c_(d, q, dq) - c_ref)) <= 1e-6 * scale


# --------------------------------------------------------------------------
# 3. C(q, 0) = 0, c = C dq, c quadratic in dq
# --------------------------------------------------------------------------


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_C_structure(name):
    d = dyn(name)
    rng = np.random.default_rng(4)
    qs, dqs = random_states(rng, d.n, 20)
    zero = np.zeros(d.n)
    for q, dq in zip(qs, dqs):
        # C(q, 0) = 0 exactly (C is linear in dq); tolerance 0
        assert np.all(C_(d, q, zero) == 0.0)
        assert np.all(c_(d, q, zero) == 0.0)
        C = C_(d, q, dq)
        c = c_(d, q, dq)
        scale = np.max(np.abs(C)) * np.max(np.abs(dq)) * d.n + 1e-300
        # c = C dq, 1e-12 relative to max|C| max|dq| n
        assert np.max(np.abs(c - C @ dq)) <= 1e-12 * scale
        # quadratic: c(q, 2dq) = 4 c(q, dq), c(q, -dq) = c(q, dq); 1e-12 relative
        c2 = c_(d, q, 2 * dq)
        assert np.max(np.abs(c2 - 4 * c)) <= 1e-12 * max(np.max(np.abs(c2)), 1e-300)
        cm = c_(d, q, -dq)
        assert np.max(np.abs(cm - c)) <= 1e-12 * max(np.max(np.abs(c)), 1e-300)
        # C linear in dq: C(q, 3dq) = 3 C(q, dq); 1e-12 relative
        assert rel_err(C_(d, q, 3 * dq), 3 * C) <= 1e-12


# --------------------------------------------------------------------------
# 4. Energy conservation of the unforced, frictionless arm
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, x0, t_end",
    [
        ("yuan_book_arm", [0.3, -0.8, 0.5, 1.0], 4.0),
        ("planar_3_link", [0.2, 0.7, -0.4, 1.0, -0.5, 0.8], 3.0),
    ],
)
def test_energy_conservation(name, x0, t_end):
    d = dyn(name)
    n = d.n
    tau0 = np.zeros(n)

    def rhs(_t, x):
        ddq = ev(d.fd, x[:n], x[n:], tau0).ravel()
        return np.concatenate([x[n:], ddq])

    sol = solve_ivp(
        rhs, (0.0, t_end), np.asarray(x0, float), method="DOP853", rtol=1e-10, atol=1e-10,
        dense_output=False, t_eval=np.linspace(0.0, t_end, 201),
    )
    assert sol.success, sol.message
    T = np.empty(sol.t.size)
    V = np.empty(sol.t.size)
    for k, x in enumerate(sol.y.T):
        Tk, Vk = ev(d.energy, x[:n], x[n:])
        T[k], V[k] = Tk.item(), Vk.item()
        # the energy function itself checked against the numpy reference:
        # T = dq^T M_ref dq / 2, V = -sum m g^T p_com; 1e-10 relative
        chain = d.chain
        assert abs(T[k] - 0.5 * x[n:] @ ref_M(chain, x[:n]) @ x[n:]) <= 1e-10 * max(T[k], 1e-300)
    E = T + V
    # the motion must actually exchange energy, otherwise the test is vacuous
    assert np.ptp(T) > 1e-2 * np.max(np.abs(T) + np.abs(V))
    # drift < 1e-7 relative to the energy scale max_t (T + |V|)
    scale = np.max(T + np.abs(V))
    assert np.max(np.abs(E - E[0])) < 1e-7 * scale


# --------------------------------------------------------------------------
# 5. Pendulum closed form
# --------------------------------------------------------------------------


@pytest.mark.parametrize("length, mass", [(1.0, 1.0), (0.7, 2.5), (2.3, 0.4)])
def test_pendulum_closed_form(length, mass):
    d = derive(models.pendulum(length=length, mass=mass))
    assert d.n == 1
    rng = np.random.default_rng(5)
    for q, dq in zip(*random_states(rng, 1, 30)):
        # M = m l^2, g = m 9.81 l cos q (q = 0 horizontal, gravity -y): 1e-12 relative
        assert abs(M_(d, q).item() - mass * length**2) <= 1e-12 * mass * length**2
        g_ref = mass * G0 * length * math.cos(q[0])
        assert abs(g_(d, q).item() - g_ref) <= 1e-12 * mass * G0 * length
        # one joint: no Coriolis/centrifugal term at all (tolerance 1e-12 abs scaled)
        assert abs(c_(d, q, dq).item()) <= 1e-12 * mass * length**2 * dq[0] ** 2
        # unforced: q'' = -(9.81 / l) cos q; 1e-12 relative to 9.81/l
        ddq = ev(d.fd, q, dq, [0.0]).item()
        assert abs(ddq + (G0 / length) * math.cos(q[0])) <= 1e-12 * G0 / length
        # energy: T = m l^2 dq^2 / 2, V = m 9.81 l sin q; 1e-12 relative
        T, V = (v.item() for v in ev(d.energy, q, dq))
        assert abs(T - 0.5 * mass * length**2 * dq[0] ** 2) <= 1e-12 * mass * length**2 * dq[0] ** 2
        assert abs(V - mass * G0 * length * math.sin(q[0])) <= 1e-12 * mass * G0 * length


# --------------------------------------------------------------------------
# 6. Two-link planar 2R closed form (textbook) and Yuan-Book values
# --------------------------------------------------------------------------


def two_link_closed_form(q, l1, m1, lc1, I1, mp1, l2, m2, lc2, I2, mp2, g0=G0):
    """Textbook planar 2R arm (relative elbow angle, q = 0 along +x, gravity
    -y): rods (m_i, lc_i, I_i about com) and point masses mp_i at the link
    ends. The tip mass mp2 is a second 'link 2' body at lc = l2 with I = 0;
    the elbow mass mp1 sits on link 1 at l1."""
    q1, q2 = q
    c2 = math.cos(q2)
    # link-2 rod and tip mass, each a standard 2R 'second link'
    a = m1 * lc1**2 + I1 + mp1 * l1**2
    M11 = (
        a
        + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + I2
        + mp2 * (l1**2 + l2**2 + 2 * l1 * l2 * c2)
    )
    M12 = m2 * (lc2**2 + l1 * lc2 * c2) + I2 + mp2 * (l2**2 + l1 * l2 * c2)
    M22 = m2 * lc2**2 + I2 + mp2 * l2**2
    M = np.array([[M11, M12], [M12, M22]])
    k2 = (m2 * lc2 + mp2 * l2) * g0
    g1 = (m1 * lc1 + mp1 * l1 + (m2 + mp2) * l1) * g0 * math.cos(q1) + k2 * math.cos(q1 + q2)
    g2 = k2 * math.cos(q1 + q2)
    return M, np.array([g1, g2])


def test_two_link_closed_form_random_parameters():
    rng = np.random.default_rng(6)
    for _ in range(5):
        l1, l2 = rng.uniform(0.3, 3.0, 2)
        m1, m2, mp1, mp2 = rng.uniform(0.5, 20.0, 4)
        lc1, lc2 = rng.uniform(0.1, 0.9) * l1, rng.uniform(0.1, 0.9) * l2
        I1, I2 = rng.uniform(0.01, 2.0, 2)
        chain = planar_chain(
            "two-link",
            [
                PlanarLink("a", l1, m1, lc1, I1, (PointMass(l1, mp1),)),
                PlanarLink("b", l2, m2, lc2, I2, (PointMass(l2, mp2),)),
            ],
        )
        d = derive(chain)
        for q in rng.uniform(-math.pi, math.pi, size=(10, 2)):
            M_ref, g_ref = two_link_closed_form(q, l1, m1, lc1, I1, mp1, l2, m2, lc2, I2, mp2)
            assert rel_err(M_(d, q), M_ref) <= 1e-10  # 1e-10 relative (max-norm)
            assert rel_err(g_(d, q), g_ref) <= 1e-10  # 1e-10 relative (max-norm)


def test_yuan_book_closed_form():
    d = dyn("yuan_book_arm")
    # l = 3 m, rods 12 and 13 kg (I = m l^2 / 12 about com), point masses 20, 30 kg
    params = (3.0, 12.0, 1.5, 12.0 * 9 / 12, 20.0, 3.0, 13.0, 1.5, 13.0 * 9 / 12, 30.0)
    rng = np.random.default_rng(7)
    for q in rng.uniform(-math.pi, math.pi, size=(30, 2)):
        M_ref, g_ref = two_link_closed_form(q, *params)
        assert rel_err(M_(d, q), M_ref) <= 1e-10  # 1e-10 relative
        assert rel_err(g_(d, q), g_ref) <= 1e-10  # 1e-10 relative
    # hand-computed values at q2 = 0 (any q1): 1e-12 relative
    for q1 in (0.0, 0.4, -2.0):
        M = M_(d, [q1, 0.0])
        assert rel_err(M, [[1569.0, 637.5], [637.5, 309.0]]) <= 1e-12
    # at q2 = pi the cos q2 terms flip sign. Their coefficient is
    # l1 (m2 lc2 + mp2 l2) = 3 (13*1.5 + 30*3) = 328.5, entering M11 twice and
    # M12 once: M11 = 1569 - 4*328.5 = 255, M12 = 637.5 - 2*328.5 = -19.5,
    # M22 = 309 (hand-computed); 1e-12 relative
    assert rel_err(M_(d, [0.0, math.pi]), [[255.0, -19.5], [-19.5, 309.0]]) <= 1e-12
    # gravity at q = 0 (arm horizontal): g1 = (12*1.5 + 20*3 + 43*3 + 13*1.5 + 30*3) * 9.81
    # = 316.5 * 9.81, g2 = (13*1.5 + 30*3) * 9.81 = 109.5 * 9.81; 1e-12 relative
    assert rel_err(g_(d, [0.0, 0.0]), [316.5 * G0, 109.5 * G0]) <= 1e-12


# --------------------------------------------------------------------------
# 7. CasADi and sympy faces agree
# --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["pendulum", "yuan_book_arm", "planar_3_link"])
def test_sympy_face_agrees(name):
    # puma560 excluded: derive_sympy(puma560) takes > 20 s here (limit was 10 s).
    import sympy as sp

    chain = MODEL_FACTORIES[name]()
    s = derive_sympy(chain)
    d = dyn(name)
    n = chain.n
    assert [str(x) for x in s.q] == [f"q{i + 1}" for i in range(n)]
    assert [str(x) for x in s.dq] == [f"dq{i + 1}" for i in range(n)]
    args = (list(s.q), list(s.dq))
    fM = sp.lambdify(args, s.M, "numpy")
    fC = sp.lambdify(args, s.C, "numpy")
    fg = sp.lambdify(args, s.g, "numpy")
    fT = sp.lambdify(args, s.T, "numpy")
    fV = sp.lambdify(args, s.V, "numpy")
    rng = np.random.default_rng(8)
    for q, dq in zip(*random_states(rng, n, 20)):
        Ms = np.array(fM(q, dq), dtype=float).reshape(n, n)
        Cs = np.array(fC(q, dq), dtype=float).reshape(n, n)
        gs = np.array(fg(q, dq), dtype=float).reshape(n)
        assert rel_err(M_(d, q), Ms) <= 1e-10  # 1e-10 relative
        # C relative to ||M|| ||dq|| (C may vanish identically, e.g. pendulum)
        scale_C = np.max(np.abs(Ms)) * np.max(np.abs(dq))
        assert np.max(np.abs(C_(d, q, dq) - Cs)) <= 1e-10 * scale_C
        assert rel_err(g_(d, q), gs) <= 1e-10  # 1e-10 relative
        T, V = (v.item() for v in ev(d.energy, q, dq))
        assert abs(T - float(fT(q, dq))) <= 1e-10 * abs(T)
        assert abs(V - float(fV(q, dq))) <= 1e-10 * np.max(np.abs(gs)) * n


# --------------------------------------------------------------------------
# 8. Independent rigid-body reference (composite-body Jacobian formula)
# --------------------------------------------------------------------------


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_M_and_g_against_jacobian_reference(name):
    d = dyn(name)
    chain = d.chain
    rng = np.random.default_rng(9)
    for q, dq in zip(*random_states(rng, chain.n, 15)):
        # M from sum m Jv^T Jv + Jw^T R I R^T Jw: 1e-10 relative (max-norm)
        assert rel_err(M_(d, q), ref_M(chain, q)) <= 1e-10
        # g = -sum m Jv^T gvec (exact): 1e-10 relative
        g_ref = ref_g_jacobian(chain, q)
        assert rel_err(g_(d, q), g_ref) <= 1e-10
        # g by central differences (h = 1e-5) of the numpy potential:
        # 1e-7 relative to max|g| + sum m |gvec| * (reach ~ 1 m) round-off scale
        g_fd = fd_grad(lambda x: ref_V(chain, x), q, 1e-5)
        fd_scale = np.max(np.abs(g_ref)) + sum(j.body.mass for j in chain.joints) * G0
        assert np.max(np.abs(g_(d, q) - g_fd)) <= 1e-7 * fd_scale
        # energy(q, dq) against the reference: T = dq^T M_ref dq / 2, V = V_ref
        T, V = (v.item() for v in ev(d.energy, q, dq))
        assert abs(T - 0.5 * dq @ ref_M(chain, q) @ dq) <= 1e-10 * abs(T)
        V_scale = sum(j.body.mass for j in chain.joints) * G0 * 3.0  # masses * g * reach
        assert abs(V - ref_V(chain, q)) <= 1e-12 * V_scale


def test_reference_itself_on_yuan_book():
    # guard the numpy reference: it reproduces the hand values at q2 = 0
    chain = models.yuan_book_arm()
    assert rel_err(ref_M(chain, [0.3, 0.0]), [[1569.0, 637.5], [637.5, 309.0]]) <= 1e-12


# --------------------------------------------------------------------------
# 9. Standard vs modified DH describe the same arm
# --------------------------------------------------------------------------


def test_planar_3r_standard_modified_planar_agree():
    rng = np.random.default_rng(10)
    ls = rng.uniform(0.3, 1.5, 3)
    ms = rng.uniform(0.5, 5.0, 3)
    lcs = rng.uniform(0.2, 0.8, 3) * ls
    Is = rng.uniform(0.01, 0.5, 3)
    grav = (0.0, -G0, 0.0)
    planar = planar_chain(
        "p3", [PlanarLink(f"j{i}", ls[i], ms[i], lcs[i], Is[i]) for i in range(3)], grav
    )
    inertia = [np.diag([0.0, Is[i], Is[i]]) for i in range(3)]
    # standard DH: a_i = l_i, alpha = d = 0; frame i at the far end of link i,
    # so the com is at (lc_i - l_i, 0, 0)
    std = dh_chain(
        "std",
        [
            DHLink(f"j{i}", ls[i], 0.0, 0.0, 0.0, ms[i], (lcs[i] - ls[i], 0.0, 0.0), inertia[i])
            for i in range(3)
        ],
        "standard",
        grav,
    )
    # modified DH (Craig): a_{i-1} = l_{i-1} (0 for the first), frame i at joint i,
    # so the com is at (lc_i, 0, 0); same frame orientation, same inertia tensor
    a_mod = [0.0, ls[0], ls[1]]
    mod = dh_chain(
        "mod",
        [
            DHLink(f"j{i}", a_mod[i], 0.0, 0.0, 0.0, ms[i], (lcs[i], 0.0, 0.0), inertia[i])
            for i in range(3)
        ],
        "modified",
        grav,
    )
    dp, ds, dm = derive(planar), derive(std), derive(mod)
    for q in rng.uniform(-math.pi, math.pi, size=(20, 3)):
        Mp = M_(dp, q)
        assert rel_err(M_(ds, q), Mp) <= 1e-10  # 1e-10 relative
        assert rel_err(M_(dm, q), Mp) <= 1e-10  # 1e-10 relative
        gp = g_(dp, q)
        assert rel_err(g_(ds, q), gp) <= 1e-10  # 1e-10 relative
        assert rel_err(g_(dm, q), gp) <= 1e-10  # 1e-10 relative


def std_links_to_modified(links):
    """Hand conversion of a standard-DH chain (base frame 0 = standard frame 0)
    to Craig's modified convention. Standard frame k equals modified frame k
    followed by Tx(a_k) Rx(alpha_k), so modified link k takes a_{k-1},
    alpha_{k-1} (zero for k = 1), the same d_k and offset_k, and its body is
    re-expressed: com' = (a_k, 0, 0) + Rx(alpha_k) com, I' = Rx I Rx^T."""
    out = []
    for k, lk in enumerate(links):
        prev_a = links[k - 1].a if k > 0 else 0.0
        prev_alpha = links[k - 1].alpha if k > 0 else 0.0
        R = rot_x(lk.alpha)[:3, :3]
        com = np.array([lk.a, 0.0, 0.0]) + R @ np.asarray(lk.com, float)
        inertia = R @ np.asarray(lk.inertia, float) @ R.T
        out.append(DHLink(lk.name, prev_a, prev_alpha, lk.d, lk.offset, lk.mass, tuple(com), inertia))
    return out


def test_spatial_standard_modified_agree():
    # a spatial 4R arm with twists, offsets and full inertia tensors
    rng = np.random.default_rng(11)
    links = []
    for i in range(4):
        A = rng.normal(size=(3, 3))
        inertia = 0.05 * (A @ A.T) + 0.01 * np.eye(3)
        links.append(
            DHLink(
                f"j{i}",
                rng.uniform(0.0, 0.5),
                rng.uniform(-math.pi, math.pi),
                rng.uniform(-0.3, 0.3),
                rng.uniform(-1.0, 1.0),
                rng.uniform(0.5, 5.0),
                tuple(rng.uniform(-0.2, 0.2, 3)),
                inertia,
            )
        )
    grav = (0.0, 0.0, -G0)
    ds = derive(dh_chain("std", links, "standard", grav))
    dm = derive(dh_chain("mod", std_links_to_modified(links), "modified", grav))
    for q in rng.uniform(-math.pi, math.pi, size=(20, 4)):
        assert rel_err(M_(dm, q), M_(ds, q)) <= 1e-10  # 1e-10 relative
        assert rel_err(g_(dm, q), g_(ds, q)) <= 1e-10  # 1e-10 relative


def test_spatial_7dof_in_modified_convention():
    # rebuild the canonical standard-DH spatial_7dof in modified DH by hand
    # conversion (same DH numbers as models.spatial_7dof) and compare M, g
    links = []
    for i in range(7):
        m = 4.0 - 0.4 * i
        inertia = (
            (0.02 * m, 0.001, 0.0005),
            (0.001, 0.018 * m, 0.0008),
            (0.0005, 0.0008, 0.012 * m),
        )
        links.append(
            DHLink(
                f"j{i + 1}",
                0.05 * (i % 3),
                math.pi / 2 if i % 2 == 0 else -math.pi / 2,
                0.3 if i % 2 == 0 else 0.0,
                0.0,
                m,
                (0.01 * i, 0.02, -0.03),
                inertia,
            )
        )
    dm = derive(dh_chain("mod7", std_links_to_modified(links), "modified", (0, 0, -G0)))
    d = dyn("spatial_7dof")
    rng = np.random.default_rng(12)
    for q in rng.uniform(-math.pi, math.pi, size=(10, 7)):
        assert rel_err(M_(dm, q), M_(d, q)) <= 1e-10  # 1e-10 relative
        assert rel_err(g_(dm, q), g_(d, q)) <= 1e-10  # 1e-10 relative


def test_dh_chain_rejects_unknown_convention():
    with pytest.raises(ValueError, match="convention"):
        dh_chain("x", [], convention="craig")


# --------------------------------------------------------------------------
# 10. Forward dynamics inverts M q'' + c + g
# --------------------------------------------------------------------------


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_forward_dynamics_inverts(name):
    d = dyn(name)
    rng = np.random.default_rng(13)
    for q, dq in zip(*random_states(rng, d.n, 20)):
        ddq = rng.normal(size=d.n)
        # tau from the independent numpy M and the code's c, g
        tau = ref_M(d.chain, q) @ ddq + c_(d, q, dq) + g_(d, q)
        out = ev(d.fd, q, dq, tau).ravel()
        # 1e-9 relative to max|ddq| (PUMA's M has condition number ~1e5)
        assert np.max(np.abs(out - ddq)) <= 1e-9 * np.max(np.abs(ddq))


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_E_and_D_definitions(name):
    # E = beta^-1 M^-1 - I, D = -beta^-1 M^-1 (c + g) (2-4), checked with numpy
    # solves on the reference M; and q'' = beta (tau + E tau + D) exactly (2-3).
    d = dyn(name)
    rng = np.random.default_rng(14)
    for q, dq in zip(*random_states(rng, d.n, 10)):
        beta = rng.uniform(0.1, 2.0, d.n)
        Minv = np.linalg.inv(ref_M(d.chain, q))
        E_ref = np.diag(1 / beta) @ Minv - np.eye(d.n)
        D_ref = -np.diag(1 / beta) @ Minv @ (c_(d, q, dq) + g_(d, q))
        assert rel_err(ev(d.E, q, beta), E_ref) <= 1e-9  # 1e-9 relative
        assert rel_err(ev(d.D, q, dq, beta).ravel(), D_ref) <= 1e-9  # 1e-9 relative
        tau = rng.normal(size=d.n) * 10
        E = ev(d.E, q, beta)
        D = ev(d.D, q, dq, beta).ravel()
        ddq_split = beta * (tau + E @ tau + D)
        assert rel_err(ddq_split, ev(d.fd, q, dq, tau).ravel()) <= 1e-9  # 1e-9 relative


# --------------------------------------------------------------------------
# 11. Named inputs and outputs
# --------------------------------------------------------------------------

EXPECTED_IO = {
    "M": (["q"], ["M"]),
    "C": (["q", "dq"], ["C"]),
    "c": (["q", "dq"], ["c"]),
    "g": (["q"], ["g"]),
    "fd": (["q", "dq", "tau"], ["ddq"]),
    "energy": (["q", "dq"], ["T", "V"]),
    "E": (["q", "beta"], ["E"]),
    "D": (["q", "dq", "beta"], ["D"]),
}


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_named_io(name):
    d = dyn(name)
    n = d.n
    for attr, (ins, outs) in EXPECTED_IO.items():
        f = getattr(d, attr)
        assert f.name() == attr
        assert f.name_in() == ins
        assert f.name_out() == outs
        for k in range(f.n_in()):
            assert f.size_in(k) == (n, 1)
    shapes = {"M": (n, n), "C": (n, n), "c": (n, 1), "g": (n, 1), "fd": (n, 1),
              "E": (n, n), "D": (n, 1)}
    for attr, shape in shapes.items():
        assert getattr(d, attr).size_out(0) == shape
    assert d.energy.size_out(0) == (1, 1) and d.energy.size_out(1) == (1, 1)
    # symbols and expressions have the documented shapes
    for sym in (d.q, d.dq, d.tau, d.beta):
        assert sym.shape == (n, 1)
    assert d.M_expr.shape == (n, n) and d.C_expr.shape == (n, n) and d.g_expr.shape == (n, 1)
    # keyword call by the documented names works
    out = d.fd(q=np.zeros(n), dq=np.zeros(n), tau=np.zeros(n))
    assert set(out) == {"ddq"}
