"""Certified maxima of norms of E = beta^-1 M(x)^-1 - I without a symbolic inverse.

Structured path of the float arithmetic for the matching matrix of (2-4) on
arms with many joints. The symbolic inverse of the derived graph (an LDL^T
in SX) grows with n^3 and its interval enclosures with it; here only the
entries of M (a small trigonometric polynomial per entry) go through the
float tape, and the inverse is enclosed numerically per cell:

1. ``[M]`` on the cell: the float engine's affine enclosure of the entries
   of M, intersected with their mean-value form ``M(c) + sum_t [dM/dx_t]
   (x_t - c_t)``; ``[dM/dx_t]`` from the same value+Jacobian tape.
2. ``[M^-1]`` on the cell (Krawczyk-type): with any float matrix ``C``
   (here the float inverse of the midpoint) and ``[R] = I - C [M]`` in
   outward-rounded interval arithmetic, ``r = || |[R]| ||_inf < 1``
   proves every ``M`` in ``[M]`` nonsingular, and for each of them ``M^-1 =
   C + R M^-1`` with ``||M^-1||_inf <= ||C||_inf / (1 - r)``, so every entry
   of ``M^-1 - C`` is at most ``r ||C||_inf / (1 - r)`` in magnitude; that
   box ``X0`` is then narrowed by ``X <- X ∩ (C + [R] X)`` (six times on
   cells: each contraction gains a factor about ``r`` on the uniform start,
   which the small entries of ``M^-1`` need; twice at points, where ``r``
   is of the order of the rounding), which keeps ``M^-1`` in ``X`` because
   ``M^-1 = C + R M^-1`` with ``R in [R]``, ``M^-1 in X``.
2'. Where that test fails on a cell whose ``M(c)`` is ill-conditioned (the
   hull ``[M]`` loses the correlation between its entries), the centred form
   of :func:`centred_inverse`: ``M`` in the frame of the Cholesky factor of
   ``M(c)``, ``T M(x) T^T = I + S_0 + sum_t [T dM/dx_t T^T] (x_t - c_t)``,
   positive definite on the cell by a vertex test of the affine part and
   Weyl's inequality for the rest, and ``M^-1 = T^T (I + S)^-1 T`` to second
   order (its own docstring gives the argument). Where the entries of M are
   trigonometric polynomials (revolute joints), its input is the
   second-order Taylor form of :meth:`MatrixEnclosure.taylor_centre`: the
   exact ``dM/dx_t`` at the centre (so the vertex test sees the first-order
   part without widening), the exact Hessian at the centre applied in the
   frame, and a third-order remainder; otherwise ``[dM/dx_t]`` over the cell
   (first order).
3. ``E`` on the cell: the direct enclosure ``beta^-1 [M^-1] - I``
   intersected with the mean-value form ``E(c) + sum_t [G_t] (x_t - c_t)``,
   ``G_t = dE/dx_t = -beta^-1 M^-1 (dM/dx_t) M^-1`` enclosed by
   ``-beta^-1 [M^-1] [dM/dx_t] [M^-1]``, and ``E(c)`` by step 2 at the
   centre (a point, so a tight enclosure).
4. The objective: ``y_r = sum_ij W_rij |E_ij|`` (``W >= 0``: one entry,
   a row sum, a weighted row sum) or ``sqrt(sum_ij E_ij^2)`` (Frobenius),
   from the interval entries by the interval rules.

Soundness argument
------------------
Every arithmetic step uses :mod:`dracon.verify.certify.float_ops` (each
result rounded outward by a bound on the error of the float operation), so
each interval computed contains the exact value of the real operation on
any points of its operands. Step 1 is the float engine's enclosure (its own
argument, :mod:`dracon.verify.certify.float_engine`); the mean-value form
of M needs M to be C^1 on the cell: the graph of M is checked to have no
jumps or kinks (``smooth`` of its kernel) and a finite enclosure of every
node shows every operation in its domain. Step 2: for a fixed ``M`` in
``[M]``, ``R = I - C M`` lies in ``[R]``, so ``||R||_inf <= r < 1``, hence
``C M = I - R`` is invertible (Neumann series), so is ``M``, and ``M^-1 =
(I - R)^-1 C``, whose norm is at most ``||C|| / (1 - r)``; ``M^-1 - C = R
M^-1`` bounds each entry by ``||R||_inf ||M^-1||_inf``. Where ``r >= 1`` or
anything is not finite, the enclosure is the whole line (inf), never a
guess. Step 3: on the convex cell every ``M(x)`` is invertible (step 2 on
the cell), so ``E`` is C^1 there with the derivative given, and the mean
value theorem per entry gives ``E_ij(x) = E_ij(c) + sum_t G_t,ij(xi)
(x_t - c_t)`` for some ``xi`` of the cell, where ``M(xi)^-1`` lies in
``[M^-1]`` and ``dM/dx_t(xi)`` in ``[dM/dx_t]``. The intersection of two
sound enclosures is sound. Step 4 is interval arithmetic on the entries.

*Products.* Interval matrix products use the midpoint-radius form: for
``A in a +- ra``, ``B in b +- rb`` (entrywise), ``A B - a b = (A - a) B + a
(B - b)``, so ``|A B - a b| <= ra (|b| + rb) + |a| rb``. The products are
float matrix products (BLAS, any order of summation): a dot product of
``p`` terms is off by at most ``gamma_p |x|.|y|`` with ``gamma_p = p u /
(1 - p u)``, ``u = 2^-53``, plus at most ``2^-1075`` per term in underflow
(Higham, Accuracy and Stability of Numerical Algorithms, 3.1). Hence the
computed ``m = fl(a b)`` has ``|a b - m| <= gamma_p fl(|a| |b|) (1 +
gamma_p) + p 2^-1075``, and the computed nonnegative ``t2 =
fl(|a| rb + ra (|b| + rb))`` is at least ``(1 - gamma_{p+2})`` times its
exact value. With ``g = 2 (p + 4) u`` (larger than every gamma used and
their products' excess for p < 10^6), ``rad = (t2 + g t3) (1 + 2 g) + p
2^-1000``, rounded up, covers both, and ``m -+ rad`` rounded outward
encloses every product ``A B``. The midpoints are doubles and the radii are
rounded up from ``max(hi - a, a - lo)``, so ``[lo, hi]`` lies in ``a +- ra``.

*Monotonicity.* Where every ``E_ij`` with ``W_rij > 0`` has a certain sign
``s_ij`` on the cell, ``dy_r/dx_t = sum W_rij s_ij G_t,ij``; a certain sign of
that enclosure moves the cell to the face holding its maximum (the float
engine's rule, sound because ``y_r`` is then C^1 on the cell).

*Attained values* are lower ends of point enclosures (step 2 at a point)
and the branch and bound's witness is re-evaluated in CasADi floats on the
derived graph (the symbolic LDL^T inverse), which must lie in the point
enclosure: an independent check of steps 1-4 at every witness.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import casadi as ca
import numpy as np

from dracon.verify.certify import float_ops, trigpoly
from dracon.verify.certify.float_affine import run_affine
from dracon.verify.certify.float_tape import CellBounds, FloatFunction

__all__ = ["InverseProblem", "MatrixEnclosure", "PDResult", "centred_inverse", "certify_pd", "imatmul",
           "inverse_enclosure"]

_INF = math.inf
_REFINE = 6  # contractions X <- X ∩ (C + [R] X): the small entries of M^-1 need several
_POINT_REFINE = 2
_U = 2.0 ** -53  # unit roundoff of float64
_ETA = 2.0 ** -1000  # covers underflow in a product (each at most 2^-1075 off)


class _Derivatives(list):
    """The ``[G_t]`` of :meth:`InverseProblem.enclose_E` (a list), carrying ``split_hint``: the
    ``hint`` of :meth:`MatrixEnclosure.inverse_on_cells` for :meth:`InverseProblem.split_score`."""

    def __init__(self, hint):
        super().__init__()
        self.split_hint = hint


class _Kern:
    smooth = True

    def __init__(self, sel):
        self.sel = tuple(sel)


def imatmul(A, B):
    """Interval (k, p, p) product of interval matrices ``A @ B`` (outward).

    Midpoint-radius form (three float matrix products, see the module
    docstring, *Products*): with ``A = a +- ra``, ``B = b +- rb``, every
    product of members lies in ``a b +- (|a| rb + ra (|b| + rb))``.
    """
    (alo, ahi), (blo, bhi) = A, B
    p = alo.shape[-1]
    gam = 2.0 * (p + 4) * _U
    with np.errstate(all="ignore"):
        a, b = 0.5 * (alo + ahi), 0.5 * (blo + bhi)
        # the midpoints are doubles; the radii cover the ends (rounded up)
        ra = float_ops.round_up(np.maximum(ahi - a, a - alo))
        rb = float_ops.round_up(np.maximum(bhi - b, b - blo))
        m = a @ b
        t2 = np.abs(a) @ rb + ra @ (np.abs(b) + rb)
        t3 = np.abs(a) @ np.abs(b)
        rad = float_ops.round_up((t2 + gam * t3) * (1.0 + 2.0 * gam) + _ETA * p)
        lo, hi = float_ops.round_down(m - rad), float_ops.round_up(m + rad)
    bad = ~(np.isfinite(lo) & np.isfinite(hi))
    return np.where(bad, -_INF, lo), np.where(bad, _INF, hi)


def _upsum(x, axis):
    """An upper bound of the exact sum of nonnegative doubles along ``axis``."""
    x = np.moveaxis(x, axis, 0)
    s = np.zeros(x.shape[1:])
    for t in x:
        s = float_ops.round_up(s + t)
    return s


def _mag(lo, hi):
    return np.maximum(np.abs(lo), np.abs(hi))


def _mig(lo, hi):
    return np.where(lo >= 0, lo, np.where(hi <= 0, -hi, 0.0))


def _inverse(A, refine=_REFINE):
    return inverse_enclosure(A, refine)[0]


def _scaled_radius(Rm, C):
    """(k, n, n) bounds of ``|M^-1 - C|`` from a scaled Krawczyk test (inf where it fails).

    ``Rm`` (k, n, n) bounds ``|R|``, ``R = I - C M``. For any positive
    vector ``v`` with ``|R| v <= r_v v`` and ``r_v < 1`` (here ``v`` from a
    few power steps on ``|R|``: a heuristic, any positive ``v`` is sound):
    ``M`` is nonsingular (``M y = 0`` gives ``y = R y``, so ``t = max_i
    |y_i| / v_i`` has ``t <= r_v t``), and column ``j`` of ``Y = M^-1``,
    ``y = c_j + R y``, has ``|y_i| <= |C_ij| + t_j r_v v_i``, so ``t_j <=
    max_i (|C_ij| / v_i) / (1 - r_v)`` and ``|Y_ij - C_ij| = |(R y)_i| <=
    r_v v_i t_j``. With ``v = 1`` this is the unscaled test; the scaling
    helps where the rows of ``|R|`` differ in size (ill-conditioned M).
    """
    k, n, _ = Rm.shape
    with np.errstate(all="ignore"):
        fin = np.all(np.isfinite(Rm), axis=(1, 2))
        Rf = np.where(fin[:, None, None], Rm, 0.0)
        v = np.ones((k, n))
        for _ in range(8):
            v = np.einsum("kij,kj->ki", Rf, v)
            v = v / np.maximum(np.max(v, axis=1, keepdims=True), 1e-300) + 1e-3
        Rv = _upsum(float_ops.round_up(Rm * v[:, None, :]), axis=2)  # >= (|R| v)_i
        rv = np.max(float_ops.round_up(Rv / v), axis=1)
        good = fin & (rv < 1.0)
        den = float_ops.round_down(1.0 - np.where(good, rv, 0.0))
        t = float_ops.round_up(np.max(float_ops.round_up(np.abs(C) / v[:, :, None]), axis=1) / den[:, None])
        rad = float_ops.round_up(float_ops.round_up(rv[:, None] * v)[:, :, None] * t[:, None, :])
    return np.where(good[:, None, None] & np.isfinite(rad), rad, _INF)


def inverse_enclosure(A, refine=_REFINE):
    """Enclosure of the inverses of every matrix of the interval (k, n, n) ``A``
    (step 2 of the module docstring); rows where it fails are (-inf, inf).
    ``refine``: how many contractions ``X <- X ∩ (C + [R] X)``.

    Returns
    -------
    X : (lo, hi) of (k, n, n)
    ok : (k,) bool
        Where the Krawczyk test ``r < 1`` held (and everything was finite).
    """
    alo, ahi = A
    k, n, _ = alo.shape
    eye = np.eye(n)
    with np.errstate(all="ignore"):
        mid = 0.5 * (alo + ahi)
        ok = np.all(np.isfinite(alo) & np.isfinite(ahi), axis=(1, 2))
        mid = np.where(ok[:, None, None], mid, eye)
        try:
            C = np.linalg.inv(mid)
        except np.linalg.LinAlgError:  # some midpoint singular: one at a time
            C = np.empty_like(mid)
            for j in range(k):
                try:
                    C[j] = np.linalg.inv(mid[j])
                except np.linalg.LinAlgError:
                    C[j], ok[j] = eye, False
        ok &= np.all(np.isfinite(C), axis=(1, 2))
        C = np.where(ok[:, None, None], C, eye)
        clo, chi = imatmul((C, C), A)
        R = (float_ops.round_down(eye - chi), float_ops.round_up(eye - clo))
        Rm = _mag(*R)
        r = np.max(_upsum(Rm, axis=2), axis=1)
        cn = np.max(_upsum(np.abs(C), axis=2), axis=1)
        den = float_ops.round_down(1.0 - np.minimum(r, 0.5 + 0.5 * r))
        eps = np.where((r < 1.0)[:, None, None], float_ops.round_up(float_ops.round_up(r * cn) / den)[:, None, None],
                       _INF)
        eps = np.minimum(eps, _scaled_radius(Rm, C))
        ok &= np.all(eps < _INF, axis=(1, 2))
        X = (float_ops.round_down(C - eps), float_ops.round_up(C + eps))
        for _ in range(refine):
            ylo, yhi = float_ops.add((C, C), imatmul(R, X))
            X = (np.maximum(X[0], ylo), np.minimum(X[1], yhi))
        good = ok[:, None, None] & np.isfinite(X[0]) & np.isfinite(X[1])
    return (np.where(good, X[0], -_INF), np.where(good, X[1], _INF)), np.all(good, axis=(1, 2))


# -- centred (congruence) form: nonsingularity and M^-1 on ill-conditioned cells ----------------

_VERTEX_DIMS = 7  # at most 2^7 vertices per cell; with more active dimensions the test is not tried
#: condition number of M(c) above which a cell whose hull fails the Krawczyk test gets the centred form
CENTRED_COND = 100.0
_CENTRED_CHUNK = 512  # cells per call of centred_inverse (memory: 2^n vertex matrices per cell)


def _mid_rad(A):
    """Double midpoints and radii rounded up, so that ``[lo, hi]`` lies in ``mid +- rad``."""
    lo, hi = A
    with np.errstate(all="ignore"):
        m = 0.5 * (lo + hi)
        return m, float_ops.round_up(np.maximum(hi - m, m - lo))


def _symmetric(A):
    """``[A]`` intersected with its transpose: sound where every member that matters is symmetric;
    the midpoints of the result are then exactly symmetric."""
    lo, hi = A
    return np.maximum(lo, np.swapaxes(lo, -1, -2)), np.minimum(hi, np.swapaxes(hi, -1, -2))


def _norm2_up(N):
    """(k,) upper bounds of ``||N||_2`` for nonnegative (k, p, p) ``N``: ``sqrt(||N||_1 ||N||_inf)``."""
    r1 = np.max(_upsum(N, axis=1), axis=1)
    ri = np.max(_upsum(N, axis=2), axis=1)
    return float_ops.round_up(np.sqrt(float_ops.round_up(r1 * ri)))


def _centred_enclosure(T, Tt, S0, K, D, Smag, m, qrad=None):
    """Step 2 of :func:`centred_inverse`: ``T^T T - T^T S_0 T - sum_t K_t d_t +- qrad +- u_i u_j / m``,
    intersected with ``+- ||T e_i|| ||T e_j|| / m`` ((lo, hi) of (k, p, p); meaningful where ``m`` is the
    certified lower bound of ``lambda_min(I + S)`` on the cell; ``qrad`` (k, p, p) bounds the quadratic
    term's ``|T^T B(x) T|``, if any)."""
    p = T.shape[-1]
    with np.errstate(all="ignore"):
        X = _prod(Tt, T, 0.0, np.abs(Tt) @ np.abs(T), p)
        X = float_ops.sub(X, _mulp(_pmul(Tt, S0), T))
        for Kt, (dlo, dhi) in zip(K, D):
            X = float_ops.sub(X, float_ops.mul(Kt, (dlo[:, None, None], dhi[:, None, None])))
        if qrad is not None:
            X = (float_ops.round_down(X[0] - qrad), float_ops.round_up(X[1] + qrad))
        # |S T e_i| <= |S| |T| e_i entrywise; the float product of nonnegatives is at least
        # (1 - gamma_p) times the exact one (Higham 3.1), so the factor covers it
        w = float_ops.round_up(np.einsum("kij,kjl->kil", Smag, np.abs(T)) * (1 + 4 * (p + 2) * _U) + 1e-300)
        u = float_ops.round_up(np.sqrt(_upsum(float_ops.round_up(w * w), axis=1)))  # (k, p) >= ||S T e_i||_2
        rem = float_ops.round_up(float_ops.round_up(u[:, :, None] * u[:, None, :]) / m[:, None, None])
        X = (float_ops.round_down(X[0] - rem), float_ops.round_up(X[1] + rem))
        tn = float_ops.round_up(np.sqrt(_upsum(float_ops.round_up(T * T), axis=1)) * (1 + 4 * _U))  # ||T e_i||
        cs = float_ops.round_up(float_ops.round_up(tn[:, :, None] * tn[:, None, :]) / m[:, None, None])
        return np.maximum(X[0], -cs), np.minimum(X[1], cs)


def _float_cholesky(A):
    """Float Cholesky factorization of the symmetric (K, p, p) ``A``, vectorized over K, never raising.

    Returns
    -------
    L : (K, p, p) lower triangular
    ok : (K,) bool
        Where it ran to completion (every pivot positive and finite).
    """
    K, p, _ = A.shape
    L = np.zeros_like(A)
    ok = np.ones(K, dtype=bool)
    with np.errstate(all="ignore"):
        for j in range(p):
            piv = A[:, j, j] - np.sum(L[:, j, :j] ** 2, axis=1)
            ok &= np.isfinite(piv) & (piv > 0)
            L[:, j, j] = np.sqrt(np.where(piv > 0, piv, 1.0))
            if j + 1 < p:
                dot = np.einsum("kil,kl->ki", L[:, j + 1:, :j], L[:, j, :j])
                L[:, j + 1:, j] = (A[:, j + 1:, j] - dot) / L[:, j, j][:, None]
    return L, ok


def _shifted_pd(B, mu):
    """(K,) bool, certain: ``lambda_min(B) > mu + s`` for the symmetric double (K, p, p) ``B``, and
    the (K,) slack ``s`` (Rump's test, Verification of positive definiteness, BIT 46, 2006).

    ``A = fl(B - mu I)`` (its diagonal off by at most ``2 u |A_ii|``); where
    the float Cholesky factorization of ``A`` runs to completion, ``L L^T =
    A + dA`` with ``|dA| <= gamma_{p+1} |L| |L|^T`` (Higham, Accuracy and
    Stability of Numerical Algorithms, Thm 10.3, any order of the inner
    products), so ``||dA||_2 <= gamma tr(L L^T) <= gamma tr(A) / (1 -
    gamma)``; ``L L^T`` is positive semidefinite, hence ``lambda_min(B) >=
    mu - gamma tr(A) / (1 - gamma) - 2 u max_i |A_ii|``; ``s`` is that
    slack, rounded up.
    """
    K, p, _ = B.shape
    gam = 2.0 * (p + 2) * _U
    with np.errstate(all="ignore"):
        A = B - mu[:, None, None] * np.eye(p)
        _, ok = _float_cholesky(A)
        dg = np.abs(np.diagonal(A, axis1=1, axis2=2))
        tr = _upsum(dg, axis=1)
        slack = float_ops.round_up(float_ops.round_up(gam * tr) / (1.0 - gam) + 2.0 * _U * np.max(dg, axis=1) + 1e-300)
        ok &= np.all(np.isfinite(B), axis=(1, 2)) & np.isfinite(slack)
    return ok, slack


def _pmul(T, B):
    """Point (k, p, p) ``T`` times interval ``B`` (outward): ``T b +- (|T| rb + g |T| |b|)``
    (the rounding of the float products as in :func:`imatmul`, without its ``ra`` terms)."""
    b, rb = _mid_rad(B)
    return _prod(T, b, np.abs(T) @ rb, np.abs(T) @ np.abs(b), T.shape[-1])


def _mulp(B, T):
    """Interval ``B`` times point (k, p, p) ``T`` (outward)."""
    b, rb = _mid_rad(B)
    return _prod(b, T, rb @ np.abs(T), np.abs(b) @ np.abs(T), T.shape[-2])


def _prod(a, b, t2, t3, q):
    gam = 2.0 * (q + 4) * _U
    with np.errstate(all="ignore"):
        m = a @ b
        rad = float_ops.round_up((t2 + gam * t3) * (1.0 + 2.0 * gam) + _ETA * q)
        lo, hi = float_ops.round_down(m - rad), float_ops.round_up(m + rad)
    bad = ~(np.isfinite(lo) & np.isfinite(hi))
    return np.where(bad, -_INF, lo), np.where(bad, _INF, hi)


def centred_inverse(Mc, dM, d, quad=None):
    """Enclosure of ``M(x)^-1`` on cells from a centred form of M in the frame of its Cholesky factor at the centre.

    With ``T ~ L^-1``, ``L L^T ~ M(c)`` (floats; any nonsingular ``T`` is
    sound), ``T M(x) T^T = I + S(x)``, ``S(x) = S_0 + sum_t A_t (x_t - c_t)``,
    ``S_0 = T M(c) T^T - I`` and, entry by entry (mean value theorem), ``A_t``
    in ``[A_t] = T [dM/dx_t] T^T`` (intervals over the cell). Unlike the hull
    ``[M]``, this keeps each direction's structure, and the frame removes M's
    conditioning from the test:

    1. *Positive definiteness.* ``F(d) = I + mid S_0 + sum_t mid A_t d_t`` is
       affine in ``d = x - c``, so on the box of ``d`` (the convex hull of its
       ``2^n`` vertices) ``lambda_min(F)`` is at least its minimum over the
       vertices (``lambda_min`` is concave), each bounded below by
       :func:`_certified_eigmin` (the float rounding of ``F`` at the vertex
       added to the perturbation). The rest, ``S_0 - mid S_0 + sum_t (A_t -
       mid A_t) d_t``, has 2-norm at most ``e = ||rad S_0 + sum_t rad A_t
       |d_t| ||_2``. So ``lambda_min(I + S(x)) >= m = min_v lambda_v - e``; if
       ``m > 0``, every ``M(x)`` of the cell is positive definite (``T M T^T``
       PD makes ``T`` nonsingular; a congruence).
    2. *Inverse.* ``M^-1 = T^T Z T``, ``Z = (I + S)^-1``, ``||Z||_2 <= 1/m``,
       and ``Z = I - S + S Z S``, so ``M^-1 = T^T T - T^T S_0 T - sum_t (T^T
       A_t T) d_t + R`` with ``R_ij = (S T e_i)^T Z (S T e_j)``, ``|R_ij| <=
       u_i u_j / m``, ``u_i >= ||S T e_i||_2`` from ``|S| <= |[S_0]| + sum_t
       |[A_t]| |d_t|``; also ``|M^-1_ij| <= ||T e_i|| ||T e_j|| / m``
       (Cauchy-Schwarz). Their intersection is returned.

    Parameters
    ----------
    Mc : (lo, hi) of (k, p, p)
        Enclosures of ``M(c)`` at the centres (point enclosures).
    dM : list of n (lo, hi) of (k, p, p), or None
        Enclosures of ``dM/dx_t`` over each cell (None: ``x_t`` fixed in every cell).
    d : (lo, hi) of (k, n)
        Enclosures of ``x - c`` over each cell.
    quad : list of (w, (lo, hi) of (k, p, p)), optional
        A second-order term: every ``M(x)`` is ``M_0 + sum_t A'_t d_t +
        sum_l H_l w_l(x)`` with ``M_0`` in ``Mc``, ``A'_t`` in ``dM[t]``,
        ``H_l`` in the given (point) enclosures and ``|w_l(x)| <= w`` ((k,)
        arrays; :meth:`MatrixEnclosure.taylor_centre`: ``H_l`` the Hessian
        entries ``d^2 M / dx_t dx_u (c)`` and ``w`` ``r_t r_u`` or
        ``r_t^2 / 2``). Its part of ``S``, ``sum_l (T H_l T^T) w_l``, has
        2-norm at most ``sum_l || |[T H_l T^T]| ||_2 w`` (added to ``e``)
        and modulus at most ``sum_l |[T H_l T^T]| w`` entrywise (added to
        ``|S|``), and its part of step 2's ``-T^T S T``, ``-sum_l T^T (T H_l
        T^T) T w_l``, lies within ``+- sum_l |[T^T [T H_l T^T] T]| w``
        (added to the enclosure): the frame is applied to each point ``H_l``
        before any modulus is taken, which keeps the signs inside it.

    Returns
    -------
    X : (lo, hi) of (k, p, p)
        ``(-inf, inf)`` where step 1 failed.
    m : (k,) array
        The certified ``m`` (``-inf`` where not proved).
    sens : (k, n) array
        ``|| |[A_t]| ||_inf |x_t - c_t|``: how much each direction adds to
        ``S`` (a bisection score; 0 for fixed dimensions).
    """
    act = [t for t in range(len(dM)) if dM[t] is not None]
    with np.errstate(all="ignore"):
        ok, T, Tt, S0 = _cholesky_frame(Mc, len(act) <= _VERTEX_DIMS)
        S0m, S0r = _mid_rad(S0)
        rd = float_ops.round_up(np.maximum(-d[0], d[1]))  # (k, n) >= |x_t - c_t|
        Am, K, Smag, e, sens = _frame_terms(T, Tt, dM, act, rd, S0, S0r)
        qrad = None if not quad else np.zeros_like(T)
        for w, H in quad or ():
            B = _mulp(_pmul(T, H), Tt)
            Bm = _mag(*B)
            w = float_ops.round_up(w)[:, None, None]
            e = float_ops.round_up(e + float_ops.round_up(_norm2_up(Bm) * w[:, 0, 0]))
            Smag = float_ops.round_up(Smag + float_ops.round_up(Bm * w))
            qrad = float_ops.round_up(qrad + float_ops.round_up(_mag(*_mulp(_pmul(Tt, B), T)) * w))
        lam = _vertex_eigmin(S0m, Am, [(d[0][:, t], d[1][:, t]) for t in act], np.where(ok & (e < 1.0), e, 2.0))
        m = float_ops.round_down(lam - e)
        ok &= np.isfinite(m) & (m > 0)
        X = _centred_enclosure(T, Tt, S0, K, [(d[0][:, t], d[1][:, t]) for t in act], Smag, np.where(ok, m, 1.0),
                               qrad)
        good = ok[:, None, None] & np.isfinite(X[0]) & np.isfinite(X[1])
    return (np.where(good, X[0], -_INF), np.where(good, X[1], _INF)), np.where(ok, m, -_INF), sens


def _cholesky_frame(Mc, ok):
    """(ok (k,), T, T^T, [S_0] = T [Mc] T^T - I) of :func:`centred_inverse`: ``T`` the float inverse of
    the float Cholesky factor of the midpoint of ``Mc`` (any nonsingular ``T`` is sound), ``ok`` where the
    factorization ran (and ``ok`` was given True)."""
    Mlo, Mhi = Mc
    eye = np.eye(Mlo.shape[1])
    A0 = 0.5 * (Mlo + Mhi)
    A0 = 0.5 * (A0 + np.swapaxes(A0, 1, 2))
    ok = np.all(np.isfinite(A0), axis=(1, 2)) & ok
    L, chol_ok = _float_cholesky(np.where(ok[:, None, None], A0, eye))
    ok &= chol_ok
    T = np.linalg.inv(np.where(ok[:, None, None], L, eye))
    Tt = np.ascontiguousarray(np.swapaxes(T, 1, 2))
    S0 = _mulp(_pmul(T, Mc), Tt)
    return ok, T, Tt, _symmetric((float_ops.round_down(S0[0] - eye), float_ops.round_up(S0[1] - eye)))


def _frame_terms(T, Tt, dM, act, rd, S0, S0r):
    """The first-order terms of :func:`centred_inverse` in the frame ``T``: the midpoints of ``[A_t] =
    T [dM/dx_t] T^T`` (list over ``act``), ``[K_t] = T^T [A_t] T``, the bound ``|S| <= |[S_0]| + sum_t
    |[A_t]| r_t`` (entrywise), ``e = || rad S_0 + sum_t rad A_t r_t ||_2`` (rounded up) and the (k, n)
    scores ``sens``."""
    Am, K, Smag, E = [], [], _mag(*S0), S0r.copy()
    sens = np.zeros((T.shape[0], len(dM)))
    for t in act:
        At = _symmetric(_mulp(_pmul(T, dM[t]), Tt))
        m_, r_ = _mid_rad(At)
        Am.append(m_)
        sens[:, t] = np.max(np.sum(_mag(*At), axis=2), axis=1) * rd[:, t]  # a heuristic: no rounding needed
        E = float_ops.round_up(E + float_ops.round_up(r_ * rd[:, t, None, None]))
        Smag = float_ops.round_up(Smag + float_ops.round_up(_mag(*At) * rd[:, t, None, None]))
        K.append(_mulp(_pmul(Tt, At), T))
    return Am, K, Smag, _norm2_up(E), sens


def _vertex_eigmin(S0m, Am, D, need):
    """(k,) certified lower bounds of ``min_v lambda_min(I + S0m + sum_t Am_t v_t)`` over the vertices
    ``v`` of the boxes ``D`` (-inf where not above ``need``).

    Trial levels ``mu = need + f (1 - need)``: ``f = 0.3`` first, then 0.6
    where it held and 0.08 where it did not; the largest that
    :func:`_shifted_pd` proves at every vertex of a cell gives its bound
    ``mu`` minus the slacks. The matrices at the vertices are computed in
    doubles, ``v @ Am`` a float matrix product of ``len(Am)`` terms: each
    entry off by at most ``g`` times ``|I + S0m| + sum_t |Am_t| |v_t|``
    (Higham 3.1), whose largest row sum (over every vertex: with ``|v_t| <=
    max(-lo_t, hi_t)``) bounds the 2-norm of the error, also subtracted.
    """
    k, p, _ = S0m.shape
    nt = len(Am)
    g = 2.0 * (nt + 4) * _U
    V = np.array([[(b >> j) & 1 for j in range(nt)] for b in range(2 ** nt)], dtype=bool)  # (nv, nt)
    nv = V.shape[0]
    dlo = np.stack([x[0] for x in D], axis=1) if nt else np.zeros((k, 0))
    dhi = np.stack([x[1] for x in D], axis=1) if nt else np.zeros((k, 0))
    vv = np.where(V[None], dhi[:, None, :], dlo[:, None, :])  # (k, nv, nt)
    Amk = np.stack(Am, axis=1).reshape(k, nt, p * p) if nt else np.zeros((k, 0, p * p))
    base = (np.eye(p) + S0m).reshape(k, 1, p * p)
    with np.errstate(all="ignore"):
        # the Cholesky test reads the lower triangle only: it certifies the symmetric matrix made of
        # it, within err of the exact F as every entry is (so F need not be exactly symmetric)
        F = (base + vv @ Amk).reshape(k, nv, p, p)
        vmax = np.maximum(np.abs(dlo), np.abs(dhi))[:, None, :]
        mag = (np.abs(base) + vmax @ np.abs(Amk)).reshape(k, p, p)
        # a float sum of p nonnegatives is at least (1 - p u) times the exact one: the factor covers it
        err = float_ops.round_up(np.max(np.sum(mag, axis=2), axis=1) * (g * (1 + g) * (1 + 4 * p * _U)) + 1e-300)

        def proved(f, rows):
            mu = need[rows] + f * (1.0 - need[rows])
            ok, slack = _shifted_pd(F[rows].reshape(-1, p, p), np.repeat(mu, nv))
            b = float_ops.round_down(mu - np.max(slack.reshape(-1, nv), axis=1) - err[rows])
            return np.all(ok.reshape(-1, nv), axis=1) & (b > need[rows]), b

        out = np.full(k, -_INF)
        rows = np.flatnonzero(need < 1.0)
        ok1, b1 = proved(0.3, rows)
        out[rows[ok1]] = b1[ok1]
        for f, sub in ((0.6, rows[ok1]), (0.08, rows[~ok1])):
            if sub.size:
                ok2, b2 = proved(f, sub)
                out[sub[ok2]] = b2[ok2]
    return out

def _taylor_forms(fun):
    """:class:`~dracon.verify.certify.trigpoly.TaylorForms` of the SX function ``fun`` (one column input,
    one column output), or None where its outputs are not trigonometric polynomials of the input (a
    prismatic joint, say)."""
    try:
        return trigpoly.TaylorForms(trigpoly.trig_polynomials(fun))
    except (ValueError, RuntimeError):  # RuntimeError: free symbols
        return None


def _inverse_zeros(M):
    """(p, p) bool: the entries of ``M(x)^-1`` that are 0 for every x by the block structure of M.

    Where the graph with an edge ``i - j`` for every entry ``M_ij`` that is
    not structurally zero falls into connected components, a permutation
    makes M block diagonal with one block per component, so (where M is
    invertible) ``M^-1`` is block diagonal with the same blocks: its entries
    between two components are exactly 0, and so are those of E and of its
    derivatives.
    """
    p = M.shape[0]
    comp = list(range(p))
    for i in range(p):
        for j in range(i):
            if not ca.SX(M[i, j]).is_zero() or not ca.SX(M[j, i]).is_zero():
                comp[_root(comp, i)] = _root(comp, j)
    r = np.array([_root(comp, i) for i in range(p)])
    return r[:, None] != r[None, :]


def _root(comp, i):
    """The representative of ``i`` in the union-find array ``comp``."""
    while comp[i] != i:
        i = comp[i]
    return i


class MatrixEnclosure:
    """Enclosures of a smooth symmetric matrix function ``M(x)`` on cells and at points (step 1).

    Parameters
    ----------
    M : casadi.SX
        (p, p) symmetric.
    x : casadi.SX
        (n, 1) symbols.
    affine : bool
        Run the value+Jacobian tape in affine arithmetic (else plain intervals).

    Raises
    ------
    ValueError
        If M is not square or has jumps or parameters.
    """

    def __init__(self, M, x, affine=True):
        M, x = ca.SX(M), ca.SX(x)
        p = M.shape[0]
        if M.shape != (p, p):
            raise ValueError("need a square M")
        self.p, self.n = p, int(x.numel())
        self.tri = [(i, j) for i in range(p) for j in range(i + 1)]
        self.fun = FloatFunction.from_expr(ca.vertcat(*[M[i, j] for i, j in self.tri]), x)
        self.kern = self.fun.kernel(tuple(range(len(self.tri))))
        if not self.kern.smooth or self.fun.n_params:
            raise ValueError("M has jumps or parameters: the structured inverse needs a smooth M(x)")
        self.affine = affine
        self._tri_fun = ca.Function("Mtri", [x], [ca.vertcat(*[M[i, j] for i, j in self.tri])])
        self._taylor, self._taylor_done = None, False

    @property
    def taylor(self):
        """Second-order Taylor forms of the entries from their exact trigonometric forms
        (:class:`~dracon.verify.certify.trigpoly.TaylorForms`; None where M is not a trigonometric
        polynomial of x): the centred form's input (:meth:`taylor_centre`). Built on first use
        (about a second on a 7-joint arm; never on an arm whose cells all pass the hull's test)."""
        if not self._taylor_done:
            self._taylor, self._taylor_done = _taylor_forms(self._tri_fun), True
        return self._taylor

    @taylor.setter
    def taylor(self, value):
        """None: the centred form from the first-order ``[dM/dx_t]`` over each cell instead."""
        self._taylor, self._taylor_done = value, True

    def matrix(self, vlo, vhi):
        """(k, p, p) interval M from the (nt, k) lower-triangle rows."""
        k = vlo.shape[1]
        lo, hi = np.zeros((k, self.p, self.p)), np.zeros((k, self.p, self.p))
        for e, (i, j) in enumerate(self.tri):
            lo[:, i, j] = lo[:, j, i] = vlo[e]
            hi[:, i, j] = hi[:, j, i] = vhi[e]
        return lo, hi

    def at_points(self, P):
        """(lo, hi) of (k, p, p): M at the (k, n) points."""
        return self.matrix(*self.kern.val.run(P.T.copy(), P.T.copy()))

    def on_cells(self, lo, hi):
        """M on each (k, n) cell: the affine enclosure intersected with the mean-value form.

        Returns
        -------
        M : (lo, hi) of (k, p, p)
        dM : list of n (lo, hi) of (k, p, p), or None for a dimension of width 0 in every cell
        c : (k, n) centres
        d : (lo, hi) of (k, n): outward enclosures of ``x - c``
        """
        k, n = lo.shape
        nt = len(self.tri)
        c = np.minimum(np.maximum(0.5 * (lo + hi), lo), hi)
        if self.affine:
            Flo, Fhi = run_affine(self.kern.full, lo.T.copy(), hi.T.copy(), n)
        else:
            Flo, Fhi = self.kern.full.run(lo.T.copy(), hi.T.copy())
        act = hi > lo
        with np.errstate(all="ignore"):
            d = (np.where(act, float_ops.round_down(lo - c), 0.0), np.where(act, float_ops.round_up(hi - c), 0.0))
            s = self.kern.val.run(c.T.copy(), c.T.copy())
            dM = []
            for t in range(n):
                rows = [nt + e * n + t for e in range(nt)]
                jt = (Flo[rows], Fhi[rows])
                dM.append(self.matrix(*jt) if act[:, t].any() else None)
                if act[:, t].any():
                    s = float_ops.add(s, float_ops.mul(jt, (d[0][:, t], d[1][:, t])))
            vlo, vhi = np.maximum(Flo[:nt], s[0]), np.minimum(Fhi[:nt], s[1])
            vlo = np.where(np.isfinite(s[0]), vlo, Flo[:nt])
            vhi = np.where(np.isfinite(s[1]), vhi, Fhi[:nt])
        return self.matrix(vlo, vhi), dM, c, d

    def taylor_centre(self, c, d):
        """Point ``[M(c)]`` widened by the third-order remainder, point ``[dM/dx_t(c)]`` and the Hessian
        term: the input of :func:`centred_inverse` from :attr:`taylor` (its argument).

        ``M(x) = M(c) + sum_t J_t d_t + sum_{t<=u} H_tu w_tu(x) + R_3`` entry by
        entry, ``J_t = dM/dx_t(c)``, ``H_tu = d^2 M / dx_t dx_u (c)``, ``w_tu =
        d_t d_u`` (``t < u``) and ``d_t^2 / 2`` (``t = u``), so ``|w_tu| <= r_t
        r_u`` (``r_t^2 / 2``) with ``r_t >= |d_t|``, and ``|R_3| <= r3``
        (:class:`~dracon.verify.certify.trigpoly.TaylorForms`). With ``[M_0] =
        [M(c)] +- r3``, every ``M(x)`` of the cell is ``M_0 + sum_t J_t d_t +
        sum H_tu w_tu`` with ``M_0`` in ``[M_0]``: what :func:`centred_inverse`
        needs of ``Mc``, ``dM`` and ``quad``. The first-order part is exact up
        to rounding (the vertex test sees it whole) and only terms of order
        ``r^2`` enter its radius.

        Parameters
        ----------
        c : (k, n) centres
        d : (lo, hi) of (k, n), enclosures of ``x - c`` (0 in a fixed dimension)

        Returns
        -------
        Mc : (lo, hi) of (k, p, p)
        J : list of n (lo, hi) of (k, p, p), None where ``d_t`` is 0 in every cell
        quad : list of (w (k,), (lo, hi) of (k, p, p))
        """
        r = float_ops.round_up(np.maximum(-d[0], d[1]))
        (vlo, vhi), (glo, ghi), (hlo, hhi), r3, _ = self.taylor.expand(c, r)
        Mc = self.matrix(float_ops.round_down(vlo - r3), float_ops.round_up(vhi + r3))
        # a dimension fixed in every cell, or one M does not depend on (exact forms), has no first-order term
        act = [bool(r[:, t].any() and self.taylor.depends[t]) for t in range(self.n)]
        J = [self.matrix(glo[t], ghi[t]) if act[t] else None for t in range(self.n)]
        quad = []
        for p_, (t, u) in enumerate(self.taylor.pairs):
            if act[t] and act[u]:
                w = float_ops.round_up(r[:, t] * r[:, u]) * (1.0 if t != u else 0.5)
                quad.append((w, self.matrix(hlo[p_], hhi[p_])))
        return Mc, J, quad

    def inverse_on_cells(self, lo, hi, centred=True):
        """``[M^-1]`` on each cell: the Krawczyk-type enclosure of the hull ``[M]``
        (:func:`inverse_enclosure`), and where it fails on a cell whose ``M(c)``
        has a condition number above :data:`CENTRED_COND`, the centred form
        (:func:`centred_inverse`; on well-conditioned M the hull's test holds
        where the centred one would, at a fraction of the cost).

        Returns
        -------
        X : (lo, hi) of (k, p, p)
        how : (k,) int8
            1 where the hull test held, 2 where only the centred one did, 0 where neither.
        cells : tuple
            What :meth:`on_cells` returned (``M``, ``dM``, ``c``, ``d``).
        hint : (k, n) array
            ``sens`` of :func:`centred_inverse` where it was tried, NaN elsewhere.
        """
        cells = self.on_cells(lo, hi)
        Mcell, dM, c, d = cells
        X, ok = inverse_enclosure(Mcell)
        how = np.where(ok, 1, 0).astype(np.int8)
        hint = np.full(lo.shape, np.nan)
        bad = np.flatnonzero(~ok) if centred else np.zeros(0, dtype=int)
        if bad.size:
            Mc = self.at_points(c[bad])
            with np.errstate(all="ignore"):
                lam = np.linalg.eigvalsh(np.where(np.isfinite(Mc[0]), 0.5 * (Mc[0] + Mc[1]), 0.0))
                cond = lam[:, -1] / lam[:, 0]
            sel = ~((cond > 0) & (cond <= CENTRED_COND))  # NaN and negative: tried too (and fail there)
            bad, Mc = bad[sel], (Mc[0][sel], Mc[1][sel])
        if bad.size:
            X = (X[0].copy(), X[1].copy())
            self.centred_fill(X, bad, c, d, dM, Mc, how, hint)
        return X, how, cells, hint

    def centred_fill(self, X, bad, c, d, dM, Mc=None, how=None, hint=None):
        """The centred form (:func:`centred_inverse`) on the cells ``bad``, written into ``X`` (and, when
        given, ``how`` = 2 where it held, 0 where not, ``hint`` its ``sens``), from the Taylor forms where
        M has them, else from ``dM`` over the cells and ``Mc`` (point enclosures of M at the ``bad``
        centres; computed here when None)."""
        for s0 in range(0, bad.size, _CENTRED_CHUNK):
            b, sl = bad[s0:s0 + _CENTRED_CHUNK], slice(s0, s0 + _CENTRED_CHUNK)
            db = (d[0][b], d[1][b])
            if self.taylor is not None:
                Mb, Jb, qb = self.taylor_centre(c[b], db)
            else:
                Mc = self.at_points(c[bad]) if Mc is None else Mc
                Mb, Jb, qb = (Mc[0][sl], Mc[1][sl]), [None if t is None else (t[0][b], t[1][b]) for t in dM], None
            (ylo, yhi), m, sens = centred_inverse(Mb, Jb, db, qb)
            X[0][b], X[1][b] = ylo, yhi
            if how is not None:
                how[b] = np.where(m > 0, 2, 0)
            if hint is not None:
                hint[b] = sens

    def centred_estimate(self, lo, hi, points=256, seed=0):
        """How many cells the centred test needs on the box, from the first-order variation of M alone.

        At ``points`` seeded points ``q`` of the box (floats, no
        certificate: an estimate), with ``A_t = L^-1 dM/dx_t L^-T`` (``L L^T =
        M(q)``) and cells shaped to them (widths ``w_t`` proportional to ``1 /
        ||A_t||_2``), the linear part ``I + sum_t A_t (x_t - q_t)`` stays
        positive definite on the cell ``q +- s w / 2`` exactly up to ``s = 1 /
        max_v (-lambda_min(sum_t A_t v_t w_t / 2))`` over the vertices ``v``
        (``lambda_min`` is concave), so covering the box at that density takes
        about the mean over ``q`` of ``prod_t (hi_t - lo_t) / (s w_t)`` cells.
        The remainder of the centred form (its ``[dM/dx_t]`` over the cell)
        needs more: a lower estimate.

        Returns
        -------
        cells : float
        pieces : tuple of float
            Median over the points of ``(hi_t - lo_t) / (s w_t)``: pieces per box dimension.
        """
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        n, p = self.n, self.p
        W = hi - lo
        act = np.flatnonzero(W > 0)
        if act.size == 0 or act.size > 12:
            return math.nan, tuple([math.nan] * n)
        Q = lo + W * np.random.default_rng(seed).random((points, n))
        Flo, Fhi = self.kern.full.run(Q.T.copy(), Q.T.copy())
        nt = len(self.tri)
        M = self.matrix(0.5 * (Flo[:nt] + Fhi[:nt]), 0.5 * (Flo[:nt] + Fhi[:nt]))[0]
        V = np.array([[1.0 if (b >> j) & 1 else -1.0 for j in range(act.size)] for b in range(2 ** act.size)])
        with np.errstate(all="ignore"):
            ok = np.all(np.isfinite(M), axis=(1, 2)) & (np.linalg.eigvalsh(np.where(np.isfinite(M), M, 0.0))[:, 0] > 0)
            T = np.linalg.inv(np.linalg.cholesky(np.where(ok[:, None, None], M, np.eye(p))))
            A = []
            for t in act:
                rows = [nt + e * n + t for e in range(nt)]
                J = self.matrix(0.5 * (Flo[rows] + Fhi[rows]), 0.5 * (Flo[rows] + Fhi[rows]))[0]
                A.append(T @ J @ np.swapaxes(T, 1, 2))
            A = np.stack(A, axis=1)  # (points, na, p, p)
            a = np.maximum(np.linalg.norm(A, ord=2, axis=(2, 3)), 1e-300)
            w = 1.0 / a  # (points, na)
            B = np.einsum("vt,kt,ktij->kvij", V, w / 2, A)
            worst = np.max(-np.linalg.eigvalsh(B)[:, :, 0], axis=1)
            s = np.where(worst > 0, 1.0 / worst, np.inf)
            pieces = np.maximum(W[act][None, :] / (s[:, None] * w), 1.0)
            cells = np.prod(pieces, axis=1)
        ok &= np.isfinite(cells)
        if not np.any(ok):
            return math.nan, tuple([math.nan] * n)
        out = np.ones(n)
        out[act] = np.median(pieces[ok], axis=0)
        return float(np.mean(cells[ok])), tuple(float(v) for v in out)

    def krawczyk_test(self, lo, hi, centred=True):
        """(k,) bool: M^-1 has a finite enclosure on the cell (the hull's Krawczyk test or, with
        ``centred``, the centred test held); (k, p, p) float M at the centres."""
        _, how, (_, _, c, _), _ = self.inverse_on_cells(lo, hi, centred)
        Mc = self.at_points(c)
        return how > 0, 0.5 * (Mc[0] + Mc[1])


@dataclass(frozen=True)
class PDResult:
    """What :func:`certify_pd` found.

    Attributes
    ----------
    verdict : str
        "pass" (proved on the whole box), "fail" (a point where it does not hold) or "undecided".
    work : int
        Cells bounded.
    witness : (n,) array or None
        The failing point.
    reason : str
        "converged", "budget", "time cap" or "witness".
    """

    verdict: str
    work: int
    witness: object
    reason: str


def _shifted(Mc, J, quad, shift, sign):
    """The centred form's input for ``sign (M - diag(shift))`` from M's (``shift``: (lo, hi) of (p,))."""
    D = (np.diag(shift[0])[None], np.diag(shift[1])[None])
    if sign > 0:
        S = float_ops.sub(Mc, (D[0], D[1]))
        return S, J, quad
    S = float_ops.sub((D[0], D[1]), Mc)
    neg = lambda z: None if z is None else (-z[1], -z[0])  # noqa: E731 - exact
    return S, [neg(z) for z in J], [(w, neg(H)) for w, H in quad or ()]


def certify_pd(Menc, lo, hi, shift, sign=1.0, work=100000, max_seconds=None, chunk=256):
    """Certify ``sign (M(x) - diag(shift)) > 0`` on the box ``[lo, hi]`` by bisection on the centred test.

    A cell is proved where :func:`centred_inverse` of the shifted centred
    form (:meth:`MatrixEnclosure.taylor_centre` where M has Taylor forms,
    else ``[dM/dx_t]`` over the cell) certifies ``m > 0``: every matrix of
    the cell is then positive definite. A cell that is not is split in two
    along the direction its ``sens`` score says adds most, unless the float
    ``lambda_min`` of ``sign (M(c) - diag(mid shift))`` at its centre is <= 0:
    then the centre is a witness and the answer is "fail". Cells are taken
    breadth first, ``chunk`` at a time, in a fixed order, so the answer and
    the work are the same on any machine.

    Parameters
    ----------
    Menc : MatrixEnclosure
    lo, hi : (n,) arrays
    shift : (lo, hi) of (p,) arrays
        An enclosure of the diagonal shift (e.g. ``L c_i`` rounded outward):
        the statement holds for every shift in it.
    sign : float
        +1: ``M > diag(shift)``; -1: ``diag(shift) > M``.
    work : int
        Most cells to bound.
    max_seconds : float, optional
        Clock cap, checked between batches.
    chunk : int

    Returns
    -------
    PDResult
    """
    t0 = time.perf_counter()
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    queue, cells = deque([(lo, hi)]), 0
    while queue:
        if cells >= work:
            return PDResult("undecided", cells, None, "budget")
        if max_seconds is not None and time.perf_counter() - t0 > max_seconds:
            return PDResult("undecided", cells, None, "time cap")
        batch = [queue.popleft() for _ in range(min(chunk, len(queue)))]
        L = np.array([b[0] for b in batch])
        H = np.array([b[1] for b in batch])
        cells += len(batch)
        _, dM, c, d = Menc.on_cells(L, H)
        if Menc.taylor is not None:
            Mc, J, quad = Menc.taylor_centre(c, d)
        else:
            Mc, J, quad = Menc.at_points(c), dM, None
        S, J, quad = _shifted(Mc, J, quad, shift, sign)
        _, m, sens = centred_inverse(S, J, d, quad)
        for j in np.flatnonzero(~(m > 0)):
            with np.errstate(all="ignore"):
                Sc = 0.5 * (S[0][j] + S[1][j])
                lam = np.linalg.eigvalsh(Sc)[0] if np.all(np.isfinite(Sc)) else math.nan
            if lam <= 0:
                return PDResult("fail", cells, c[j].copy(), "witness")
            score = sens[j] if np.all(np.isfinite(sens[j])) and np.any(sens[j] > 0) else (H[j] - L[j]) / np.maximum(hi - lo, 1e-300)
            t = int(np.argmax(score))
            mid = 0.5 * (L[j][t] + H[j][t])
            if not L[j][t] < mid < H[j][t]:
                return PDResult("undecided", cells, None, "budget")  # a cell too small to split
            a_hi, b_lo = H[j].copy(), L[j].copy()
            a_hi[t], b_lo[t] = mid, mid
            queue.extend([(L[j], a_hi), (b_lo, H[j])])
    return PDResult("pass", cells, None, "converged")


class InverseProblem:
    """Norms of ``E(x) = beta^-1 M(x)^-1 - I`` prepared for ``dracon.verify.certify.branch``.

    Behaves like a :class:`float_tape.FloatFunction` (``n``, ``m``,
    ``labels``, ``kernel``, ``eval_points``, ``eval_float``) with the
    structured batch evaluator of the module docstring.

    Parameters
    ----------
    M : casadi.SX
        (p, p) symmetric M(x).
    x : casadi.SX
        (n, 1) symbols (the box variables).
    beta : (p,) array_like
        Positive doubles.
    objective : casadi.SX
        (m, 1) the same objectives as expressions of ``x`` (the derived
        graph): CasADi's float values at witnesses come from it.
    weights : (m, p, p) array_like, optional
        ``y_r = sum_ij W_rij |E_ij|`` (W >= 0).
    frobenius : bool
        ``y = ||E||_F`` (m = 1) instead of ``weights``.

    Raises
    ------
    ValueError
        If M has jumps or kinks, beta is not positive, or the weights do not fit.
    """

    def __init__(self, M, x, beta, objective, weights=None, frobenius=False):
        M, x = ca.SX(M), ca.SX(x)
        p = M.shape[0]
        beta = np.asarray(beta, float).reshape(-1)
        if M.shape != (p, p) or beta.size != p or not np.all(beta > 0):
            raise ValueError("need a square M and a positive beta of its size")
        self.p, self.n = p, int(x.numel())
        self.Menc = MatrixEnclosure(M, x)
        #: use :func:`centred_inverse` on the cells where the hull's Krawczyk test fails
        self.centred = True
        self.zero = _inverse_zeros(M)
        self.frobenius = bool(frobenius)
        self.W = np.zeros((0, p, p)) if weights is None else np.asarray(weights, float)
        if self.W.ndim != 3 or self.W.shape[1:] != (p, p) or np.any(self.W < 0) or not np.all(np.isfinite(self.W)):
            raise ValueError("weights must be a finite nonnegative (m, p, p) array")
        self.m = self.W.shape[0] + int(self.frobenius)
        if self.m == 0:
            raise ValueError("no objective: give weights or frobenius=True")
        self.labels = [f"y[{r}]" for r in range(self.m)]
        obj = ca.SX(objective)
        if obj.numel() != self.m:
            raise ValueError(f"objective must have {self.m} entries")
        self._ffun = ca.Function("obj", [x], [ca.vec(obj)])
        self.binv = (float_ops.round_down(1.0 / beta), float_ops.round_up(1.0 / beta))
        self.beta = beta
        # float M and its Jacobian at points: the local search's (no certificate)
        tri = ca.vertcat(*[M[i, j] for i, j in self.Menc.tri])
        self._mjac = ca.Function("Mj", [x], [tri, ca.jacobian(tri, x)])

    @property
    def affine(self):
        """Entries of M and their Jacobian in affine arithmetic (True) or plain intervals."""
        return self.Menc.affine

    @affine.setter
    def affine(self, value):
        self.Menc.affine = value

    def krawczyk_test(self, lo, hi):
        """See :meth:`MatrixEnclosure.krawczyk_test` (what :func:`diagnose.diagnose_inverse` reads)."""
        return self.Menc.krawczyk_test(lo, hi, self.centred)

    # -- FloatFunction face ----------------------------------------------------

    def kernel(self, sel):
        sel = tuple(int(s) for s in sel)
        if any(not 0 <= s < self.m for s in sel):
            raise IndexError("output index out of range")
        return _Kern(sel)

    def index(self, label):
        return self.labels.index(label)

    def eval_points(self, X, output=None):
        """(k, len(sel)) enclosures of the objectives at the points ``X``."""
        X = np.atleast_2d(np.asarray(X, float))
        sel = list(range(self.m)) if output is None else list(np.atleast_1d(output))
        E = self._point_E(X)
        lo, hi = self.rows(E)
        return lo[:, sel], hi[:, sel]

    def eval_float(self, x):
        return np.asarray(self._ffun(np.asarray(x, float)), float).reshape(self.m)

    # -- enclosures ------------------------------------------------------------

    def _E_of(self, Minv):
        """beta^-1 M^-1 - I in intervals."""
        b = (self.binv[0][None, :, None], self.binv[1][None, :, None])
        elo, ehi = float_ops.mul(b, Minv)
        eye = np.eye(self.p)
        return self._exact_zeros((float_ops.round_down(elo - eye), float_ops.round_up(ehi - eye)))

    def _exact_zeros(self, A):
        """``A`` with the entries of ``M^-1`` that are zero by the block structure of M set to exactly 0."""
        if not self.zero.any():
            return A
        return np.where(self.zero, 0.0, A[0]), np.where(self.zero, 0.0, A[1])

    def _point_E(self, P):
        # at a point [R] is of the order of the rounding: two contractions suffice
        return self._E_of(_inverse(self.Menc.at_points(P), _POINT_REFINE))

    def enclose_E(self, lo, hi):
        """E on each cell (step 3), E at the centres, and the [G_t].

        Returns
        -------
        E, Ec : (lo, hi) of (k, p, p)
        G : list of n (lo, hi) of (k, p, p) (None for a fixed dimension)
        c : (k, n) centres
        """
        k, n = lo.shape
        Minv, _, (Mcell, dM, c, d), hint = self.Menc.inverse_on_cells(lo, hi, self.centred)
        Ec = self._point_E(c)
        with np.errstate(all="ignore"):
            Ed = self._E_of(Minv)
            b = (-self.binv[1][None, :, None], -self.binv[0][None, :, None])
            G, mv = _Derivatives(hint), Ec
            for t in range(n):
                if dM[t] is None:
                    G.append(None)
                    continue
                g = self._exact_zeros(float_ops.mul(b, imatmul(imatmul(Minv, dM[t]), Minv)))
                G.append(g)
                mv = float_ops.add(mv, float_ops.mul(g, (d[0][:, t, None, None], d[1][:, t, None, None])))
            fin = np.isfinite(mv[0]) & np.isfinite(mv[1])
            E = (np.where(fin, np.maximum(Ed[0], mv[0]), Ed[0]), np.where(fin, np.minimum(Ed[1], mv[1]), Ed[1]))
        return E, Ec, G, c

    def rows(self, E):
        """(k, m) lower and upper bounds of the objectives from interval entries
        ``E`` (k, p, p): the weighted rows, then the Frobenius norm if asked."""
        lo_, hi_ = E
        k, p = lo_.shape[0], self.p
        with np.errstate(all="ignore"):
            mig, mag = _mig(lo_, hi_).reshape(k, -1), _mag(lo_, hi_).reshape(k, -1)
            # sums of p^2 nonnegative products: relative error at most
            # gamma_{p^2+1} (Higham 3.1) plus underflow, covered by g and _ETA
            g = 2.0 * (p * p + 2) * _U
            W = self.W.reshape(self.W.shape[0], -1).T  # (p^2, r)
            ylo = float_ops.round_down((mig @ W) * (1.0 - g))
            yhi = float_ops.round_up((mag @ W) * (1.0 + g) + _ETA * p * p)
            if self.frobenius:
                flo = float_ops.round_down(np.sum(mig * mig, axis=1) * (1.0 - g))
                fhi = float_ops.round_up(np.sum(mag * mag, axis=1) * (1.0 + g) + _ETA * p * p)
                flo, fhi = float_ops.sqrt((np.maximum(flo, 0.0), fhi))
                ylo, yhi = np.column_stack([ylo, flo]), np.column_stack([yhi, fhi])
            bad = ~(np.isfinite(ylo) & np.isfinite(yhi))
        return np.where(bad, -_INF, ylo), np.where(bad, _INF, yhi)

    def split_score(self, E, G, rows, width, finite):
        """(k, n) bisection scores of the objective rows ``rows`` on the cells
        and the certain signs of their derivatives (inc, dec), from the
        entries ``E`` and the [G_t] (the Frobenius row: scores only)."""
        k, n = width.shape
        nw = self.W.shape[0]
        hint = getattr(G, "split_hint", None)
        fro = rows >= nw
        Wc = np.where(fro[:, None, None], 1.0, self.W[np.minimum(rows, nw - 1)] if nw else 0.0)
        score = width.copy()
        inc, dec = np.zeros((k, n), dtype=bool), np.zeros((k, n), dtype=bool)
        with np.errstate(all="ignore"):
            sgn = np.where(E[0] > 0, 1.0, np.where(E[1] < 0, -1.0, 0.0))
            certain = np.all((Wc == 0) | (sgn != 0), axis=(1, 2)) & ~fro
            ws = Wc * sgn  # exact: W times +-1
            for t in range(n):
                if G[t] is None:
                    score[:, t] = 0.0
                    continue
                s = np.sum((Wc * _mag(*G[t])).reshape(k, -1), axis=1)  # a heuristic: no rounding needed
                good = np.isfinite(s) & finite
                # no finite bound: split where the centred test of M^-1 lost most, if it was tried
                fall = width[:, t] if hint is None else np.where(np.isnan(hint[:, t]), width[:, t], hint[:, t])
                score[:, t] = np.where(good, s * width[:, t], fall)
                dlo_, dhi_ = float_ops.mul((ws, ws), G[t])
                tlo, thi = np.zeros(k), np.zeros(k)
                for i in range(self.p):
                    for j in range(self.p):
                        nz = ws[:, i, j] != 0
                        tlo, thi = float_ops.add((tlo, thi), (np.where(nz, dlo_[:, i, j], 0.0),
                                                              np.where(nz, dhi_[:, i, j], 0.0)))
                ok_t = certain & good & (width[:, t] > 0)
                inc[:, t] = ok_t & (tlo > 0)
                dec[:, t] = ok_t & (thi < 0)
        return score, inc, dec

    def row_signs(self, E, G):
        """(k, m, n) int8: +1 (-1) where row r certainly increases (decreases) in x_t on the cell, else 0.

        From the entries ``E`` and the derivative enclosures ``[G_t]`` of
        :meth:`enclose_E`. A weighted row ``sum W_rij |E_ij|`` is C^1 on the
        cell where every ``E_ij`` with ``W_rij > 0`` has a certain sign
        ``s_ij``, with derivative ``sum W_rij s_ij G_t,ij`` (enclosed here with
        the rounding of :meth:`rows`); the Frobenius norm where some entry is
        certainly nonzero, with the sign of ``sum E_ij G_t,ij``.
        """
        k, p, n = E[0].shape[0], self.p, len(G)
        nw = self.W.shape[0]
        out = np.zeros((k, self.m, n), dtype=np.int8)
        g = 2.0 * (p * p + 2) * _U
        with np.errstate(all="ignore"):
            sgn = np.where(E[0] > 0, 1.0, np.where(E[1] < 0, -1.0, 0.0)).reshape(k, -1)
            Wt = self.W.reshape(nw, -1).T  # (p^2, nw)
            # entries zero by the block structure are constant: certain, derivative 0
            certain = (((sgn == 0) & ~self.zero.reshape(1, -1)).astype(float) @ (Wt > 0)) == 0  # (k, nw)
            fro_ok = np.any(sgn != 0, axis=1)
            for t in range(n):
                if G[t] is None:
                    continue
                glo, ghi = G[t][0].reshape(k, -1), G[t][1].reshape(k, -1)
                dlo = np.where(sgn > 0, glo, np.where(sgn < 0, -ghi, 0.0))
                dhi = np.where(sgn > 0, ghi, np.where(sgn < 0, -glo, 0.0))
                # a float sum of p^2 products is off by at most g times the sum of magnitudes
                lo_ = float_ops.round_down(dlo @ Wt - g * (np.abs(dlo) @ Wt) - _ETA * p * p)
                hi_ = float_ops.round_up(dhi @ Wt + g * (np.abs(dhi) @ Wt) + _ETA * p * p)
                ok = certain & np.isfinite(lo_) & np.isfinite(hi_)
                out[:, :nw, t] = np.where(ok & (lo_ > 0), 1, np.where(ok & (hi_ < 0), -1, 0))
                if self.frobenius:
                    plo, phi = float_ops.mul((E[0].reshape(k, -1), E[1].reshape(k, -1)), (glo, ghi))
                    flo = float_ops.round_down(np.sum(plo, axis=1) - g * np.sum(np.abs(plo), axis=1) - _ETA * p * p)
                    fhi = float_ops.round_up(np.sum(phi, axis=1) + g * np.sum(np.abs(phi), axis=1) + _ETA * p * p)
                    ok = fro_ok & np.isfinite(flo) & np.isfinite(fhi)
                    out[:, nw, t] = np.where(ok & (flo > 0), 1, np.where(ok & (fhi < 0), -1, 0))
        return out

    def _float_rows(self, X):
        """Float values (k, m) of every row at the (k, n) points, and their (k, m, n) gradients (no certificate)."""
        k, p, n = X.shape[0], self.p, self.n
        v, J = self._mjac.map(k)(X.T)
        v, J = np.asarray(v).T, np.asarray(J).T.reshape(k, n, -1)  # (k, nt), (k, n, nt)
        M = np.zeros((k, p, p))
        dM = np.zeros((k, n, p, p))
        for e, (i, j) in enumerate(self.Menc.tri):
            M[:, i, j] = M[:, j, i] = v[:, e]
            dM[:, :, i, j] = dM[:, :, j, i] = J[:, :, e]
        with np.errstate(all="ignore"):
            Minv = np.linalg.inv(M)
            bi = (1.0 / self.beta)[None, :, None]
            E = bi * Minv - np.eye(p)
            G = -bi[:, None] * (Minv[:, None] @ dM @ Minv[:, None])  # (k, n, p, p)
            s = np.sign(E).reshape(k, 1, -1)
            Wt = self.W.reshape(self.W.shape[0], -1).T
            y = np.abs(E).reshape(k, -1) @ Wt
            dy = (s * G.reshape(k, n, -1)) @ Wt  # (k, n, nw)
            if self.frobenius:
                f = np.sqrt(np.sum(E * E, axis=(1, 2)))
                df = np.sum(E[:, None] * G, axis=(2, 3)) / np.where(f > 0, f, 1.0)[:, None]
                y, dy = np.column_stack([y, f]), np.concatenate([dy, df[:, :, None]], axis=2)
        return y, np.transpose(dy, (0, 2, 1))

    def local_max(self, X0, rows, lo, hi, iters=30):
        """Points of the box ``[lo, hi]`` where the rows ``rows`` are locally large (projected gradient ascent).

        A heuristic for the attained values: the caller certifies the values
        at the returned points (:meth:`eval_points`), so nothing here needs
        to be exact.

        Parameters
        ----------
        X0 : (k, n) starts
        rows : (k,) the row each start climbs
        lo, hi : (n,)
        """
        X = np.clip(np.asarray(X0, float), lo, hi)
        rows = np.asarray(rows, int)
        ar = np.arange(X.shape[0])
        w = np.asarray(hi, float) - np.asarray(lo, float)
        step = np.full(X.shape[0], 0.25)
        y, dy = self._float_rows(X)
        f, g = y[ar, rows], dy[ar, rows]
        for _ in range(iters):
            d = g * w
            d = d / np.maximum(np.max(np.abs(d), axis=1, keepdims=True), 1e-300)
            Xn = np.clip(X + step[:, None] * w * d, lo, hi)
            yn, dyn = self._float_rows(Xn)
            fn = yn[ar, rows]
            up = np.isfinite(fn) & (fn > f)
            X[up], f[up], g[up] = Xn[up], fn[up], dyn[ar, rows][up]
            step = np.where(up, np.minimum(step * 1.5, 1.0), step * 0.5)
        return X

    def batch_evaluate(self, kern, lo, hi, comp_k, comp_s, centred=True):
        """Bounds of the objective rows ``kern.sel[comp_k]`` on a batch of cells
        (the float back end's protocol; ``comp_s`` is +1: the rows are >= 0)."""
        float_ops.check_fpu()
        if np.any(comp_s < 0):
            raise ValueError("the objectives are nonnegative: use absolute=False")
        k, n = lo.shape
        rows = np.array(kern.sel)[comp_k]
        E, Ec, G, c = self.enclose_E(lo, hi)
        ylo, yhi = self.rows(E)
        clo, chi = self.rows(Ec)
        ar = np.arange(k)
        blo, bhi = ylo[ar, rows], yhi[ar, rows]
        score, inc, dec = self.split_score(E, G, rows, hi - lo, np.isfinite(bhi))
        sel = list(kern.sel)
        return CellBounds(blo, bhi, bhi, c, clo[:, sel], chi[:, sel], score, inc, dec,
                          np.zeros((k, n), dtype=bool))
