"""Certified bounds of selected outputs on one cell of a box.

Part of :mod:`dracon.verify.certify.arb_engine`. ``cell_bounds`` evaluates a compiled
``_Kernel`` (:mod:`dracon.verify.certify.arb_tape`) on one cell with one of
:data:`METHODS` and returns outward-rounded float bounds per output, the
enclosures at the cell centre, a bisection score per dimension and, for
``"taylor"``, the certain gradient signs used by the monotonicity test of
the branch and bound (:mod:`dracon.verify.certify.arb_bb`). ``_second_order``
is the second-order centred bound built from the Taylor forms of the
gradient.
"""

from __future__ import annotations

import math

from flint import arb, arb_mat

from dracon.verify.certify.arb_taylor import HALF, node_range
from dracon.verify.certify.arb_ops import (
    INF,
    ONE,
    TWO,
    ZERO,
    arb_lower_float,
    arb_upper_float,
)

__all__ = ["METHODS"]

METHODS = ("taylor", "affine", "centred", "natural")


def _qmax(p, A, r):
    """Exact upper bound of max over s in [0, r] of p s + A s^2 / 2.

    ``p``, ``A``, ``r`` are exact arbs (``r >= 0``); returns an exact arb.
    """
    best = (p * r + A * r * r * HALF).upper()
    if best < 0:
        best = ZERO  # s = 0
    if A < 0:
        s = -p / A
        if not (s < 0 or s > r):
            # concave: the vertex value bounds the parabola on the whole line
            v = (-(p * p) / (A * TWO)).upper()
            if v > best:
                best = v
    return best


def _second_order(fc, rows, active, R):
    """Second-order centred bounds from the affine forms of the gradient.

    With J_i(x) in {w_i + alpha_i . (x - c)} on the cell (w_i in v_i,
    alpha_i in a_i), integrating along the segment c -> c + delta gives
        f(c + delta) - f(c) in sum_i W_i delta_i
                               + 1/2 sum_ij A_ij delta_i delta_j
    with W_i in v_i, A_ij in a_i[j]. Each diagonal term is a parabola in one
    delta_i (bounded exactly); the off-diagonal terms by |A_ij| r_i r_j.

    Parameters
    ----------
    fc : flint.arb
        Enclosure of f(c).
    rows : list of tuple
        (d,) affine nodes (v_i, a_i) of dy/dx_i for the active dimensions.
    active : list of int
    R : list of flint.arb
        (n,) balls 0 +/- r_i (None for zero-width dimensions).

    Returns
    -------
    lower, upper : flint.arb
        Exact arbs bounding f on the cell.
    """
    up = fc.upper()
    lo = fc.lower()
    cross = ZERO
    rs = [R[i].rad() for i in active]
    for p, (v, a) in enumerate(rows):
        r = rs[p]
        wlo, whi = v.lower(), v.upper()
        if a is None:
            alo = ahi = ZERO
        else:
            d = a[0, p]
            alo, ahi = d.lower(), d.upper()
        u1, u2 = _qmax(whi, ahi, r), _qmax(-wlo, ahi, r)
        up = up + (u1 if u1 > u2 else u2)
        l1, l2 = _qmax(-wlo, -alo, r), _qmax(whi, -alo, r)
        lo = lo - (l1 if l1 > l2 else l2)
        if a is not None:
            for q in range(len(rows)):
                if q != p:
                    cross = cross + a[0, q].abs_upper() * (r * rs[q])
    cross = cross * HALF
    return (lo - cross).lower(), (up + cross).upper()


def _cell_setup(lo, hi):
    """Balls of one cell: box X, centre c, radius balls R (None if width 0)."""
    X, Cb, R, c = [], [], [], []
    for a, b in zip(lo, hi):
        if a == b:
            xb = arb(a)
            X.append(xb)
            Cb.append(xb)
            R.append(None)
            c.append(a)
        else:
            m = 0.5 * (a + b)
            if not a <= m <= b:  # overflow of a + b
                m = min(max(a + 0.5 * (b - a), a), b)
            r = math.nextafter(max(b - m, m - a), INF)  # >= the exact radius
            X.append(arb(m, r))  # contains [a, b]
            Cb.append(arb(m))
            R.append(arb(0, r))  # contains X - m
            c.append(m)
    return X, Cb, R, c


def _unit_rows(cache, d):
    if cache is None:
        return _units(d)
    if d not in cache:
        cache[d] = _units(d)
    return cache[d]


def _units(d):
    """Unit rows e_p as arb_mat (1, d)."""
    out = []
    for p in range(d):
        e = arb_mat(1, d)
        e[0, p] = ONE
        out.append(e)
    return out


def _inf_score(score, deps, R):
    """No finite enclosure: prefer the dimensions the output depends on."""
    for i in deps:
        if R[i] is not None:
            score[i] = INF


def cell_bounds(fun, kern, lo, hi, method="taylor", units=None):
    """Bounds of the selected outputs on one cell.

    Parameters
    ----------
    fun : ArbFunction
    kern : _Kernel
    lo, hi : list of float
        (n,) cell corners.
    method : {"taylor", "affine", "centred", "natural"}
    units : dict, optional
        Cache ``{d: unit rows}`` kept by the caller.

    Returns
    -------
    L, U : list of float
        (k,) certified lower/upper bounds per selected output.
    yc : list of flint.arb
        (k,) enclosures at the centre ``c``.
    c : list of float
        (n,) centre (a double point inside the cell).
    score : list of float
        (n,) bisection score: width_i * sum_k |dy_k/dx_i| (inf if unknown,
        0 for zero-width dimensions).
    mono : list
        (k,) per output: None, or the list of ``(i, sign)`` for which the
        sign of dy_k/dx_i is certain on the cell (``"taylor"`` only, and
        only where the function is C^1 around the cell: no jump in the
        graph, and every fabs / fmin / fmax argument away from its kink).
    """
    n = fun.n
    X, Cb, R, c = _cell_setup(lo, hi)
    P = fun.params
    ms = len(kern.sel)
    up, down = arb_upper_float, arb_lower_float
    yc = kern.val(Cb + P)
    L, U = [], []
    score = [0.0] * n
    mono = [None] * ms
    if method == "taylor":
        active = [i for i in range(n) if R[i] is not None]
        units = _unit_rows(units, len(active))
        Z = []
        p = 0
        for i in range(n):
            if R[i] is None:
                Z.append((X[i], None))
            else:
                Z.append((Cb[i], units[p]))
                p += 1
        Z += [(b, None) for b in P]
        Rm = arb_mat(len(active), 1, [R[i] for i in active]) if active else None
        kinks = [0]
        out = kern.full.affine(Z, Rm, kinks)
        smooth_here = kern.c1 or (kern.smooth and kinks[0] == 0)
        for k in range(ms):
            v, a = out[k]
            rng = v if a is None else v + (a * Rm)[0, 0]
            if not rng.is_finite():
                L.append(-INF)
                U.append(INF)
                _inf_score(score, kern.jrows[k], R)
                continue
            lk, uk = down(rng), up(rng)
            base = ms + k * n
            rows, rngs = [], []
            for i in active:
                node = out[base + i]
                rows.append(node)
                rngs.append(node_range(node, Rm))
            if all(g.is_finite() for g in rngs):
                for p, i in enumerate(active):
                    score[i] += float(rngs[p].abs_upper()) * (hi[i] - lo[i])
                if kern.smooth and yc[k].is_finite():
                    l2, u2 = _second_order(yc[k], rows, active, R)
                    lk = max(lk, down(l2))
                    uk = min(uk, up(u2))
                if smooth_here and yc[k].is_finite():
                    mono[k] = [
                        (i, 1 if g > 0 else -1)
                        for i, g in zip(active, rngs)
                        if g > 0 or g < 0
                    ]
            else:
                _inf_score(score, kern.jrows[k], R)
            L.append(lk)
            U.append(uk)
        return L, U, yc, c, score, mono
    if method == "affine":
        active = [i for i in range(n) if R[i] is not None]
        units = _unit_rows(units, len(active))
        Z = []
        p = 0
        for i in range(n):
            if R[i] is None:
                Z.append((X[i], None))
            else:
                Z.append((Cb[i], units[p]))
                p += 1
        Z += [(b, None) for b in P]
        Rm = arb_mat(len(active), 1, [R[i] for i in active]) if active else None
        out = kern.val.affine(Z, Rm)
        for k in range(ms):
            v, a = out[k]
            rng = v if a is None else v + (a * Rm)[0, 0]
            if not rng.is_finite():
                L.append(-INF)
                U.append(INF)
                _inf_score(score, kern.jrows[k], R)
                continue
            L.append(down(rng))
            U.append(up(rng))
            if a is not None:
                for p, i in enumerate(active):
                    score[i] += float(a[0, p].abs_upper()) * (hi[i] - lo[i])
        return L, U, yc, c, score, mono
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}")
    centred = method == "centred" and kern.smooth
    out = kern.full(X + P) if centred else kern.val(X + P)
    for k in range(ms):
        nat = out[k]
        if not nat.is_finite():
            L.append(-INF)
            U.append(INF)
            _inf_score(score, kern.jrows[k], R)
            continue
        lk, uk = down(nat), up(nat)
        if centred:
            base = ms + k * n
            jr = kern.jrows[k]
            if yc[k].is_finite():
                acc = yc[k]
                for i in jr:
                    ri = R[i]
                    if ri is not None:
                        acc = acc + out[base + i] * ri
                if acc.is_finite():
                    lk = max(lk, down(acc))
                    uk = min(uk, up(acc))
            for i in jr:
                if R[i] is not None:
                    j = out[base + i]
                    if j.is_finite():
                        score[i] += float(j.abs_upper()) * (hi[i] - lo[i])
                    else:
                        score[i] = INF
        else:
            for i in kern.jrows[k]:  # no derivative information: widest first
                score[i] = max(score[i], hi[i] - lo[i])
        L.append(lk)
        U.append(uk)
    return L, U, yc, c, score, mono
