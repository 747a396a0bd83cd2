"""Compact CasADi expressions of a small model, for tighter interval enclosures.

The CasADi face of a model (:func:`dracon.design.dynamics.derive`) comes
straight from the Lagrangian: its entries of M(q) carry uncancelled
trigonometric identities (``sin^2 a sin^2 b + sin^2 a cos^2 b + ...``), which
interval arithmetic cannot see through, so enclosures of M over a box, and of
E = beta^-1 M^-1 - I and D = -beta^-1 M^-1 (c + g) built on it, are loose
(3-link planar chain: M[0,0] encloses to [-1.2, 17.6], true range about
[6, 9]).

Here the sympy face of the same model (:func:`derive_sympy`) is simplified
entry by entry with ``sympy.trigsimp`` (M and g), c = C(q, dq) dq is rebuilt
from the simplified M by Christoffel symbols, and the result is converted to
CasADi SX by a small explicit tree walker (:func:`to_casadi`: Add, Mul,
integer Pow, sin, cos, our own Symbols, numbers; anything else raises). E and
D follow from the compact M either by the same symbolic LDL^T as the
derivation (``solve="ldl"``) or, for n <= 3, from the adjugate and the
determinant expanded into sums of cosines in sympy (``solve="adjugate"``).

The compact expressions are a different graph of the same function, with
constants rounded differently (the coefficients trigsimp combines are the
model's doubles summed in 53-bit arithmetic). Every call of
:func:`compact_model` therefore compares them with the CasADi face at seeded
random points of the operating box and raises :class:`DraconError` when any
relative difference exceeds 1e-9: a guard against a wrong simplification,
not a certificate.

What is certified (``dracon verify``)
-------------------------------------
The bounds are certified for the *derived* model (the CasADi face of
:func:`dracon.design.dynamics.derive`), not for the compact graph: the
verification encloses, with the same certified branch and bound as every
other quantity, the largest difference between the two graphs over the
whole operating set (:func:`difference_expressions`: max_ij |E_c - E_d|,
max_ij |M_c - M_d| over the position box, |D_c,i - D_d,i| over positions and
velocities) and widens every bound built on the compact graph by what that
difference can change in it (an entry by the entry difference, a row sum by
n times it, an eigenvalue by the 2-norm of the difference, at most n times
the largest entry, by Weyl's inequality). The compact graph is then only a
tighter way to enclose the derived model's values. The widths are reported
as the quantities ``compact_vs_derived_E``, ``compact_vs_derived_M`` and
``compact_vs_derived_D[i]`` (paper's arm: 1.9e-7, 2.9e-8, 1.07 and 2.28,
against entries of E up to 19 and |D_i| up to 6000).

This is done for chains of at most
:data:`dracon.verify.operating.COMPACT_MAX_JOINTS` (2) joints. From 3
joints on, the certificates are computed on the derived graph itself: on
planar-3-link the certified differences stay large (E 0.05, D 5 against
|D| of about 2 after 20000 cells), while the derived graph encloses E as
tightly as the compact one. The compact graph of 3 joints is still used by
the pointwise form's LP (:func:`dracon.verify.rho.lp_terms_function`),
which only proposes a candidate rho that is then certified.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass

import casadi as ca
import numpy as np

from dracon.errors import DraconError

__all__ = ["CompactModel", "compact_model", "to_casadi", "check_equivalence", "difference_expressions"]

_RTOL = 1e-9
_N_CHECK = 256


def to_casadi(expr, symbols):
    """Convert a sympy expression to CasADi SX by an explicit tree walk.

    Parameters
    ----------
    expr : sympy.Expr
    symbols : dict
        sympy.Symbol -> casadi.SX (scalar).

    Returns
    -------
    casadi.SX

    Raises
    ------
    DraconError
        On any node other than Add, Mul, Pow with an integer exponent, sin,
        cos, a Symbol of ``symbols`` and a Float / Integer / Rational.
    """
    import sympy as sp

    memo = {}

    def walk(e):
        hit = memo.get(e)
        if hit is not None:
            return hit
        if isinstance(e, sp.Symbol):
            if e not in symbols:
                raise DraconError(f"compact model: unknown symbol {e!r}")
            out = symbols[e]
        elif isinstance(e, (sp.Float, sp.Integer, sp.Rational)):
            out = ca.SX(float(e))
        elif isinstance(e, sp.Add):
            terms = [walk(a) for a in e.args]
            out = terms[0]
            for t in terms[1:]:
                out = out + t
        elif isinstance(e, sp.Mul):
            facs = [walk(a) for a in e.args]
            out = facs[0]
            for f in facs[1:]:
                out = out * f
        elif isinstance(e, sp.Pow):
            k = e.exp
            if not isinstance(k, sp.Integer):
                raise DraconError(f"compact model: unsupported power {e} (only integer exponents)")
            k = int(k)
            b = walk(e.base)
            if k == 0:
                out = ca.SX(1.0)
            elif k > 0:
                out = ca.constpow(b, k) if k > 2 else (b * b if k == 2 else b)
            else:
                out = 1.0 / (ca.constpow(b, -k) if -k > 1 else b)
        elif isinstance(e, sp.sin):
            out = ca.sin(walk(e.args[0]))
        elif isinstance(e, sp.cos):
            out = ca.cos(walk(e.args[0]))
        else:
            raise DraconError(f"compact model: unsupported sympy node {type(e).__name__} in {e}")
        memo[e] = out
        return out

    if isinstance(expr, (int, float)):
        return ca.SX(float(expr))
    return walk(expr)


@dataclass(frozen=True)
class _Base:
    """Simplified sympy model and its CasADi conversion (beta-free)."""

    q: ca.SX
    dq: ca.SX
    M: ca.SX
    g: ca.SX
    c: ca.SX
    adj: ca.SX  # (n, n) adjugate of M (compact), or None
    det: ca.SX  # det M (compact), or None
    adj_rhs: ca.SX  # adj(M) (c + g) (compact), or None


_CACHE = {}


def _build_base(chain):
    import sympy as sp
    from sympy.simplify.fu import TR8

    from dracon.design.dynamics import derive_sympy

    s = derive_sympy(chain)
    n = len(s.q)
    qs, dqs = s.q, s.dq
    Ms = sp.zeros(n, n)
    for i in range(n):
        for j in range(i, n):
            Ms[i, j] = Ms[j, i] = sp.trigsimp(s.M[i, j])
    gs = sp.Matrix([sp.trigsimp(s.g[i]) for i in range(n)])
    # c_i = sum_jk Gamma_ijk dq_j dq_k from the simplified M (Christoffel).
    dM = [Ms.diff(x) for x in qs]
    cs = []
    for i in range(n):
        e = 0
        for j in range(n):
            for k in range(n):
                gam = sp.Rational(1, 2) * (dM[k][i, j] + dM[j][i, k] - dM[i][j, k])
                e += gam * dqs[j] * dqs[k]
        cs.append(_collect_dq(sp.expand(e), dqs))
    cs = sp.Matrix(cs)

    def trig_sum(e):
        return sp.expand(TR8(sp.expand(e)))

    adj = det = adj_rhs = None
    Q = ca.SX.sym("q", n)
    DQ = ca.SX.sym("dq", n)
    sym = {**{qs[i]: Q[i] for i in range(n)}, **{dqs[i]: DQ[i] for i in range(n)}}
    conv = lambda m: ca.vertcat(*[ca.horzcat(*[to_casadi(m[i, j], sym) for j in range(m.shape[1])])
                                  for i in range(m.shape[0])])
    if n <= 3:
        det_s = trig_sum(Ms.det(method="berkowitz"))
        adj_s = Ms.adjugate(method="berkowitz")
        adj_s = adj_s.applyfunc(trig_sum)
        rhs = cs + gs
        ar = [_collect_dq(trig_sum(sum(adj_s[i, j] * rhs[j] for j in range(n))), dqs) for i in range(n)]
        det, adj, adj_rhs = to_casadi(det_s, sym), conv(adj_s), conv(sp.Matrix(ar))
    return _Base(Q, DQ, conv(Ms), conv(gs), conv(cs), adj, det, adj_rhs)


def _collect_dq(e, dqs):
    """``e`` (a polynomial in dq) as sum over dq monomials of trig coefficients."""
    import sympy as sp

    p = sp.Poly(e, *dqs)
    out = 0
    for mon, coef in p.terms():
        term = sp.Mul(*[d**k for d, k in zip(dqs, mon)])
        out += sp.expand(coef) * term
    return out


def _base(result):
    chain = result.design.robot
    # The base depends on the chain alone: keyed by its pickled bytes, a
    # fresh design of the same chain (another CLI call or test in the same
    # process) reuses the trigsimp (seconds from 3 joints).
    try:
        key = pickle.dumps(chain)
    except (pickle.PicklingError, TypeError, AttributeError):
        key = id(result.dynamics)
    hit = _CACHE.get(key)
    if hit is not None and (isinstance(key, bytes) or hit[0] is result.dynamics):
        return hit[1]
    b = _build_base(chain)
    if len(_CACHE) >= 8:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = (result.dynamics, b)
    return b


@dataclass(frozen=True)
class CompactModel:
    """Compact CasADi expressions of a model.

    Attributes
    ----------
    q, dq : casadi.SX
        (n, 1) symbols the expressions are written in.
    beta : casadi.SX or None
        (n, 1) symbol when built with ``symbolic_beta``, else None (E and D
        are for the design's beta).
    M, g, c : casadi.SX
        (n, n), (n, 1), (n, 1): M(q), g(q), c(q, dq) = C(q, dq) dq.
    E, D : casadi.SX
        (n, n), (n, 1).
    solve : str
        ``"ldl"`` or ``"adjugate"``.
    """

    q: ca.SX
    dq: ca.SX
    beta: object
    M: ca.SX
    g: ca.SX
    c: ca.SX
    E: ca.SX
    D: ca.SX
    solve: str


def _default_solve(n):
    # Measured on the built-in cases (tests/test_compact.py, report): the
    # adjugate in sums of cosines encloses E and D tighter than LDL^T on the
    # compact M for n = 2 and 3.
    return "adjugate" if n <= 3 else "ldl"


def compact_model(result, max_joints=3, symbolic_beta=False, solve=None, check=True):
    """Compact E, D, M, g, c of a design result, checked against its model.

    Parameters
    ----------
    result : DesignResult
    max_joints : int
        Chains with more joints return None (trigsimp grows fast with n).
    symbolic_beta : bool
        Keep beta a symbol (``CompactModel.beta``) instead of the design's.
    solve : {"ldl", "adjugate"}, optional
        How M^-1 enters E and D (default: adjugate for n <= 3).
    check : bool
        Compare with ``result.dynamics`` at seeded random points of the
        operating box (always on in dracon; off only for tests of the check).

    Returns
    -------
    CompactModel or None

    Raises
    ------
    DraconError
        If the compact expressions differ from the model by more than 1e-9
        (relative) anywhere on the sample.
    """
    n = result.dynamics.n
    if n > max_joints:
        return None
    b = _base(result)
    solve = solve or _default_solve(n)
    if solve == "adjugate" and b.adj is None:
        solve = "ldl"
    if symbolic_beta:
        beta = ca.SX.sym("beta", n)
        binv = ca.diag(1.0 / beta)
    else:
        beta = None
        binv = ca.diag(ca.DM(1.0 / np.asarray(result.beta, float)))
    if solve == "ldl":
        from dracon.design.dynamics import spd_solve

        Minv = spd_solve(b.M, ca.SX.eye(n))
        E = binv @ Minv - ca.SX.eye(n)
        D = -binv @ spd_solve(b.M, b.c + b.g)
    elif solve == "adjugate":
        E = binv @ (b.adj / b.det) - ca.SX.eye(n)
        D = -binv @ (b.adj_rhs / b.det)
    else:
        raise DraconError(f"compact model: unknown solve {solve!r}")
    cm = CompactModel(b.q, b.dq, beta, b.M, b.g, b.c, E, D, solve)
    if check:
        check_equivalence(result, cm)
    return cm


def _rel_err(a, b):
    """Largest normwise relative difference per point: a, b (m, k) arrays."""
    scale = np.maximum(np.max(np.abs(b), axis=1), 1e-300)
    return np.max(np.abs(a - b), axis=1) / scale


def check_equivalence(result, cm, points=_N_CHECK, seed=0, rtol=_RTOL):
    """Raise DraconError unless compact E, D, M match the model on a sample.

    Differences are taken normwise per point (max over entries, relative to
    the largest entry of the model's value there).

    Returns
    -------
    float
        The largest relative difference found.
    """
    dyn = result.dynamics
    n = dyn.n
    rng = np.random.default_rng(seed)
    # the (q, dq) part of the operating set, read from the design itself
    qlo, qhi = (np.asarray(b, float) for b in result.design.q_box)
    dlo, dhi = (np.asarray(b, float) for b in result.design.dq_box)
    Q = rng.uniform(qlo, qhi, (points, n))
    DQ = rng.uniform(dlo, dhi, (points, n))
    beta = np.asarray(result.beta, float)
    B = np.tile(beta, (points, 1))
    ins = [cm.q, cm.dq] + ([cm.beta] if cm.beta is not None else [])
    f = ca.Function("compact", ins, [ca.vec(cm.E), cm.D, ca.vec(cm.M)]).map(points)
    args = [Q.T, DQ.T] + ([B.T] if cm.beta is not None else [])
    E1, D1, M1 = (np.array(v).T for v in f(*args))
    E0 = np.array(dyn.E.map(points)(Q.T, B.T))
    E0 = np.stack([E0[:, k * n:(k + 1) * n].T.ravel() for k in range(points)])  # column-major vec
    D0 = np.array(dyn.D.map(points)(Q.T, DQ.T, B.T)).T
    M0 = np.array(dyn.M.map(points)(Q.T))
    M0 = np.stack([M0[:, k * n:(k + 1) * n].T.ravel() for k in range(points)])
    worst = 0.0
    for name, a, b0 in (("E", E1, E0), ("D", D1, D0), ("M", M1, M0)):
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b0))):
            raise DraconError(f"compact model: non-finite {name} on the check sample")
        err = _rel_err(a, b0)
        worst = max(worst, float(err.max()))
        if err.max() > rtol:
            k = int(err.argmax())
            raise DraconError(f"compact model: {name} differs from the derived model by {err.max():.3g} "
                              f"(relative, > {rtol:g}) at q={Q[k].tolist()}, dq={DQ[k].tolist()}")
    return worst


def difference_expressions(result, cm, X):
    """The compact graph minus the derived one, as expressions of X = [q, dq, r].

    Parameters
    ----------
    result : DesignResult
    cm : CompactModel
        Built for the design's beta (``symbolic_beta=False``).
    X : casadi.SX
        (3n, 1) symbol of the operating set.

    Returns
    -------
    dict of str -> casadi.SX
        ``"E"``: (n^2, 1) E_c - E_d, ``"M"``: (n^2, 1) M_c - M_d, ``"D"``:
        (n, 1) D_c - D_d (column-major vec for the matrices).
    """
    dyn = result.dynamics
    n = dyn.n
    q, dq = X[:n], X[n:2 * n]
    Ec, Dc, Mc = ca.substitute([cm.E, cm.D, cm.M], [cm.q, cm.dq], [q, dq])
    beta = ca.DM(np.asarray(result.beta, float))
    return {"E": ca.vec(Ec - dyn.E(q, beta)), "M": ca.vec(Mc - dyn.M(q)), "D": Dc - dyn.D(q, dq, beta)}
