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
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}")
    cell = _Cell(fun, kern, lo, hi, units)
    if method == "taylor":
        _taylor_bounds(cell)
    elif method == "affine":
        _affine_bounds(cell)
    else:
        _interval_bounds(cell, method == "centred" and kern.smooth)
    return cell.L, cell.U, cell.yc, cell.c, cell.score, cell.mono


class _Cell:
    """One cell being bounded: its balls, the centre values, the results so far."""

    def __init__(self, fun, kern, lo, hi, units):
        self.fun, self.kern, self.lo, self.hi, self.units = fun, kern, lo, hi, units
        self.n, self.ms = fun.n, len(kern.sel)
        self.X, self.Cb, self.R, self.c = _cell_setup(lo, hi)
        self.P = fun.params
        self.yc = kern.val(self.Cb + self.P)
        self.L, self.U = [], []
        self.score = [0.0] * self.n
        self.mono = [None] * self.ms

    def unbounded(self, k):
        """Output k has no finite enclosure on the cell."""
        self.L.append(-INF)
        self.U.append(INF)
        _inf_score(self.score, self.kern.jrows[k], self.R)

    def taylor_inputs(self):
        """Input nodes (centre + unit row per active dimension) and the radius column."""
        R = self.R
        active = [i for i in range(self.n) if R[i] is not None]
        units = _unit_rows(self.units, len(active))
        Z, p = [], 0
        for i in range(self.n):
            if R[i] is None:
                Z.append((self.X[i], None))
            else:
                Z.append((self.Cb[i], units[p]))
                p += 1
        Z += [(b, None) for b in self.P]
        Rm = arb_mat(len(active), 1, [R[i] for i in active]) if active else None
        return active, Z, Rm


def _taylor_bounds(cell):
    """First-order Taylor forms of [y, dy/dx], the second-order centred bound
    and the certain gradient signs (the monotonicity data)."""
    kern, n, ms, lo, hi, R, yc = cell.kern, cell.n, cell.ms, cell.lo, cell.hi, cell.R, cell.yc
    active, Z, Rm = cell.taylor_inputs()
    kinks = [0]
    out = kern.full.affine(Z, Rm, kinks)
    smooth_here = kern.c1 or (kern.smooth and kinks[0] == 0)
    for k in range(ms):
        v, a = out[k]
        rng = v if a is None else v + (a * Rm)[0, 0]
        if not rng.is_finite():
            cell.unbounded(k)
            continue
        lk, uk = arb_lower_float(rng), arb_upper_float(rng)
        rows = [out[ms + k * n + i] for i in active]
        rngs = [node_range(node, Rm) for node in rows]
        if all(g.is_finite() for g in rngs):
            for p, i in enumerate(active):
                cell.score[i] += float(rngs[p].abs_upper()) * (hi[i] - lo[i])
            if kern.smooth and yc[k].is_finite():
                l2, u2 = _second_order(yc[k], rows, active, R)
                lk = max(lk, arb_lower_float(l2))
                uk = min(uk, arb_upper_float(u2))
            if smooth_here and yc[k].is_finite():
                cell.mono[k] = [(i, 1 if g > 0 else -1) for i, g in zip(active, rngs) if g > 0 or g < 0]
        else:
            _inf_score(cell.score, kern.jrows[k], R)
        cell.L.append(lk)
        cell.U.append(uk)


def _affine_bounds(cell):
    """The range of the first-order Taylor form of y."""
    active, Z, Rm = cell.taylor_inputs()
    out = cell.kern.val.affine(Z, Rm)
    for k in range(cell.ms):
        v, a = out[k]
        rng = v if a is None else v + (a * Rm)[0, 0]
        if not rng.is_finite():
            cell.unbounded(k)
            continue
        cell.L.append(arb_lower_float(rng))
        cell.U.append(arb_upper_float(rng))
        if a is not None:
            for p, i in enumerate(active):
                cell.score[i] += float(a[0, p].abs_upper()) * (cell.hi[i] - cell.lo[i])


def _interval_bounds(cell, centred):
    """Natural interval extension, intersected with the mean-value form if ``centred``."""
    kern, n, ms, lo, hi, R, yc = cell.kern, cell.n, cell.ms, cell.lo, cell.hi, cell.R, cell.yc
    out = kern.full(cell.X + cell.P) if centred else kern.val(cell.X + cell.P)
    for k in range(ms):
        nat = out[k]
        if not nat.is_finite():
            cell.unbounded(k)
            continue
        lk, uk = arb_lower_float(nat), arb_upper_float(nat)
        if centred:
            base = ms + k * n
            jr = kern.jrows[k]
            if yc[k].is_finite():
                acc = yc[k]
                for i in jr:
                    if R[i] is not None:
                        acc = acc + out[base + i] * R[i]
                if acc.is_finite():
                    lk = max(lk, arb_lower_float(acc))
                    uk = min(uk, arb_upper_float(acc))
            for i in jr:
                if R[i] is not None:
                    j = out[base + i]
                    cell.score[i] = cell.score[i] + float(j.abs_upper()) * (hi[i] - lo[i]) if j.is_finite() else INF
        else:
            for i in kern.jrows[k]:  # no derivative information: widest first
                cell.score[i] = max(cell.score[i], hi[i] - lo[i])
        cell.L.append(lk)
        cell.U.append(uk)
