"""Exact trigonometric-polynomial forms of CasADi graphs (rational arithmetic, no sampling).

The mass matrix of a chain of revolute joints, its derivatives and the
gravity load are polynomials in ``s_t = sin(u_t)``, ``c_t = cos(u_t)`` with
the graph's double constants as coefficients. The derived graph computes
them with large cancellations (``sin^2 + cos^2`` terms, a Hessian of the
kinetic energy), which interval and affine arithmetic cannot see: on
puma560, ``dM/dq_6`` is 0 in truth (link 6 is symmetric about its axis) but
encloses to 1.7e-3 on a cell 1/16 of the box wide, and that enters the
Christoffel coefficients of ``c_6``.

:func:`trig_polynomials` evaluates the graph once in exact arithmetic
(python-flint's ``fmpq_mpoly``, rational coefficients): every constant is
the exact rational value of its double, ``sin``/``cos`` are allowed only of
a box variable itself, and after every product the result is reduced by
``s_t^2 = 1 - c_t^2``. The reduced form (every monomial of degree <= 1 in
each ``s_t``) is unique: a polynomial in ``(s_t, c_t)`` that vanishes on the
circle ``s_t^2 + c_t^2 = 1`` for every t is, once reduced, the zero
polynomial (a reduced ``p = a(c) + s b(c)`` with ``p(sin u, cos u) = 0`` for
all u gives, with ``u -> -u``, ``a(cos u) = b(cos u) sin u = 0`` for all u,
so ``a = b = 0`` as polynomials in c, variable by variable). So

- an output whose reduced form is 0 is identically 0 as a function (exact
  zero, by the derivation, not by sampling),
- an output whose reduced form has no ``s_t``, ``c_t`` does not depend on
  ``u_t`` at all,

for the real-number function the graph denotes. :func:`trig_graph` rebuilds
the outputs as SX from the reduced forms, each coefficient the double
nearest to the rational one, and returns per output a bound on the sum of
``|q - fl(q)|`` over its terms: since ``|s_t|, |c_t| <= 1``, the rebuilt
graph's real value differs from the exact one by at most that bound
everywhere (a widening the caller adds to every enclosure).
"""

from __future__ import annotations

from fractions import Fraction
from itertools import chain

import casadi as ca
import numpy as np
from flint import fmpq, fmpq_mpoly_ctx

from dracon.verify.certify import float_ops

__all__ = ["FourierModes", "TaylorForms", "TrigForms", "independent_positions", "trig_polynomials", "trig_graph"]


class _Var:
    """A box variable itself (allowed only as the argument of sin or cos)."""

    def __init__(self, t):
        self.t = t


class TrigForms:
    """Reduced exact forms of the outputs of a graph in ``s_t, c_t`` (t < nu).

    Attributes
    ----------
    ctx : flint.fmpq_mpoly_ctx
        Variables ``s_0..s_{nu-1}, c_0..c_{nu-1}``, lex order.
    polys : list of flint.fmpq_mpoly
        (n_out,) reduced forms.
    nu : int
    """

    def __init__(self, ctx, polys, nu):
        self.ctx, self.polys, self.nu = ctx, polys, nu

    def is_zero(self):
        """(n_out,) bool: outputs that are identically zero."""
        return np.array([p.is_zero() for p in self.polys], dtype=bool)

    def depends(self):
        """(nu,) bool: the variables some output depends on (its reduced form has s_t or c_t)."""
        nu = self.nu
        out = np.zeros(nu, dtype=bool)
        for p in self.polys:
            for mon in p.monoms():
                for t in range(nu):
                    out[t] |= bool(mon[t] or mon[nu + t])
        return out

    def derivative(self, t):
        """TrigForms of d/du_t of every output (d s_t = c_t, d c_t = -s_t; reduced again)."""
        s, c = self.ctx.gens()[t], self.ctx.gens()[self.nu + t]
        out = []
        for p in self.polys:
            d = p.derivative(t) * c - p.derivative(self.nu + t) * s
            out.append(_reduce(d, self.ctx, self.nu))
        return TrigForms(self.ctx, out, self.nu)


def _reduce(p, ctx, nu):
    """p with every s_t^2 replaced by 1 - c_t^2 (repeatedly): degree <= 1 in each s_t."""
    g = ctx.gens()
    for t in range(nu):
        if p.degrees()[t] >= 2:
            # p = q (s^2 + c^2 - 1) + r exactly, so r = p on the circle whatever q is
            _, p = divmod(p, g[t] ** 2 + g[nu + t] ** 2 - 1)
            if p.degrees()[t] >= 2:  # the zero test needs the reduced form: check it
                raise ValueError("the reduction by s^2 + c^2 = 1 left a square of s")
    return p


def trig_polynomials(f):
    """Exact reduced forms of the outputs of an SX function of one input ``u`` (nu, 1).

    Parameters
    ----------
    f : casadi.Function
        SX function, one dense column input, one output.

    Returns
    -------
    TrigForms

    Raises
    ------
    ValueError
        On an operation other than +, -, *, negation, square, doubling, a
        division by a constant, constants, and sin/cos of a box variable
        (e.g. a prismatic joint's raw position, sqrt, a division by a variable).
    """
    nu = int(f.size1_in(0))
    ctx = fmpq_mpoly_ctx.get(tuple([f"s{t}" for t in range(nu)] + [f"c{t}" for t in range(nu)]), "lex")
    g = ctx.gens()
    one = ctx.from_dict({tuple([0] * 2 * nu): 1})
    w = {}
    if f.n_in() != 1 or f.n_out() != 1 or f.size2_out(0) != 1:
        raise ValueError("need one input and one column output")
    # structural zeros of the (sparse) output stay 0; nonzero k is row rows[k]
    rows = f.sparsity_out(0).row()
    out = [ctx.from_dict({})] * int(f.size1_out(0))
    for k in range(f.n_instructions()):
        op, ins, o = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            w[o[0]] = _Var(int(ins[1]))
        elif op == ca.OP_OUTPUT:
            out[rows[int(o[1])]] = _poly(w[ins[0]])
        elif op == ca.OP_CONST:
            w[o[0]] = one * _exact(f.instruction_constant(k))
        elif op in (ca.OP_SIN, ca.OP_COS):
            x = w[ins[0]]
            if not isinstance(x, _Var):
                raise ValueError("sin/cos of something other than a box variable")
            w[o[0]] = g[x.t] if op == ca.OP_SIN else g[nu + x.t]
        elif op in _BINARY:
            a, b = _poly(w[ins[0]]), _poly(w[ins[1]])
            w[o[0]] = _BINARY[op](a, b, ctx, nu)
        elif op in _UNARY:
            w[o[0]] = _UNARY[op](_poly(w[ins[0]]), ctx, nu)
        else:
            raise ValueError(f"operation {op} has no exact trigonometric-polynomial form")
    return TrigForms(ctx, out, nu)


def _poly(x):
    if isinstance(x, _Var):
        raise ValueError("a box variable outside sin/cos (not a trigonometric polynomial)")
    return x


def _exact(v):
    if not np.isfinite(v):
        raise ValueError("a constant that is not finite")
    fr = Fraction(float(v))
    return fmpq(fr.numerator, fr.denominator)


def _div(a, b, ctx, nu):
    if b.total_degree() > 0 or b.is_zero():
        raise ValueError("division by a non-constant (or zero)")
    return a * (1 / b.coeffs()[0])


_BINARY = {
    ca.OP_ADD: lambda a, b, ctx, nu: a + b,
    ca.OP_SUB: lambda a, b, ctx, nu: a - b,
    ca.OP_MUL: lambda a, b, ctx, nu: _reduce(a * b, ctx, nu),
    ca.OP_DIV: _div,
}
_UNARY = {
    ca.OP_NEG: lambda a, ctx, nu: -a,
    ca.OP_SQ: lambda a, ctx, nu: _reduce(a * a, ctx, nu),
    ca.OP_TWICE: lambda a, ctx, nu: 2 * a,
    ca.OP_ASSIGN: lambda a, ctx, nu: a,
}


def trig_graph(forms, u):
    """(SX (n_out, 1), (n_out,) value widening, (n_out, nu) derivative widening) of the reduced forms
    in the symbols ``u`` (nu, 1).

    Each coefficient becomes its nearest double. The value widening of an
    output is an upper bound (a double) of the sum over its terms of the
    exact ``|q - fl(q)|`` (every monomial has magnitude <= 1 on the reals);
    the widening of its derivative by ``u_t``, of the sum of ``|q - fl(q)|
    (a_t + b_t)`` (``d(s^a c^b)/du = a s^(a-1) c^(b+1) - b s^(a+1) c^(b-1)``
    has magnitude <= a + b).
    """
    nu = forms.nu
    s = [ca.sin(u[t]) for t in range(nu)]
    c = [ca.cos(u[t]) for t in range(nu)]
    rows, widen, dwiden = [], [], []
    cache = {}  # monomials shared by every output (one node each in the graph)
    for p in forms.polys:
        acc, err, derr = ca.SX(0), Fraction(0), [Fraction(0)] * nu
        for mon, q in zip(p.monoms(), p.coeffs()):
            fr = Fraction(int(q.p), int(q.q))
            d = float(fr)
            e = abs(fr - Fraction(d))
            err += e
            for t in range(nu):
                derr[t] += e * (int(mon[t]) + int(mon[nu + t]))
            m = _monomial(tuple(int(z) for z in mon), s, c, cache)
            acc = acc + (ca.SX(d) if m is None else d * m)
        rows.append(acc)
        widen.append(_up(err))
        dwiden.append([_up(x) for x in derr])
    return ca.vertcat(*rows), np.array(widen), np.array(dwiden).reshape(len(rows), nu)


def _monomial(mon, s, c, cache):
    """SX of ``prod s_t^a_t c_t^b_t`` (None for 1), built from the cached monomial one factor smaller."""
    if not any(mon):
        return None
    if mon not in cache:
        nu = len(s)
        k = max(i for i, z in enumerate(mon) if z)
        smaller = list(mon)
        smaller[k] -= 1
        f = s[k] if k < nu else c[k - nu]
        rest = _monomial(tuple(smaller), s, c, cache)
        cache[mon] = f if rest is None else rest * f
    return cache[mon]


def _up(fr):
    """A double >= the nonnegative rational ``fr`` (0 stays 0)."""
    return float(np.nextafter(float(fr), np.inf)) if fr else 0.0


def independent_positions(expr, x, candidates):
    """The entries of ``candidates`` (indices into ``x``) that ``expr`` does not depend on, by its exact
    reduced forms in them (an empty list where ``expr`` is not a trigonometric polynomial in them).

    Parameters
    ----------
    expr : casadi.SX
        Any shape; a function of ``x[candidates]`` alone.
    x : casadi.SX
        (n, 1) symbols.
    candidates : sequence of int

    Returns
    -------
    list of int
        Substituting any value for these symbols leaves the real function unchanged.
    """
    cand = [int(i) for i in candidates]
    if not cand:
        return []
    xs = ca.vertcat(*[x[i] for i in cand])
    try:
        used = trig_polynomials(ca.Function("e", [xs], [ca.vec(ca.densify(ca.SX(expr)))])).depends()
    except (ValueError, RuntimeError):  # not a trig polynomial, or it names other symbols (RuntimeError: free)
        return []
    return [i for i, u in zip(cand, used) if not u]


_U = 2.0 ** -53
_LIB = 2.0 ** -48  # library sin/cos: relative error at most 16 ulp (float_ops' assumption)


class TaylorForms:
    """Second-order Taylor expansions of reduced forms at points, with certified third-order remainders.

    For every output ``p`` (a reduced form, exact rational coefficients
    ``a_k`` of monomials ``m_k = prod_t s_t^{a_tk} c_t^{b_tk}``) and points
    ``c`` with offsets ``|x - c| <= r`` (entrywise):

    - enclosures of ``p(c)``, ``dp/du_t(c)`` and ``d^2 p/du_t du_u(c)`` (the
      exact derivative forms of :meth:`TrigForms.derivative`, evaluated in
      floats with the error bound below: point enclosures);
    - ``r3 >= |p(x) - p(c) - grad p(c) d - d^T H(c) d / 2|`` and
      ``rg_t >= |dp/du_t(x) - dp/du_t(c) - sum_u H_tu(c) d_u|``, ``d = x - c``.

    *Remainders.* ``g(s) = m_k(c + s d)`` is, with ``s = (e^{iu} - e^{-iu})
    / 2i`` and ``c = (e^{iu} + e^{-iu}) / 2``, a sum of ``C_W e^{i W.(c + s
    d)}`` over integer vectors ``W`` with ``|W_t| <= n_tk = a_tk + b_tk``
    and ``sum |C_W| <= 1``; so ``|g^(j)(s)| <= Omega_k^j``, ``Omega_k = sum_t
    n_tk |d_t|``, and Taylor's theorem with the Lagrange remainder gives
    ``|m_k(x) - (m_k(c) + g'(0) + g''(0) / 2)| <= Omega_k^3 / 6``; summed with
    ``|a_k|`` over the terms of ``p``. Likewise ``d m_k / du_t`` is such a
    sum with ``sum |C_W W_t| <= n_tk``, whence ``rg_t <= sum_k |a_k| n_tk
    Omega_k^2 / 2``. (``|a_k| <= |fl(a_k)| (1 + 2^-52)``.)

    *The value's remainder from Fourier modes* (:class:`FourierModes`):
    ``p`` itself is ``sum_W G_W e^{i W.u}``, ``G_W = sum_k a_k C_kW``, and the
    same argument on ``p(c + s d)`` gives ``r3 <= sum_W |G_W| Omega_W^3 / 6``
    with ``Omega_W = sum_t |W_t| |d_t|``. It is never larger than the sum over
    monomials (``|G_W| <= sum_k |a_k| |C_kW|``, ``sum_W |C_kW| <= 1`` and
    ``Omega_W <= Omega_k`` on the modes of ``m_k``) and much smaller where
    monomials cancel: ``cos(u0 + u1) = c0 c1 - s0 s1`` is one frequency, and
    its bound is ``(|d0| + |d1|)^3 / 6``, half the monomials' (about 15 times
    fewer cells for the centred test on franka-panda's box).

    *The fourth-order form* (up to :attr:`THIRD_MAX_NU` variables):
    ``p(x) - T2(x) = T3(d) / 6 + R4`` with ``T3`` the exact third
    derivatives at the centre (point enclosures, from their reduced forms like
    the Hessian's), ``|T3(d)| <= sum_tuv |T3_tuv| r_t r_u r_v`` over the
    ordered triples, and ``|R4| <= sum_W |G_W| Omega_W^4 / 24`` by the same
    argument one order up. It is smaller again where the cell is small
    (franka-panda: about 6 times fewer cells for the centred test on its
    box, 10 times on a box 0.4 rad wide per joint).

    ``r3`` (a bound of ``|p(x) - T2(x)|``) is the smallest of the three;
    ``rg`` stays the monomials' bound.

    *Point values.* ``fl(sin c_t)``, ``fl(cos c_t)`` are within ``2^-48``
    relatively (plus 1e-300) of the exact values, all of magnitude <= 1; a
    monomial of degree ``D`` is a float product of ``D`` of them (at most
    ``D + nu`` roundings, products with 1 exact), so within ``e_D = (D + nu +
    2) 2^-47`` (plus 1e-290) of the exact one and of magnitude <= ``1 +
    e_D``. A float sum of ``N`` products with the double coefficients is
    within ``gamma_N sum |fl(a_k)| |m~_k|`` of its exact value (Higham 3.1,
    any order), and the double coefficients within the widening of
    :func:`trig_graph` of the rational ones. Each output's bound is that sum
    of constants (one per output, independent of the point).
    """

    #: the third derivatives at the centres (the fourth-order form) up to this many variables
    THIRD_MAX_NU = 7

    def __init__(self, forms):
        nu = forms.nu
        self.nu = nu
        #: (nu,) bool: the variables some output depends on (the others have zero derivatives, exactly)
        self.depends = forms.depends()
        d1 = [forms.derivative(t) for t in range(nu)]
        self.pairs = [(t, u) for t in range(nu) for u in range(t, nu)]
        hess = [d1[t].derivative(u) for t, u in self.pairs]
        #: (t, u, v), t <= u <= v: the third derivatives evaluated at the centres (the fourth-order
        #: remainder's form, with :attr:`fourier`); none beyond THIRD_MAX_NU variables
        self.triples = ([(t, u, v) for t in range(nu) for u in range(t, nu) for v in range(u, nu)]
                        if nu <= self.THIRD_MAX_NU else [])
        at = {pair: i for i, pair in enumerate(self.pairs)}
        third = [hess[at[(t, u)]].derivative(v) for t, u, v in self.triples]
        #: (ntrip,) how many ordered triples each of :attr:`triples` stands for (6, 3 or 1)
        self._mult = np.array([{3: 6.0, 2: 3.0, 1: 1.0}[len({t, u, v})] for t, u, v in self.triples])
        polys = list(forms.polys)
        self.nval = len(polys)
        for f in d1 + hess + third:
            polys += f.polys
        mons, rows, cols, vals, errs = _term_table(polys, self.nval * (1 + nu + len(self.pairs)), nu)
        self.mons = mons
        self._cT = _csr(cols, rows, vals, (len(polys), len(mons)))
        self.err = errs
        self.bmax = int(self.mons[:, nu:].max()) if len(mons) else 0
        self.amax = int(self.mons[:, :nu].max()) if len(mons) else 0
        if self.amax > 1:
            raise ValueError("not a reduced form (a square of s)")
        # the value outputs' monomials: the remainders' Omega_k and |a_k| (n_tk) sums
        vrows = [r for r, c in zip(rows, cols) if c < self.nval]
        vm = sorted(set(vrows))
        self._vm = np.array(vm, dtype=int)
        pos = {m: i for i, m in enumerate(vm)}
        vcols = [c for c in cols if c < self.nval]
        vabs = [abs(v) * (1.0 + 2.0 ** -52) for v, c in zip(vals, cols) if c < self.nval]
        vr = [pos[r] for r in vrows]
        self._n = (self.mons[self._vm, :nu] + self.mons[self._vm, nu:]).astype(float)  # (nvm, nu) n_tk
        self._a3T = _csr(vcols, vr, np.array(vabs) / 6.0 * (1.0 + 4 * _U), (self.nval, len(vm)))
        # rows t * nval + e: |a_k| n_tk / 2 of output e
        gcols = [t * self.nval + c for t in range(nu) for c in vcols]
        gvals = np.concatenate([np.array(vabs) * self._n[vr, t] / 2.0 * (1.0 + 4 * _U) for t in range(nu)])
        self._agT = _csr(gcols, vr * nu, gvals, (nu * self.nval, len(vm)))
        #: the value outputs' Fourier modes (None where there would be too many; the monomials' r3 alone)
        self.fourier = FourierModes.build(polys[:self.nval], nu)
        codes = self.mons[:, :nu] + 2 * self.mons[:, nu:]
        self._groups = [tuple(range(g, min(g + 2, nu))) for g in range(0, nu, 2)]
        nc = 2 * (self.bmax + 1)
        self._gcode = [sum(codes[:, t] * nc ** i for i, t in enumerate(grp)) for grp in self._groups]

    def _monomials(self, C):
        """(nmon, k) float values of every monomial at the (k, nu) points ``C``."""
        k, nu = C.shape
        s, c = np.sin(C.T), np.cos(C.T)
        nc = 2 * (self.bmax + 1)
        tabs = []
        for t in range(nu):
            T = np.empty((nc, k))
            cp = np.ones(k)
            for b in range(self.bmax + 1):
                T[2 * b] = cp
                T[2 * b + 1] = cp * s[t]
                cp = cp * c[t]
            tabs.append(T)
        out = None
        for grp, code in zip(self._groups, self._gcode):
            G = tabs[grp[0]]
            for t in grp[1:]:
                G = (tabs[t][:, None, :] * G[None, :, :]).reshape(-1, k)
            v = G[code]
            out = v if out is None else np.multiply(out, v, out=out)
        return out if out is not None else np.ones((0, k))

    def expand(self, C, r):
        """Taylor data at the (k, nu) points ``C`` for offsets ``|d| <= r`` ((k, nu), nonnegative).

        Returns
        -------
        val : (lo, hi) of (nval, k)
        grad : (lo, hi) of (nu, nval, k)
        hess : (lo, hi) of (len(pairs), nval, k), ``pairs`` the (t, u), t <= u
        r3 : (nval, k)
            ``>= |p(x) - T2(x)|``, ``T2`` the second-order Taylor polynomial at ``C``.
        rg : (nu, nval, k)
        """
        k = C.shape[0]
        nu, nv = self.nu, self.nval
        with np.errstate(all="ignore"):
            y = self._cT @ self._monomials(C)  # (npoly, k)
            err = self.err[:, None]
            lo, hi = float_ops.round_down(y - err), float_ops.round_up(y + err)
            # Omega_k (nonnegative sums of nu products: the factor covers their rounding)
            om = (self._n @ np.asarray(r, float).T) * (1.0 + 4 * (nu + 2) * _U) + 1e-300  # (nvm, k)
            o2 = om * om * (1.0 + 4 * _U)
            o3 = o2 * om * (1.0 + 4 * _U)
            g = 1.0 + 2.0 * (len(self._vm) + 4) * _U
            r3 = float_ops.round_up((self._a3T @ o3) * g + 1e-290)
            rg = float_ops.round_up((self._agT @ o2) * g + 1e-290).reshape(nu, nv, k)
            n2 = nv * (1 + nu + len(self.pairs))
            if self.fourier is not None:
                r3f, r4f = self.fourier.remainders(r, r3)
                r3 = np.minimum(r3, r3f)
                if self.triples:
                    r3 = np.minimum(r3, self._third_order(lo[n2:], hi[n2:], r) + r4f)
        val = (lo[:nv], hi[:nv])
        grad = tuple(z[nv:nv * (1 + nu)].reshape(nu, nv, k) for z in (lo, hi))
        hess = tuple(z[nv * (1 + nu):n2].reshape(len(self.pairs), nv, k) for z in (lo, hi))
        return val, grad, hess, r3, rg

    def _third_order(self, lo, hi, r):
        """(nval, k) upper bounds of ``|T3(d)| / 6``, ``T3`` the third derivatives at the centres (point
        enclosures ``lo``, ``hi`` of (ntrip * nval, k)) applied to ``|d| <= r``: ``sum`` over the triples
        of their multiplicity times ``|T3_tuv| r_t r_u r_v / 6`` (nonnegative terms; the factor covers
        the products' and the sum's rounding)."""
        nt, nv, k = len(self.triples), self.nval, lo.shape[1]
        mag = np.maximum(np.abs(lo), np.abs(hi)).reshape(nt, nv, k)
        rr = np.asarray(r, float)
        w = np.array([rr[:, t] * rr[:, u] * rr[:, v] for t, u, v in self.triples]) * self._mult[:, None]
        g = (1.0 + 2.0 * (nt + 8) * _U) / 6.0
        return float_ops.round_up(np.einsum("pjk,pk->jk", mag, w) * g + 1e-290)


class FourierModes:
    """The Fourier modes ``W`` (integer vectors) of reduced forms, with upper bounds of ``|G_W|``.

    A monomial ``prod_t s_t^a_t c_t^b_t`` is ``prod_t (-i/2)^a_t 2^-b_t (z_t -
    1/z_t)^a_t (z_t + 1/z_t)^b_t`` with ``z_t = e^{i u_t}``: a sum over the
    modes ``W`` with ``|W_t| <= a_t + b_t`` of ``i^-A C_W z^W``, ``A = sum_t
    a_t``, ``C_W`` a product of binomials over a power of two (exact in
    doubles) whose absolute values sum to 1. ``G_W`` sums ``fl(a_k) i^-A_k
    C_kW`` over the monomials, real and imaginary parts apart, in floats.

    *Rounding.* Each term is ``fl(a_k)`` times ``nu`` factors, each product
    rounded; a mode's sum of ``N`` terms (at most ``N_max``) is within
    ``(N_max - 1) 2^-53`` times the sum of their magnitudes (recursive
    summation), and ``fl(a_k)`` within ``2^-53 |a_k|`` of ``a_k``. Summed over
    the modes with ``Omega_W^3 <= Omega_k^3``, these errors are at most
    ``(N_max + nu + 2) 2^-53`` (to first order) times the monomials' bound
    ``sum_k |a_k| Omega_k^3 / 6``; :meth:`remainders` adds four times that;
    ``|x + iy|`` is taken 8 ulp up.
    """

    #: more expanded terms than this: no modes (the monomials' bound alone)
    MAX_TERMS = 2 * 10 ** 7

    def __init__(self, absG, W, nmax, m):
        self.absG, self.W, self.m = absG, W, m
        self.eps = (nmax + W.shape[1] + 2) * 2.0 ** -52  # twice the first-order rounding allowance

    @classmethod
    def build(cls, polys, nu):
        """FourierModes of the reduced forms ``polys`` in ``nu`` angles, or None (none, or too many terms)."""
        rows, codes, coef = [], [], []
        for j, p in enumerate(polys):
            for mon, q in zip(p.monoms(), p.coeffs()):
                rows.append(j)
                codes.append([(mon[t], mon[nu + t]) for t in range(nu)])
                coef.append(int(q.p) / int(q.q))  # the nearest double
        if not rows:
            return None
        codes = np.array(codes, dtype=np.int64)  # (terms, nu, 2): a_t, b_t
        deg = codes.sum(axis=2)  # a_t + b_t: the largest |W_t|
        if float(np.prod(deg + 1, axis=1, dtype=float).sum()) > cls.MAX_TERMS:
            return None
        m = int(deg.max())
        base = 2 * m + 1
        if base ** nu * len(polys) >= 2 ** 62:  # the bucket keys are int64
            return None
        term, key, c = np.arange(len(rows)), np.zeros(len(rows), np.int64), np.array(coef)
        phase = (-codes[:, :, 0].sum(axis=1)) % 4  # i^-A
        ws, cs = _expansion_table(m)
        for t in range(nu):
            a, b = codes[term, t, 0], codes[term, t, 1]
            n_t = a + b + 1
            rep = np.repeat(np.arange(term.size), n_t)
            off = np.arange(rep.size) - np.repeat(np.cumsum(n_t) - n_t, n_t)  # 0 .. n_t - 1
            idx = (a[rep] * (m + 1) + b[rep]) * (2 * m + 1) + off
            term, key = term[rep], key[rep] * base + (ws[idx] + m)
            c = c[rep] * cs[idx]
        # one bucket per (output, mode): real and imaginary parts apart
        rows = np.asarray(rows)[term]
        u, inv, counts = np.unique(rows * base ** nu + key, return_inverse=True, return_counts=True)
        ph = phase[term]
        re, im = np.zeros(u.size), np.zeros(u.size)
        np.add.at(re, inv[ph % 2 == 0], np.where(ph[ph % 2 == 0] == 0, 1.0, -1.0) * c[ph % 2 == 0])
        np.add.at(im, inv[ph % 2 == 1], np.where(ph[ph % 2 == 1] == 1, 1.0, -1.0) * c[ph % 2 == 1])
        mag = np.hypot(re, im) * (1.0 + 8 * _U)
        out, mode = u // base ** nu, u % base ** nu
        modes, col = np.unique(mode, return_inverse=True)
        digits = np.array([(modes // base ** (nu - 1 - t)) % base for t in range(nu)]).T - m  # (nW, nu)
        keep = mag > 0
        absG = _csr(out[keep], col[keep], mag[keep], (len(polys), modes.size))
        return cls(absG, np.abs(digits).astype(float), int(counts.max()), m)

    def remainders(self, r, r3_monomials):
        """(r3, r4), each (nval, k): upper bounds of ``sum_W |G_W| Omega_W^3 / 6`` and of ``sum_W |G_W|
        Omega_W^4 / 24`` (the Lagrange remainders of the second- and the third-order Taylor polynomial)
        at the (k, nu) radii ``r``, each plus its rounding allowance: a share of ``r3_monomials``, the
        monomials' bound at the same radii (for the fourth order times ``m sum_t r_t / 4``, since
        ``Omega_k <= m sum_t r_t`` with ``m`` the largest ``|W_t|``)."""
        nu = self.W.shape[1]
        rr = np.asarray(r, float)
        with np.errstate(all="ignore"):
            om = (self.W @ rr.T) * (1.0 + 4 * (nu + 2) * _U) + 1e-300  # (nW, k)
            o3 = om * om * (1.0 + 4 * _U) * om * (1.0 + 4 * _U)
            o4 = o3 * om * (1.0 + 4 * _U)
            g = (1.0 + 2.0 * (self.W.shape[0] + 4) * _U) * (1.0 + 4 * _U)
            ext = float_ops.round_up(self.m * rr.sum(axis=1) * (1.0 + 4 * (nu + 2) * _U) / 4.0)  # (k,)
            r3 = float_ops.round_up((self.absG @ o3) * (g / 6.0) + 2.0 * self.eps * r3_monomials + 1e-290)
            r4 = float_ops.round_up((self.absG @ o4) * (g / 24.0) + 2.0 * self.eps * r3_monomials * ext
                                    + 1e-290)
        return r3, r4


def _expansion_table(m):
    """(ws, cs): for a in {0, 1} and a + b <= m (row a (m + 1) + b, 2m + 1 slots each), the modes w and
    real coefficients of ``2^-(a+b) (z - 1/z)^a (z + 1/z)^b`` (the ``(-i)^a`` goes into the phase), the
    first ``a + b + 1`` slots used, w ascending."""
    from math import comb

    ws, cs = np.zeros((2 * (m + 1), 2 * m + 1), np.int64), np.zeros((2 * (m + 1), 2 * m + 1))
    for a in (0, 1):
        for b in range(m + 1):
            if a + b > m:
                continue
            poly = np.zeros(2 * m + 1)  # index w + m
            for j in range(b + 1):
                w = b - 2 * j
                if a == 0:
                    poly[w + m] += comb(b, j)
                else:
                    poly[w + 1 + m] += comb(b, j)
                    poly[w - 1 + m] -= comb(b, j)
            w = np.arange(-(a + b), a + b + 1, 2)
            row = a * (m + 1) + b
            ws[row, :w.size] = w
            cs[row, :w.size] = poly[w + m] * 2.0 ** -(a + b)
    return ws.ravel(), cs.ravel()


def _term_table(polys, n_exact, nu):
    """Every term of every output of ``polys``: (mons (nmon, 2 nu) in order of first appearance, rows
    (the terms' monomials), cols (their outputs), vals (their doubles), errs (nout,): each output's
    bound on its float sum's error at a point, see :class:`TaylorForms`).

    The first ``n_exact`` outputs count ``|q - fl(q)|`` exactly (a rational subtraction per term);
    the others (the third derivatives) bound it by ``2^-53 |fl(q)|`` per term, twice over.
    """
    terms, cols, vals, exact = [], [], [], []
    for j, p in enumerate(polys):
        # Python's int division rounds correctly: the nearest double
        pv = [int(q.p) / int(q.q) for q in p.coeffs()]
        if j < n_exact:
            wid = fmpq(0)
            for q, dq in zip(p.coeffs(), pv):
                den = int(q.q)
                if den & (den - 1) or abs(int(q.p)) >= 2 ** 53:  # not a double already (a dyadic)
                    wid += abs(q - fmpq(*dq.as_integer_ratio()))
            exact.append((float(np.sum(np.abs(pv))), wid))
        terms += p.monoms()
        cols += [j] * len(pv)
        vals += pv
    E = np.fromiter(chain.from_iterable(terms), dtype=np.int64, count=2 * nu * len(terms)).reshape(-1, 2 * nu)
    counts = np.bincount(np.asarray(cols, dtype=np.int64), minlength=len(polys))
    starts = np.cumsum(counts) - counts
    tdeg = E.sum(axis=1)
    deg = np.array([int(tdeg[a:a + c].max()) if c else 0 for a, c in zip(starts, counts)])
    errs = np.zeros(len(polys))
    for j, (s1, wid) in enumerate(exact):
        nt = int(counts[j])
        a1 = s1 * (1.0 + 2.0 * (nt + 2) * _U)  # >= sum |fl(a_k)|
        e_d = (int(deg[j]) + nu + 2) * 2.0 ** -47
        err = a1 * (1.0 + 1e-9) * (e_d + 2.0 * (nt + 2) * _U * (1.0 + e_d)) + nt * 1e-290
        errs[j] = _up(Fraction(err) + Fraction(int(wid.p), int(wid.q))) if (err or wid != 0) else 0.0
    if len(polys) > n_exact:
        nt = counts[n_exact:].astype(float)
        at = int(starts[n_exact])
        s1 = np.bincount(np.asarray(cols[at:], dtype=np.int64) - n_exact, weights=np.abs(np.asarray(vals[at:])),
                         minlength=nt.size)  # sequential sums of nonnegative terms
        a1 = s1 * (1.0 + 2.0 * (nt + 2) * _U) * (1.0 + 2.0 * (nt + 2) * _U)
        e_d = (deg[n_exact:] + nu + 2) * 2.0 ** -47
        err = a1 * (1.0 + 1e-9) * (e_d + 2.0 * (nt + 2) * _U * (1.0 + e_d) + 2.0 ** -51) + 2 * nt * 1e-290
        errs[n_exact:] = np.where(err > 0, float_ops.round_up(err * (1.0 + 2.0 ** -40)), 0.0)
    # the distinct monomials, numbered in order of first appearance
    base = int(E.max()) + 1 if E.size else 1
    if base ** (2 * nu) < 2 ** 62:  # each monomial one integer key (a 1-D unique is much faster)
        _, first, inv = np.unique(E @ (base ** np.arange(2 * nu, dtype=np.int64)), return_index=True,
                                  return_inverse=True)
    else:
        _, first, inv = np.unique(E, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return E[first[order]], rank[inv.ravel()].tolist(), cols, vals, errs


def _csr(rows, cols, vals, shape):
    from scipy.sparse import csr_matrix

    return csr_matrix((np.asarray(vals, float), (np.asarray(rows, int), np.asarray(cols, int))), shape=shape)

