"""Lagrangian dynamics of a serial chain, derived symbolically (docs/method.md s.1).

One derivation, two faces:

- :func:`derive` builds CasADi SX expressions and named ``casadi.Function``
  objects used for every number dracon computes;
- :func:`derive_sympy` runs the same kinematics in sympy, for display
  (LaTeX) and as an independent cross-check in the tests.

Both compute the kinetic energy T(q, q') and potential energy V(q) from the
link kinematics, then

    M = d^2 T / dq'^2,
    C_ij = sum_k Gamma_ijk q'_k,
    Gamma_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) / 2   (Christoffel),
    c = C q',  g = dV/dq,

so that M q'' + C q' + g = tau (2-1), (2-2).

Motors and friction (:class:`~dracon.design.robot.Drive`): each joint's
armature J_m G^2 adds J_m G^2 q'_i^2 / 2 to T (so it lands on M's diagonal
and in the energy), and the friction torque f(q') = B q' + F_c sign(q')
joins the plant, M q'' + c + g + f = tau, and the uncertainty,
D = -beta^-1 M^-1 (c + g + f) (docs/method.md s.2). Without friction the graphs
are exactly those of the frictionless derivation.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import casadi as ca
import numpy as np

from dracon.results import Result

__all__ = ["Dynamics", "derive", "derive_sympy", "SympyDynamics", "spd_solve", "friction_expr", "ModelState",
           "evaluate"]


def _casadi_ops():
    def mat(rows):
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])

    return SimpleNamespace(sin=ca.sin, cos=ca.cos, mat=mat, const=ca.DM)


def _sympy_ops():
    import sympy as sp

    def const(a):
        a = np.asarray(a, dtype=float)
        if a.ndim == 1:
            return sp.Matrix([sp.Float(v) for v in a])
        return sp.Matrix([[sp.Float(v) for v in row] for row in a])

    return SimpleNamespace(
        sin=sp.sin,
        cos=sp.cos,
        mat=sp.Matrix,
        const=const,
    )


def _axis_rotation(ops, axis, angle):
    """Homogeneous rotation about a fixed unit axis (Rodrigues), 4x4."""
    x, y, z = (float(v) for v in axis)
    c, s = ops.cos(angle), ops.sin(angle)
    v = 1 - c
    # Exact special cases keep the expressions small for the common axes.
    if (x, y, z) == (0.0, 0.0, 1.0):
        return ops.mat([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    if (x, y, z) == (0.0, 1.0, 0.0):
        return ops.mat([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]])
    if (x, y, z) == (1.0, 0.0, 0.0):
        return ops.mat([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])
    return ops.mat(
        [
            [x * x * v + c, x * y * v - z * s, x * z * v + y * s, 0],
            [x * y * v + z * s, y * y * v + c, y * z * v - x * s, 0],
            [x * z * v - y * s, y * z * v + x * s, z * z * v + c, 0],
            [0, 0, 0, 1],
        ]
    )


def _cross(ops, a, b):
    return ops.mat(
        [
            [a[1, 0] * b[2, 0] - a[2, 0] * b[1, 0]],
            [a[2, 0] * b[0, 0] - a[0, 0] * b[2, 0]],
            [a[0, 0] * b[1, 0] - a[1, 0] * b[0, 0]],
        ]
    )


def _fixed(ops, T, omega, v):
    """Carry a frame's (omega, v), both in its own axes, through fixed T."""
    Rt = ops.const(T[:3, :3].T)
    return Rt @ omega, Rt @ (v + _cross(ops, omega, ops.const(T[:3, 3])))


def _energies(chain, q, dq, ops, qi):
    """Kinetic and potential energy of ``chain``.

    Velocities are propagated in body-fixed axes (as in Featherstone's
    recursive algorithms): each body's angular velocity and its origin's
    velocity are expressed in the body's own frame, so the kinetic energy,
    and hence M, carries no dependence on the base joints that cannot
    change it (for a planar chain M depends on q_2..q_n only). Keeping such
    spurious dependences out of the expressions also keeps interval
    enclosures of them tight (dracon.verify). The potential energy needs the
    world position of each centre of mass, from forward kinematics.

    ``qi(k)`` returns the k-th joint coordinate as a scalar expression.
    """
    zero3 = ops.const(np.zeros(3))
    omega, v = zero3, zero3  # base frame at rest
    pose = ops.const(np.eye(4))
    grav = ops.const(chain.gravity)
    T = 0
    V = 0
    for k, joint in enumerate(chain.joints):
        b = joint.body
        omega, v = _fixed(ops, joint.origin, omega, v)
        rot = _axis_rotation(ops, joint.axis, qi(k) + joint.offset)
        Rt = rot[:3, :3].T
        omega = Rt @ (omega + ops.const(joint.axis) * dq[k])
        v = Rt @ v
        omega, v = _fixed(ops, joint.post, omega, v)
        v_com = v + _cross(ops, omega, ops.const(b.com))
        T = T + 0.5 * b.mass * (v_com.T @ v_com)[0, 0]
        if np.any(b.inertia != 0):
            T = T + 0.5 * (omega.T @ ops.const(b.inertia) @ omega)[0, 0]
        if joint.drive.armature != 0:
            # The rotor, J_m (G q'_k)^2 / 2: armature J_m G^2 on M's diagonal.
            T = T + 0.5 * joint.drive.armature * (dq[k] * dq[k])
        pose = pose @ ops.const(joint.origin) @ rot @ ops.const(joint.post)
        p_com = pose[:3, :3] @ ops.const(b.com) + pose[:3, 3]
        V = V - b.mass * (grav.T @ p_com)[0, 0]
    return T, V


@dataclass(frozen=True)
class Dynamics:
    """CasADi face of a derived model.

    Attributes
    ----------
    chain : SerialChain
        The description it was derived from.
    q, dq, tau, beta : casadi.SX
        (n, 1) symbols: joint positions, velocities, torques, and the
        diagonal of the decentralization matrix beta.
    M_expr, C_expr, g_expr, f_expr : casadi.SX
        (n, n), (n, n), (n, 1), (n, 1) expressions (``f_expr`` in ``dq``).
    M, C, c, g, friction, fd, energy, E, D : casadi.Function
        Named functions: ``M(q)``, ``C(q, dq)``, ``c(q, dq) = C dq``,
        ``g(q)``, ``friction(dq) -> f``, ``fd(q, dq, tau) -> ddq``
        (M q'' + c + g + f = tau), ``energy(q, dq) -> (T, V)`` (T includes
        the rotors), ``E(q, beta) = beta^-1 M^-1 - I`` and
        ``D(q, dq, beta) = -beta^-1 M^-1 (c + g + f)`` (2-4) to (2-7).
    """

    chain: object
    q: ca.SX
    dq: ca.SX
    tau: ca.SX
    beta: ca.SX
    M_expr: ca.SX
    C_expr: ca.SX
    g_expr: ca.SX
    f_expr: ca.SX
    M: ca.Function
    C: ca.Function
    c: ca.Function
    g: ca.Function
    friction: ca.Function
    fd: ca.Function
    energy: ca.Function
    E: ca.Function
    D: ca.Function

    @property
    def n(self):
        """Number of joints."""
        return self.chain.n

    @property
    def has_friction(self):
        """True when the chain has viscous or Coulomb friction (f is not 0)."""
        return self.chain.has_friction


def spd_solve(M, B):
    """Symbolic M^-1 B for symmetric positive definite M by LDL^T (no sqrt).

    Chosen over CasADi's symbolic QR because its only divisions are by the
    pivots d_k > 0 (M > 0), with no square roots, which keeps the expressions
    small and lets interval arithmetic enclose them (dracon.verify).

    Parameters
    ----------
    M : casadi.SX
        (n, n), symmetric positive definite for every value of its symbols.
    B : casadi.SX or casadi.DM
        (n, m). Entries that are structurally zero are skipped.

    Returns
    -------
    casadi.SX
        (n, m).
    """
    n = M.shape[0]
    # Scalars once: element access on SX matrices is costly from Python.
    m = [[M[i, j] for j in range(i + 1)] for i in range(n)]  # lower triangle
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    for k in range(n):
        acc = m[k][k]
        for j in range(k):
            acc = acc - L[k][j] * (L[k][j] * d[j])
        d[k] = acc
        for i in range(k + 1, n):
            acc = m[i][k]
            for j in range(k):
                acc = acc - L[i][j] * (L[k][j] * d[j])
            L[i][k] = acc / d[k]
    Bs = ca.SX(B)
    cols = []
    for c in range(Bs.shape[1]):
        col = Bs[:, c]
        y = [None] * n
        for i in range(n):  # L y = b
            acc = None if col[i].is_zero() else col[i]
            for j in range(i):
                if y[j] is not None:
                    t = L[i][j] * y[j]
                    acc = -t if acc is None else acc - t
            y[i] = acc
        x = [None] * n
        for i in reversed(range(n)):  # D L^T x = y
            acc = None if y[i] is None else y[i] / d[i]
            for j in range(i + 1, n):
                t = L[j][i] * x[j]
                acc = -t if acc is None else acc - t
            x[i] = ca.SX(0) if acc is None else acc
        cols.append(ca.vertcat(*x))
    return ca.horzcat(*cols)


def friction_expr(chain, dq):
    """(n, 1) SX: joint friction f_i = B_i dq_i + F_ci sign(dq_i).

    Coulomb friction uses CasADi's ``sign`` (see
    :class:`~dracon.design.robot.Drive` for why, not a smooth
    approximation). Joints without friction give a structural zero.
    """
    out = []
    for k, joint in enumerate(chain.joints):
        d = joint.drive
        e = ca.SX(0)
        if d.viscous != 0:
            e = e + d.viscous * dq[k]
        if d.coulomb != 0:
            e = e + d.coulomb * ca.sign(dq[k])
        out.append(e)
    return ca.vertcat(*out)


def derive(chain):
    """Derive M, C, c, g and the decentralized split of ``chain`` in CasADi.

    Parameters
    ----------
    chain : SerialChain

    Returns
    -------
    Dynamics
    """
    n = chain.n
    q = ca.SX.sym("q", n)
    dq = ca.SX.sym("dq", n)
    tau = ca.SX.sym("tau", n)
    beta = ca.SX.sym("beta", n)
    T, V = _energies(chain, q, dq, _casadi_ops(), lambda k: q[k])
    M = ca.hessian(T, dq)[0]
    M = 0.5 * (M + M.T)  # exact already; removes round-off asymmetry in SX
    # Christoffel matrix in matrix form: with Mdot = sum_k dM/dq_k dq_k and
    # J = d(M dq)/dq (dq held fixed), Gamma_ijk dq_k summed over k gives
    # C = (Mdot + J - J^T) / 2.
    Mdot = ca.reshape(ca.jtimes(ca.vec(M), q, dq), n, n)
    J = ca.jacobian(M @ dq, q)
    C = 0.5 * (Mdot + J - J.T)
    g = ca.gradient(V, q)
    # c = C dq, built in Lagrange's form Mdot dq - (1/2) d(dq^T M dq)/dq, which
    # is the same vector with a far smaller expression graph than C @ dq:
    # With J as above, Mdot dq = J dq and d(dq^T M dq)/dq = J^T dq.
    cvec = J @ dq - 0.5 * (J.T @ dq)
    fric = friction_expr(chain, dq)
    # Frictionless chains keep exactly the graphs (and numbers) they had.
    load = cvec + g + fric if chain.has_friction else cvec + g
    Minv = spd_solve(M, ca.SX.eye(n))
    Minv_rhs = Minv @ (tau - load)
    binv = ca.diag(1.0 / beta)
    E = binv @ Minv - ca.SX.eye(n)  # (2-4): E = beta^-1 M^-1 - I
    D = -binv @ Minv @ load  # (2-4): D = -beta^-1 M^-1 (c + g + f)
    f = ca.Function
    return Dynamics(
        chain=chain,
        q=q,
        dq=dq,
        tau=tau,
        beta=beta,
        M_expr=M,
        C_expr=C,
        g_expr=g,
        f_expr=fric,
        M=f("M", [q], [M], ["q"], ["M"]),
        C=f("C", [q, dq], [C], ["q", "dq"], ["C"]),
        c=f("c", [q, dq], [cvec], ["q", "dq"], ["c"]),
        g=f("g", [q], [g], ["q"], ["g"]),
        friction=f("friction", [dq], [fric], ["dq"], ["f"]),
        fd=f("fd", [q, dq, tau], [Minv_rhs], ["q", "dq", "tau"], ["ddq"]),
        energy=f("energy", [q, dq], [T, V], ["q", "dq"], ["T", "V"]),
        E=f("E", [q, beta], [E], ["q", "beta"], ["E"]),
        D=f("D", [q, dq, beta], [D], ["q", "dq", "beta"], ["D"]),
    )


@dataclass(frozen=True, repr=False)
class ModelState(Result):
    """M(q), c(q, q'), g(q) and the friction torque at one state.

    Attributes
    ----------
    model : str
    q, dq : (n,) arrays
    M : (n, n) array
    c, g, friction : (n,) arrays
        c = C(q, q') q'; friction f(q') = B q' + F_c sign(q').
    """

    model: str
    q: np.ndarray
    dq: np.ndarray
    M: np.ndarray
    c: np.ndarray
    g: np.ndarray
    friction: np.ndarray

    def headline(self):
        return f"{self.model} at q = {np.round(self.q, 6).tolist()}"

    def summary(self):
        lines = [f"model {self.model}", f"q  = {self.q.tolist()}", f"dq = {self.dq.tolist()}", "M ="]
        lines += [f"  {row.tolist()}" for row in self.M]
        lines += [f"c = {self.c.tolist()}", f"g = {self.g.tolist()}", f"friction = {self.friction.tolist()}"]
        return "\n".join(lines)

    def to_dict(self):
        return {"model": self.model, "q": self.q, "dq": self.dq, "M": self.M, "c": self.c, "g": self.g,
                "friction": self.friction}


def evaluate(dyn, q, dq=None):
    """The model's terms at one state.

    Parameters
    ----------
    dyn : Dynamics
    q : (n,) array_like
    dq : (n,) array_like, optional
        Default zero.

    Returns
    -------
    ModelState
    """
    q = np.asarray(q, float).reshape(dyn.n)
    dq = np.zeros(dyn.n) if dq is None else np.asarray(dq, float).reshape(dyn.n)
    return ModelState(
        dyn.chain.name, q, dq,
        np.array(dyn.M(q)),
        np.array(dyn.c(q, dq)).ravel(),
        np.array(dyn.g(q)).ravel(),
        np.array(dyn.friction(dq)).ravel(),
    )


@dataclass(frozen=True)
class SympyDynamics:
    """sympy face of a derived model, for display and cross-checks.

    Attributes
    ----------
    q, dq : tuple of sympy.Symbol
        Joint positions ``q1..qn`` and velocities ``dq1..dqn``.
    T, V : sympy.Expr
        Kinetic and potential energy.
    M : sympy.Matrix
        (n, n) inertia matrix.
    C : sympy.Matrix
        (n, n) Christoffel matrix, c = C dq.
    g : sympy.Matrix
        (n, 1) gravity vector.
    """

    q: tuple
    dq: tuple
    T: object
    V: object
    M: object
    C: object
    g: object

    def latex(self, simplify=True):
        """dict of str: LaTeX of ``M``, ``C`` and ``g``.

        With ``simplify``, each entry is passed through ``trigsimp`` on its
        own (display only; meant for the small models the CLI allows).
        """
        import sympy as sp

        out = {}
        for k in ("M", "C", "g"):
            m = getattr(self, k)
            out[k] = sp.latex(m.applyfunc(sp.trigsimp) if simplify else m)
        return out


def derive_sympy(chain):
    """Derive the same model in sympy (no simplification of large matrices).

    Parameters
    ----------
    chain : SerialChain

    Returns
    -------
    SympyDynamics
    """
    import sympy as sp

    n = chain.n
    # Symbol names are ours (q1, dq1, ...), never taken from an input file.
    qs = sp.symbols(f"q1:{n + 1}", real=True)
    dqs = sp.symbols(f"dq1:{n + 1}", real=True)
    q = sp.Matrix(qs)
    dq = sp.Matrix(dqs)
    T, V = _energies(chain, q, dq, _sympy_ops(), lambda k: qs[k])
    T = sp.expand(T)
    M = sp.hessian(T, dqs)
    C = sp.zeros(n, n)
    for i in range(n):
        for j in range(n):
            C[i, j] = sum(
                sp.Rational(1, 2)
                * (sp.diff(M[i, j], qs[k]) + sp.diff(M[i, k], qs[j]) - sp.diff(M[j, k], qs[i]))
                * dqs[k]
                for k in range(n)
            )
    g = sp.Matrix([sp.diff(V, x) for x in qs])
    return SympyDynamics(qs, dqs, T, V, M, C, g)
