"""Experiment: can a bottom-up (reverse LDL^T) elimination enclose M(q)^-1 of a 7-joint arm on cells?

Issue 9 wants every E quantity of ``franka-panda`` certified within 10 % in
600 s (about 4e5 cells at ~2 ms each on this machine). No cell of today's
search gets a finite ``[M^-1]`` (see ``bench/bench_verify_scale.py``'s
probe). The reverse factorization ``M = U D U^T`` (U unit upper triangular)
has pivots ``d_k`` and rows ``k`` of ``W = U^-1`` that depend only on
``q_(k+1)..q_n`` (``d_n = M_nn`` is constant); this script measures, on
seeded cubes 1/N of the operating box (every joint M depends on),

1. the sampled ranges of the pivots, cond(U) and cond(M) (20 000 points);
2. *ideal factors*: the hull of the sampled ``d_k`` and ``W`` over each cell
   (264 points: corners and random), recombined in interval arithmetic as
   ``M^-1 = W^T D^-1 W``: the best any factor-wise enclosure can do (not a
   bound: sampled hulls);
3. *bottom-up centred Schur complements*: for k = n-1..1, with the trailing
   block ``C(x)`` (rows/columns > k), any fixed ``z`` (a float solve at the
   centre) and ``v = e_k + [0; z]``, the identities ``d_k(x) = v^T M(x) v -
   r(x)^T C(x)^-1 r(x)`` and ``y(x) = z - C(x)^-1 r(x)``, ``r = (M(x) v)_(>k)``,
   where ``y = -C^-1 b`` is the rest of row k of W; ``v^T M v`` and ``r`` are
   fixed-weight combinations of the entries of M, enclosed from their exact
   trigonometric forms by the second-order Taylor form with a third-order
   remainder bounded per monomial of the combined polynomial; ``[C^-1]`` is
   the previous level's enclosure, and the next one is ``[[1/d, y^T/d], [y/d,
   C^-1 + y y^T/d]]``. Plain float intervals (the Taylor data are
   outward-rounded, the combinations are not): an experiment, no certificate;
   every enclosure is checked to contain numpy's inverse at sampled points;
4. the cube size at which step 3 gives a finite ``[M^-1]`` at 48 seeded
   centres (bisection), with the sound remainder and with the remainder
   dropped (the ceiling of a perfect remainder), and the cells of that size
   the box would take;
5. with ``--dets``, the number of terms of the exact reduced trigonometric
   forms of the trailing determinants ``det M[k:, k:]`` (python-flint; the
   7x7 one takes about 2 minutes): the size of an exact rational form of the
   top pivots ``d_k = det M[k:, k:] / det M[k+1:, k+1:]``.

Usage::

    python tools/probe_schur_inverse.py [--case franka-panda] [--dets]

Measured on franka-panda (2026-12-15, this machine, 26 s CPU; ``--dets`` adds
det M: 597 661 terms, about 125 s): ``[M^-1]`` finite on 0 / 0 / 2 / 66 /
100 / 100 % of the cubes 1/8, 1/16, 1/32, 1/64, 1/128, 1/256 of the box, its
width 9-17 times the sampled range (the ideal factor hulls: about 2 times);
finite from cubes about 1/60 of the box on (median; 1/53 with the remainder
dropped), i.e. 2e10-5e10 cells for the whole box, against about 4e5 that
600 s afford; about 1.2 ms CPU per cell. The top pivots d_1, d_2 are what
fails (their enclosures 7 and 2 times their sampled range on cubes 1/64);
the deep ones (few variables) are near their sampled ranges.
"""

from __future__ import annotations

import argparse
import itertools
import time

import casadi as ca
import numpy as np

from dracon import api
from dracon.verify.certify import trigpoly
from dracon.verify.checks import restrict
from dracon.verify.operating import operating_set, quantities
from dracon.verify.structured import independent_fixer


def imul(a, b):
    """Interval product of (lo, hi) pairs (plain floats, broadcast)."""
    with np.errstate(invalid="ignore"):  # 0 * inf where an enclosure is the whole line: NaN, made inf below
        p = np.stack(np.broadcast_arrays(a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]))
    return np.nan_to_num(p.min(0), nan=-np.inf), np.nan_to_num(p.max(0), nan=np.inf)


def isq(a):
    """Interval square of a (lo, hi) pair."""
    m = np.maximum(a[0] ** 2, a[1] ** 2)
    return np.where((a[0] <= 0) & (a[1] >= 0), 0.0, np.minimum(a[0] ** 2, a[1] ** 2)), m


def ipos_inv(a):
    """1 / a for a positive interval (the whole line where a is not certainly positive)."""
    with np.errstate(all="ignore"):
        ok = a[0] > 0
        return np.where(ok, 1.0 / a[1], -np.inf), np.where(ok, 1.0 / a[0], np.inf)


def reverse_ldl(M):
    """(U (n, n) unit upper, d (n,)) with M = U diag(d) U^T, eliminating from the last row up."""
    n = M.shape[0]
    A, U, d = M.copy(), np.eye(n), np.zeros(n)
    for k in range(n - 1, -1, -1):
        d[k] = A[k, k]
        U[:k, k] = A[:k, k] / d[k]
        A[:k, :k] -= np.outer(U[:k, k], U[:k, k]) * d[k]
    return U, d


def recombine(W, d):
    """Interval ``W^T diag(1/d) W`` of (k, n, n) W (unit upper) and (k, n) d: entry (a, b) is the sum
    over k <= min(a, b) of ``W_ka W_kb / d_k``."""
    k, n, _ = W[0].shape
    inv = ipos_inv(d)
    X = (np.zeros((k, n, n)), np.zeros((k, n, n)))
    for a, b in itertools.combinations_with_replacement(range(n), 2):
        s = (np.zeros(k), np.zeros(k))
        for j in range(a + 1):
            wa, wb = (W[0][:, j, a], W[1][:, j, a]), (W[0][:, j, b], W[1][:, j, b])
            t = imul(isq(wa) if a == b else imul(wa, wb), (inv[0][:, j], inv[1][:, j]))
            s = (s[0] + t[0], s[1] + t[1])
        for z, e in zip(X, s):
            z[:, a, b] = z[:, b, a] = e
    return X


class Arm:
    """The operating box, the beta of a design and its M(q) (floats, exact forms, Taylor forms), on the
    joint positions M depends on (as ``bench/bench_verify_scale.py``'s E problem)."""

    def __init__(self, case):
        res = api.design(case=case)
        Q, op, n = quantities(res, compact=False), operating_set(res.design), res.design.n
        fix = independent_fixer(Q.M, Q.X, op.lo, op.hi, n)
        x, _, idx, _ = restrict(fix(Q.M), Q.X, op.lo, op.hi)
        M = ca.substitute(fix(Q.M), Q.X[idx.tolist()], x)
        self.lo, self.hi, self.names = op.lo[idx], op.hi[idx], [f"q{int(i) + 1}" for i in idx]
        self.beta, self.n = np.asarray(res.beta, float), n
        self.tri = [(i, j) for i in range(n) for j in range(i + 1)]
        self.fun = ca.Function("M", [x], [M])
        self.forms = trigpoly.trig_polynomials(ca.Function("t", [x], [ca.vertcat(*[M[i, j] for i, j in self.tri])]))
        self.taylor = trigpoly.TaylorForms(self.forms)
        self.coef, self.ntk = self._terms()
        self.emax = self._emax()

    def _terms(self):
        """(nval, nmon) signed double coefficients of the entries' forms and (nmon, nu) n_tk = a_tk + b_tk."""
        index, rows = {}, []
        for e, p in enumerate(self.forms.polys):
            for mon, q in zip(p.monoms(), p.coeffs()):
                rows.append((e, index.setdefault(tuple(mon), len(index)), int(q.p) / int(q.q)))
        coef = np.zeros((len(self.forms.polys), len(index)))
        for e, k, v in rows:
            coef[e, k] += v
        mons = np.array(list(index), dtype=int).reshape(-1, 2 * self.forms.nu)
        nu = self.forms.nu
        return coef, (mons[:, :nu] + mons[:, nu:]).astype(float)

    def matrices(self, S):
        """(k, n, n) float M at the (k, nu) points."""
        A = np.array(self.fun.map(S.shape[0])(S.T))
        return np.stack(np.hsplit(A, S.shape[0]))

    def _emax(self, k=20000):
        """(n, n) sampled max |E_ij| over the box (the scale the 10 % target is measured on)."""
        S = self.lo + (self.hi - self.lo) * np.random.default_rng(0).random((k, self.lo.size))
        return np.max(np.abs(np.linalg.inv(self.matrices(S)) / self.beta[:, None] - np.eye(self.n)), axis=0)


class CellForms:
    """Second-order Taylor data of the entries of M on (k, nu) cells ``c + d``, ``|d_t| <= r_t``, and
    enclosures of fixed-weight combinations of them (:meth:`combination`).

    ``sum_e W_e M_e(x)`` is the polynomial with coefficients ``sum_e W_e a_ek``;
    its value, gradient and Hessian at ``c`` are the same combinations of the
    entries', and its third-order remainder is at most ``sum_k |sum_e W_e
    a_ek| Omega_k^3 / 6`` (``Omega_k = sum_t n_tk r_t``; the argument of
    :class:`dracon.verify.certify.trigpoly.TaylorForms`, applied to the
    combined polynomial, whose cancellations between entries it then sees).
    With ``exact_remainder`` the remainder is left out (NOT a bound: the
    ceiling of a perfect remainder).
    """

    def __init__(self, arm, c, r, exact_remainder=False):
        self.arm, self.r = arm, r
        self.val, self.grad, self.hess, _, _ = arm.taylor.expand(c, r)
        om = arm.ntk @ r.T  # (nmon, k)
        self.o3 = np.zeros_like(om) if exact_remainder else om ** 3 / 6.0 * (1 + 1e-12)
        self.w = [r[:, t] * r[:, u] * (1.0 if t != u else 0.5) for t, u in arm.taylor.pairs]

    def combination(self, Wt):
        """(lo, hi) of (k,): ``sum_e Wt[:, e] M_e(x)`` over each cell; ``Wt`` (k, nval) point weights."""
        mid = lambda z, i=None: 0.5 * (z[0] + z[1]) if i is None else 0.5 * (z[0][i] + z[1][i])  # noqa: E731
        m = np.sum(Wt * mid(self.val).T, 1)
        rad = np.sum(np.abs(Wt) * (0.5 * (self.val[1] - self.val[0])).T, 1)
        for t in range(self.arm.taylor.nu):
            if self.arm.taylor.depends[t]:
                rad += np.abs(np.sum(Wt * mid(self.grad, t).T, 1)) * self.r[:, t]
        for p, w in enumerate(self.w):
            rad += np.abs(np.sum(Wt * mid(self.hess, p).T, 1)) * w
        rad += np.einsum("km,mk->k", np.abs(Wt @ self.arm.coef), self.o3)
        return m - rad, m + rad


def quad_weights(tri, v):
    """(k, nval) weights of ``v^T M v`` on the lower-triangle entries."""
    return np.stack([v[:, i] * v[:, j] * (1.0 if i == j else 2.0) for i, j in tri], 1)


def row_weights(tri, v, a):
    """(k, nval) weights of ``(M v)_a`` on the lower-triangle entries."""
    z = np.zeros(v.shape[0])
    return np.stack([v[:, a] if i == j == a else v[:, j] if i == a else v[:, i] if j == a else z
                     for i, j in tri], 1)


def schur_step(arm, cf, Mc, Tinv, k):
    """Level k of the bottom-up enclosure: ([d_k], [y]) from the trailing block's ``[C^-1]``."""
    K = slice(k + 1, arm.n)
    z = -np.linalg.solve(Mc[:, K, K], Mc[:, K, k][..., None])[..., 0]  # any z is exact: a float solve
    v = np.zeros((Mc.shape[0], arm.n))
    v[:, k], v[:, K] = 1.0, z
    q = cf.combination(quad_weights(arm.tri, v))
    rs = [cf.combination(row_weights(arm.tri, v, a)) for a in range(k + 1, arm.n)]
    r = (np.stack([x[0] for x in rs], 1), np.stack([x[1] for x in rs], 1))
    rm = np.maximum(np.abs(r[0]), np.abs(r[1]))
    corr = np.einsum("ki,kij,kj->k", rm, np.maximum(np.abs(Tinv[0]), np.abs(Tinv[1])), rm)  # >= r^T C^-1 r >= 0
    p = imul((Tinv[0], Tinv[1]), (r[0][:, None, :], r[1][:, None, :]))
    delta = (p[0].sum(2), p[1].sum(2))  # [C^-1] [r]
    return (q[0] - corr, q[1]), (z - delta[1], z - delta[0])


def schur_inverse(arm, c, r, exact_remainder=False):
    """((lo, hi) of (k, n, n) ``[M^-1]``, list of n (lo, hi) pivots) on the cells ``c +- r``."""
    cf = CellForms(arm, c, r, exact_remainder)
    Mc = arm.matrices(c)
    kc, n = c.shape[0], arm.n
    e = np.zeros((kc, n))
    e[:, n - 1] = 1.0
    d = cf.combination(quad_weights(arm.tri, e))
    inv = ipos_inv(d)
    Tinv, piv = (inv[0][:, None, None], inv[1][:, None, None]), [d]
    for k in range(n - 2, -1, -1):
        d, y = schur_step(arm, cf, Mc, Tinv, k)
        inv = ipos_inv(d)
        m = n - k
        N = (np.zeros((kc, m, m)), np.zeros((kc, m, m)))
        yd = imul(y, (inv[0][:, None], inv[1][:, None]))
        yy = imul((y[0][:, :, None], y[1][:, :, None]), (y[0][:, None, :], y[1][:, None, :]))
        ii = np.arange(m - 1)
        sq = isq(y)
        yy[0][:, ii, ii], yy[1][:, ii, ii] = sq
        yyd = imul(yy, (inv[0][:, None, None], inv[1][:, None, None]))
        for z, i0, y1, t, q in zip(N, inv, yd, Tinv, yyd):
            z[:, 0, 0], z[:, 0, 1:], z[:, 1:, 0], z[:, 1:, 1:] = i0, y1, y1, t + q
        bad = ~(np.isfinite(N[0]) & np.isfinite(N[1]))
        Tinv = (np.where(bad, -np.inf, N[0]), np.where(bad, np.inf, N[1]))
        piv.append(d)
    return Tinv, piv[::-1]


def cell_samples(arm, L, w, rng, extra=200):
    """(k, 64 + extra, n, n) float M at the corners and ``extra`` random points of each cell."""
    corners = np.array(list(itertools.product([0, 1], repeat=L.shape[1])), float)
    return [arm.matrices(np.vstack([l0 + w * corners, l0 + w * rng.random((extra, L.shape[1]))])) for l0 in L]


def excess(arm, X, Xs):
    """Max over entries of (enclosure width - sampled width) / beta_i / sampled max |E_ij| over the box."""
    return float(np.max(((X[1] - X[0]) - (Xs.max(0) - Xs.min(0))) / arm.beta[:, None] / arm.emax))


def pivot_stats(arm, k=2000):
    """Print the sampled pivot ranges, cond(U), cond(D) and cond(M) over the box."""
    S = arm.lo + (arm.hi - arm.lo) * np.random.default_rng(0).random((k, arm.lo.size))
    Ms = arm.matrices(S)
    f = [reverse_ldl(M) for M in Ms]
    d = np.array([x[1] for x in f])
    print(f"1. sampled over the box ({k} points): pivots d_k of M = U D U^T (from the last row up), min .. max:")
    print("   " + "; ".join(f"d{j + 1} {d[:, j].min():.3g} .. {d[:, j].max():.3g}" for j in range(arm.n)))
    lam = np.linalg.eigvalsh(Ms)
    print(f"   cond(U) median {np.median([np.linalg.cond(x[0]) for x in f]):.3g}, cond(D) median "
          f"{np.median(d.max(1) / d.min(1)):.3g}, lambda_min(M) {lam[:, 0].min():.3g} .. {lam[:, 0].max():.3g}, "
          f"cond(M) median {np.median(lam[:, -1] / lam[:, 0]):.3g}")


def ideal_probe(arm, sizes, k=32, seed=0):
    """Print what the sampled hulls of d and W over each cell give recombined (the factor-wise ceiling)."""
    rng = np.random.default_rng(seed)
    print("2. ideal factors (hulls of the sampled d_k and W = U^-1 over each cell, recombined W^T D^-1 W; not a bound):")
    for N in sizes:
        w = (arm.hi - arm.lo) / N
        L = arm.lo + (arm.hi - arm.lo - w) * rng.random((k, arm.lo.size))
        ex, rat = [], []
        for Mp in cell_samples(arm, L, w, rng):
            f = [reverse_ldl(M) for M in Mp]
            Ws, ds = np.array([np.linalg.inv(x[0]) for x in f]), np.array([x[1] for x in f])
            X = recombine((Ws.min(0)[None], Ws.max(0)[None]), (ds.min(0)[None], ds.max(0)[None]))
            X = (X[0][0], X[1][0])
            Xs = np.linalg.inv(Mp)
            ex.append(excess(arm, X, Xs))
            rat.append(np.median((X[1] - X[0]) / (Xs.max(0) - Xs.min(0))))
        print(f"   N = {N:>4}: excess width / max|E| (worst entry) median {np.median(ex):.3g} (max {np.max(ex):.3g}); "
              f"enclosure / sampled width (median entry) {np.median(rat):.3g}")


def schur_probe(arm, sizes, k=64, seed=0):
    """Print, per cube size, how often the bottom-up enclosure is finite, its width and its cost."""
    rng = np.random.default_rng(seed)
    print("3. bottom-up centred Schur complements (sound remainder; plain float intervals):")
    for N in sizes:
        w = (arm.hi - arm.lo) / N
        L = arm.lo + (arm.hi - arm.lo - w) * rng.random((k, arm.lo.size))
        t0 = time.process_time()
        X, piv = schur_inverse(arm, L + w / 2, np.tile(w / 2, (k, 1)))
        cpu = (time.process_time() - t0) / k
        fin = np.all(np.isfinite(X[0]) & np.isfinite(X[1]), axis=(1, 2))
        ex, rat, bad, dw, pos = [], [], 0, [], []
        for j, Mp in enumerate(cell_samples(arm, L, w, rng)):
            ds = np.array([reverse_ldl(M)[1] for M in Mp])
            dw.append([(piv[t][1][j] - piv[t][0][j]) / np.ptp(ds[:, t]) if np.ptp(ds[:, t]) > 0 else np.nan
                       for t in range(arm.n)])  # NaN: a constant pivot (d_n = M_nn)
            pos.append([piv[t][0][j] > 0 for t in range(arm.n)])
            if fin[j]:
                Xs = np.linalg.inv(Mp)
                bad += int(np.any(Xs < X[0][j] - 1e-9) or np.any(Xs > X[1][j] + 1e-9))
                ex.append(excess(arm, (X[0][j], X[1][j]), Xs))
                rat.append(np.median((X[1][j] - X[0][j]) / (Xs.max(0) - Xs.min(0))))
        med = lambda z: np.median(z) if z else np.nan  # noqa: E731
        print(f"   N = {N:>4}: [M^-1] finite on {fin.mean():.0%}; excess width / max|E| (worst entry) median "
              f"{med(ex):.3g}; enclosure / sampled width (median entry) {med(rat):.3g}; {bad} cells with a sampled "
              f"M^-1 outside; {cpu * 1e3:.1f} ms CPU per cell (batches of {k})")
        print("      pivot lower end > 0: " + " ".join(f"{v:.0%}" for v in np.mean(pos, 0)) +
              "; pivot enclosure / sampled width (median; - constant): " +
              " ".join("-" if np.isnan(v) else f"{v:.3g}" for v in np.median(dw, 0)))


def cells_needed(arm, exact_remainder, k=48, seed=7, steps=14):
    """(k,) per seeded centre the largest cube fraction s of the box (bisection in log s) at which the
    bottom-up enclosure of ``[M^-1]`` is finite."""
    P = arm.lo + (arm.hi - arm.lo) * np.random.default_rng(seed).random((k, arm.lo.size))
    a, b = np.full(k, 1e-4), np.ones(k)
    for _ in range(steps):
        m = np.sqrt(a * b)
        w = (arm.hi - arm.lo) * m[:, None]
        c = np.clip(P, arm.lo + w / 2, arm.hi - w / 2)
        X, _ = schur_inverse(arm, c, w / 2, exact_remainder)
        ok = np.all(np.isfinite(X[0]) & np.isfinite(X[1]), axis=(1, 2))
        a, b = np.where(ok, m, a), np.where(ok, b, m)
    return a


class TrailingDets:
    """Exact reduced forms of minors of M (cofactor expansion along the first row, memoized)."""

    def __init__(self, arm):
        n = arm.n
        self.ctx, self.nu, self.memo = arm.forms.ctx, arm.forms.nu, {}
        self.M = [[arm.forms.polys[arm.tri.index((max(i, j), min(i, j)))] for j in range(n)] for i in range(n)]

    def reduced(self, p):
        """p with every s_t^2 replaced by 1 - c_t^2 (the reduced form of trigpoly)."""
        g = self.ctx.gens()
        for t in range(self.nu):
            if p.degrees()[t] >= 2:
                _, p = divmod(p, g[t] ** 2 + g[self.nu + t] ** 2 - 1)
        return p

    def det(self, rows, cols):
        """The reduced form of det M[rows, cols] (tuples)."""
        if (rows, cols) not in self.memo:
            if len(rows) == 1:
                v = self.M[rows[0]][cols[0]]
            else:
                v = self.ctx.from_dict({})
                for t, cc in enumerate(cols):
                    term = self.reduced(self.M[rows[0]][cc] * self.det(rows[1:], cols[:t] + cols[t + 1:]))
                    v = v + term if t % 2 == 0 else v - term
            self.memo[(rows, cols)] = v
        return self.memo[(rows, cols)]


def det_sizes(arm, full):
    """Print the terms of the exact reduced forms of det M[k:, k:] (the 7x7 one only with ``full``)."""
    D, n = TrailingDets(arm), arm.n
    print("5. exact reduced trigonometric forms of the trailing determinants (python-flint):")
    for k in range(n - 1, -1 if full else 0, -1):
        t0 = time.process_time()
        p = D.det(tuple(range(k, n)), tuple(range(k, n)))
        print(f"   det M[{k + 1}:, {k + 1}:] ({n - k}x{n - k}): {len(p.monoms())} terms ({time.process_time() - t0:.1f} s CPU)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="franka-panda")
    ap.add_argument("--dets", action="store_true", help="also the exact form of det M (about 2 minutes)")
    args = ap.parse_args(argv)
    # an enclosure that is the whole line computes with inf (and 0 * inf, inf - inf: NaN), mapped to infinite
    # ends where it matters (ipos_inv, imul, the finiteness test of schur_inverse): no warnings for those
    np.seterr(all="ignore")
    t0 = time.process_time()
    arm = Arm(args.case)
    print(f"{args.case}: box of {', '.join(arm.names)} (M does not depend on the others); "
          f"sampled max |E_ii|: " + " ".join(f"{v:.3g}" for v in np.diag(arm.emax)))
    pivot_stats(arm)
    ideal_probe(arm, (16, 32, 64, 128, 256))
    schur_probe(arm, (8, 16, 32, 64, 128, 256))
    print("4. cube size 1/N at which the bottom-up enclosure of [M^-1] is finite (48 seeded centres; "
          "cells = N^6, against ~4e5 affordable in 600 s):")
    for label, exact in (("sound remainder", False), ("remainder dropped (NOT sound: a perfect remainder's ceiling)", True)):
        s = cells_needed(arm, exact)
        print(f"   {label}: N median {np.median(1 / s):.3g} (least {np.min(1 / s):.3g}, most {np.max(1 / s):.3g}); "
              f"cells for the box median {np.median(s ** -arm.lo.size):.2g}, mean {np.mean(s ** -arm.lo.size):.2g}")
    det_sizes(arm, args.dets)
    print(f"(probe {time.process_time() - t0:.0f} s CPU)")


if __name__ == "__main__":
    main()
