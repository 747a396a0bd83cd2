"""The float back end of the branch and bound: certified maxima and ``<=`` checks.

:class:`FloatBackend` bounds batches of cells with the outward-rounded
float64 evaluator :func:`dracon.verify.certify.float_tape.evaluate_cells` (or
a problem's own ``batch_evaluate``, see :mod:`dracon.verify.certify.quadratic`)
for the shared driver :func:`dracon.verify.certify.branch.branch_and_bound`;
:func:`certified_max`, :func:`certified_max_abs` and :func:`certify_le` wrap
it. Soundness of the enclosures and of the monotonicity rule: the docstring
of :mod:`dracon.verify.certify.float_engine`; of the search: that of
:mod:`dracon.verify.certify.branch`.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from dracon.verify.certify import float_scalar
from dracon.verify.certify.branch import Evaluated, Goal, branch_and_bound, deadline_of, le_result, max_result
from dracon.verify.certify.float_tape import evaluate_cells, float_bounds
from dracon.verify.certify.float_ops import check_fpu
from dracon.verify.certify.results import DEFAULT_WORK, UnsupportedOperationError
from dracon.verify.certify.sxgraph import check_box, select_outputs

__all__ = ["FloatBackend", "certified_max", "certified_max_abs", "certify_le"]

_INF = math.inf


# Small read-only arrays the searches reuse, made once per key (functools.lru_cache: the
# arrays are never written, so sharing them cannot change a result).


def _read_only(*arrays):
    for a in arrays:
        a.setflags(write=False)
    return arrays[0] if len(arrays) == 1 else arrays


@functools.lru_cache(maxsize=64)
def _unit_sample(seed, n):
    """The (256, n) uniform sample of ``seed_points``: the same for every box, drawn once."""
    return _read_only(np.random.default_rng(seed).random((256, n)))


@functools.lru_cache(maxsize=256)
def _corner_masks(n, act):
    """The (2^a, n) masks of the corners of the active dimensions ``act``, in ``seed_points``' order."""
    m = np.zeros((2 ** len(act), n), dtype=bool)
    for bits in range(2 ** len(act)):
        for t, i in enumerate(act):
            m[bits, i] = bool(bits >> t & 1)
    return _read_only(m)


@functools.lru_cache(maxsize=64)
def _components(ms, absolute):
    """The items' rows and signs of ``ms`` outputs (arrays, and the same as lists)."""
    signs = (1.0, -1.0) if absolute else (1.0,)
    k = np.array([k for k in range(ms) for _ in signs])
    s = np.array([s for _ in range(ms) for s in signs])
    _read_only(k, s)
    return k, s, k.tolist(), s.tolist()


@functools.lru_cache(maxsize=64)
def _minus_inf(k):
    """np.full(k, -inf), read only (copied where written)."""
    return _read_only(np.full(k, -_INF))


@functools.lru_cache(maxsize=None)
def _all_kept(k):
    """np.ones(k, dtype=bool), read only (the keep field of a small batch; nothing writes into it)."""
    return _read_only(np.ones(k, dtype=bool))


@functools.lru_cache(maxsize=None)
def _none_dirty(k):
    """np.zeros(k, dtype=bool), read only (the dirty field of a small batch without faces)."""
    return _read_only(np.zeros(k, dtype=bool))


class FloatBackend:
    """Bounds of the objective (max of the selected outputs, of ``|y|`` if
    ``absolute``) on batches of cells in outward-rounded float64.

    Each output and sign of ``|y_k| = max(y_k, -y_k)`` is its own item of the
    pool (``components``), so a cell is bisected for the part that needs it.
    """

    #: most cells whose evaluation ends in Python floats (the same values)
    SMALL_FINISH = 4

    def __init__(self, fun, sel, absolute, centred, seed=0, prune=False):
        self.fun, self.sel, self.absolute, self.centred, self.seed = fun, sel, absolute, centred, seed
        #: "max" searches: points_lower skips the seed points that cannot hold the best value
        self.prune = prune
        self.n = fun.n
        self.kern = fun.kernel(sel)
        self.comps_k, self.comps_s, self.rows_list, self.signs_list = _components(len(sel), bool(absolute))
        self.use_mono = centred and self.kern.smooth
        self._batch = getattr(fun, "batch_evaluate", None)
        #: the fixed parameters' intervals as lists (FloatFunction.param_list; read only), None
        #: for a problem without them
        self.params = fun.param_list() if hasattr(fun, "param_list") else None
        # the enclosure at the best point seen so far (the witness the search
        # returns), kept for the re-check at the end: (value, point bytes, lo, hi),
        # lo and hi (ms,) arrays or lists of floats
        self._best_point = (-_INF, None, None, None)

    def components(self):
        return np.arange(self.comps_k.size)

    def seed_points(self, lo, hi, hints):
        """Centre, corners (up to 10 free dimensions), 256 seeded random points, hints."""
        n = self.n
        L, H = lo.tolist(), hi.tolist()
        act = tuple(i for i, (a, b) in enumerate(zip(L, H)) if b > a)  # free dimensions
        nc = 2 ** len(act) if len(act) <= 10 else 0
        P = np.empty((1 + nc + 256, n))
        if nc == 2 and n == 1:  # one free dimension: the centre, lo, hi (the rows below, written out)
            P[:3, 0] = (0.5 * (L[0] + H[0]), L[0], H[0])
        else:
            P[0] = [0.5 * (a + b) for a, b in zip(L, H)]  # 0.5 * (lo + hi) (the same floats)
            if nc:
                # corner ``bits``: hi in the active dimensions whose bit is set, lo elsewhere
                P[1:1 + nc] = np.where(_corner_masks(n, act), hi, lo)
        S = P[1 + nc:]
        np.multiply(hi - lo, _unit_sample(self.seed, n), out=S)  # lo + (hi - lo) * u, in place
        np.add(lo, S, out=S)
        if hints is None:
            return P
        H = np.atleast_2d(np.asarray(hints, dtype=float))
        if H.shape[1] != n:
            raise ValueError(f"lower_hint points must have {n} coordinates")
        H = H[np.all(np.isfinite(H), axis=1)]
        return np.vstack([P, np.minimum(np.maximum(H, lo), hi)])

    def _objective_lower(self, clo, chi):
        """(k,) certain lower bound of the objective at points, from (k, ms)."""
        with np.errstate(invalid="ignore"):
            v = np.maximum(clo, -chi) if self.absolute else clo.copy()
        v = np.where(np.isfinite(clo) & np.isfinite(chi), v, -_INF)
        return np.max(v, axis=1)

    def _keep_best(self, P, vals, clo, chi):
        """Remember the enclosure at the first point of largest value if it
        beats the best so far (the rule by which the search takes its witness)."""
        if vals.size:
            j = int(np.argmax(vals))
            if vals[j] > self._best_point[0]:
                self._best_point = (float(vals[j]), P[j].tobytes(), clo[j].copy(), chi[j].copy())

    def points_lower(self, P):
        """(k,) a value certainly attained at each point of ``P`` (k, n) (-inf
        at points skipped as not holding the largest one, see :meth:`_pruned`)."""
        if self.prune and P.shape[0] > 4 and self.params is not None:
            g = float_scalar.float_objective(self.kern.val, P, self.params[0], self.absolute)
            if g is not None:
                return self._pruned(P, g)
        plo, phi = self.fun.eval_points(P, output=self.sel)
        vals = self._objective_lower(plo, phi)
        self._keep_best(P, vals, plo, phi)
        return vals

    def _pruned(self, P, g):
        """points_lower, with the enclosures only where the best value can be.

        ``g`` is the objective in plain floats along the value tape, an upper
        bound of the attained value at each point (``float_scalar.float_objective``).
        The point of largest ``g`` is enclosed first, giving ``v0``; a point
        with ``g < v0`` has an attained value below ``v0``, so it is neither
        the largest value nor tied with it, the only thing a ``"max"`` search
        takes from a batch of values: it gets -inf. Every other point is
        enclosed, so the best value and the first point holding it are those
        of enclosing every point, bit for bit.
        """
        j0 = int(g.argmax())  # the first NaN if there is one (then NaN counts as +inf)
        nan = g[j0] != g[j0]
        if nan:
            j0 = int(np.where(np.isnan(g), _INF, g).argmax())
        ms = len(self.sel)
        if ms == 1 and float_scalar.supported(self.kern.val):
            # one output: the attained value of one point in Python floats
            # (_objective_lower's rule on a single entry)
            check_fpu()
            pl, ph = self.params
            x = P[j0].tolist()
            (a,), (b,) = float_scalar.run_interval(self.kern.val, x + pl, x + ph)
            v0 = float_scalar.point_value(a, b, self.absolute)
            lo0 = hi0 = None  # np.array([[a]]), np.array([[b]]) where needed
        else:
            lo0, hi0 = self._enclose(P[j0:j0 + 1])
            v0 = self._objective_lower(lo0, hi0)[0]
        if not nan and v0 == v0:  # no NaN in g or v0: ~(g < v0) is g >= v0
            keep = g >= v0
            only = keep[j0] and np.count_nonzero(keep) == 1
        else:
            keep, only = ~(g < v0), False  # NaN keeps its point
        vals = _minus_inf(P.shape[0]).copy()
        if only:  # (np.nonzero(keep) is [j0])
            vals[j0] = v0
            if v0 > self._best_point[0]:  # _keep_best on the one point
                self._best_point = (float(v0), P[j0].tobytes(), [a] if lo0 is None else lo0[0].copy(),
                                    [b] if hi0 is None else hi0[0].copy())
            return vals
        idx = np.nonzero(keep)[0]  # in P's order
        plo, phi = self._enclose(P[idx])
        vals[idx] = self._objective_lower(plo, phi)
        self._keep_best(P[idx], vals[idx], plo, phi)
        return vals

    def _enclose(self, X):
        """(k, ms) enclosures of the selected outputs at points (Python floats for a few)."""
        kern = self.kern
        if X.shape[0] <= 4 and float_scalar.supported(kern.val):
            check_fpu()
            pl, ph = self.params
            rows = [float_scalar.run_interval(kern.val, x + pl, x + ph) for x in X.tolist()]
            return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
        return self.fun.eval_points(X, output=self.sel)

    def evaluate(self, lo, hi, comp):
        if comp.size <= self.SMALL_FINISH:
            ev = self._evaluate_small(lo, hi, comp)
            if ev is not None:
                return ev
        if self._batch is not None:
            ev = self._batch(self.kern, lo, hi, self.comps_k[comp], self.comps_s[comp], self.centred)
        else:
            ev = evaluate_cells(self.fun, self.kern, lo, hi, self.comps_k[comp], self.comps_s[comp], self.centred)
        if comp.size <= self.SMALL_FINISH:
            return self._finish_small(lo, hi, comp, ev)
        clo, chi = lo.copy(), hi.copy()
        dirty = np.zeros(comp.size, dtype=bool)
        if self.use_mono:
            # monotone on the cell: its maximum is on the face it increases towards
            up_face = ev.inc
            lo_face = ev.dec | ev.flat
            dirty = np.any(up_face | lo_face, axis=1)
            clo = np.where(up_face, chi, clo)
            chi = np.where(lo_face, clo, chi)
        score = np.where(chi > clo, ev.score, 0.0)
        vals = self._objective_lower(ev.clo, ev.chi)
        self._keep_best(ev.c, vals, ev.clo, ev.chi)

        return Evaluated(clo, chi, ev.ub, np.ones(comp.size, dtype=bool), dirty, score, ev.c, vals,
                         int(comp.size))

    def _evaluate_small(self, lo, hi, comp):
        """:meth:`evaluate` of a few cells that ``evaluate_cells`` bounds in Python floats
        (``float_scalar.small_items``, under the same conditions and after the same FPU
        check), finished in Python floats too: the same values without the numpy
        arrays in between. None where ``evaluate_cells`` takes its array path."""
        aff = getattr(self.fun, "affine", False)  # (read as evaluate_cells reads it)
        k, n = lo.shape
        if (self._batch is not None or self.params is None or k > 2 * float_scalar.SMALL_CELLS
                or not float_scalar.usable(self.kern, n, self.centred, aff) or not float_scalar.few_cells(lo, hi)):
            return None
        check_fpu()
        plo, phi = self.params
        L, H = lo.tolist(), hi.tolist()
        ci = comp.tolist()
        items = float_scalar.small_items(self.kern, L, H, [self.rows_list[j] for j in ci],
                                         [self.signs_list[j] for j in ci], self.centred, plo, phi, aff)
        return self._finish_items(L, H, items)

    def _finish_items(self, L, H, items):
        """The end of :meth:`_finish_small` on ``float_scalar.small_items``'s lists."""
        k, n = len(items), len(L[0])
        rows, dirty, vals = [], [], []
        one, mono, absolute = len(self.sel) == 1, self.use_mono, self.absolute
        for lj, hj, it in zip(L, H, items):
            # (inc, dec and flat hold bools: any() is ``True in``)
            d = mono and (True in it[7] or True in it[8] or True in it[9])
            if d:  # else the face is the cell itself
                up, down = it[7], [p or q for p, q in zip(it[8], it[9])]
                lj = [b if u else a for a, b, u in zip(lj, hj, up)]
                hj = [a if w else b for a, b, w in zip(lj, hj, down)]
            dirty.append(d)
            v = 0.0
            if one:  # float_scalar.point_value(a, b, absolute) written out
                a, b = it[4][0], it[5][0]
                v = (a if (not absolute or a > -b) else -b) if (math.isfinite(a) and math.isfinite(b)) else -_INF
            vals.append(v)
            rows.append(lj + hj + [t if b > a else 0.0 for a, b, t in zip(lj, hj, it[6])] + it[3] + [it[2], v])
        if not one:
            vals = self._objective_lower(np.array([it[4] for it in items]), np.array([it[5] for it in items]))
            vals = vals.tolist()
            for r, v in zip(rows, vals):
                r[-1] = v
        # _keep_best's rule: the first point of largest value, if it beats the best so far
        # (max(range(k), key=vals.__getitem__) written out: a later value replaces only if larger)
        j = 0
        for i in range(1, k):
            if vals[i] > vals[j]:
                j = i
        if vals[j] > self._best_point[0]:
            it = items[j]
            self._best_point = (float(vals[j]), np.array(it[3], dtype=float).tobytes(), list(it[4]), list(it[5]))
        # one (k, 4 n + 2) array, the fields its column blocks (read only downstream)
        A = np.array(rows, dtype=float).reshape(k, 4 * n + 2)
        return Evaluated(A[:, :n], A[:, n:2 * n], A[:, 4 * n], _all_kept(k),
                         np.array(dirty, dtype=bool) if True in dirty else _none_dirty(k),
                         A[:, 2 * n:3 * n], A[:, 3 * n:4 * n], A[:, 4 * n + 1], k)

    def _finish_small(self, lo, hi, comp, ev):
        """The end of :meth:`evaluate` for a few cells, in Python floats
        (selections, and the objective rule of one output: the same values)."""
        k = comp.size
        L, H, sc = lo.tolist(), hi.tolist(), ev.score.tolist()
        inc, dec, flat = ev.inc.tolist(), ev.dec.tolist(), ev.flat.tolist()
        dirty = [False] * k
        if self.use_mono:
            for j in range(k):
                up = inc[j]
                down = [p or q for p, q in zip(dec[j], flat[j])]
                dirty[j] = any(up) or any(down)
                lj, hj = L[j], H[j]
                lj = [b if u else a for a, b, u in zip(lj, hj, up)]
                H[j] = [a if w else b for a, b, w in zip(lj, hj, down)]
                L[j] = lj
        score = [[t if b > a else 0.0 for a, b, t in zip(lj, hj, sj)] for lj, hj, sj in zip(L, H, sc)]
        if len(self.sel) == 1:
            vals = []
            for a, b in zip(ev.clo[:, 0].tolist(), ev.chi[:, 0].tolist()):
                if math.isfinite(a) and math.isfinite(b):
                    vals.append(float(np.maximum(a, -b)) if self.absolute else a)
                else:
                    vals.append(-_INF)
            vals = np.array(vals)
        else:
            vals = self._objective_lower(ev.clo, ev.chi)
        self._keep_best(ev.c, vals, ev.clo, ev.chi)
        n = lo.shape[1]
        return Evaluated(np.array(L, dtype=float).reshape(k, n), np.array(H, dtype=float).reshape(k, n), ev.ub,
                         np.ones(k, dtype=bool), np.array(dirty, dtype=bool), np.array(score, dtype=float).reshape(k, n),
                         ev.c, vals, int(k))

    def choose_split(self, lo, hi, score):
        """The dimension of largest score, if positive and splittable, else -1."""
        d = np.argmax(score, axis=1)
        ar = np.arange(d.size)
        a, b = lo[ar, d], hi[ar, d]
        mid = 0.5 * (a + b)
        return np.where((score[ar, d] > 0) & (a < mid) & (mid < b), d, -1)

    def objective_float(self, x):
        y = self.fun.eval_float(x)
        if len(self.sel) == 1:  # the max of one value: the value
            v = float(y[self.sel[0]])
            v = abs(v) if self.absolute else v
            return v if math.isfinite(v) else math.nan
        y = y[list(self.sel)]
        if self.absolute:
            y = np.abs(y)
        return float(np.max(y)) if np.all(np.isfinite(y)) else math.nan

    def point_enclosure(self, x):
        _, key, plo, phi = self._best_point
        if key is None or np.asarray(x, dtype=float).tobytes() != key:
            # not the kept point: evaluate (the same tape, so the same bits)
            plo, phi = self.fun.eval_points(np.atleast_2d(x), output=self.sel)
            plo, phi = plo[0], phi[0]
        if len(plo) == 1:  # one output: the rule below on floats
            a, b = float(plo[0]), float(phi[0])
            if not self.absolute:
                return a, b
            # np.minimum / np.maximum of two floats: NaN from either, the second on a tie
            p, q = abs(a), abs(b)
            lo_ = 0.0 if (a <= 0 and b >= 0) else (p if (p < q or p != p) else q)
            return lo_, (p if (p > q or p != p) else q)
        plo, phi = np.asarray(plo, dtype=float), np.asarray(phi, dtype=float)
        if self.absolute:
            with np.errstate(invalid="ignore"):
                lo_ = np.where((plo <= 0) & (phi >= 0), 0.0, np.minimum(np.abs(plo), np.abs(phi)))
            plo, phi = lo_, np.maximum(np.abs(plo), np.abs(phi))
        return float(np.max(plo)), float(np.max(phi))


#: the Goals of searches without a clock, a progress callback or an evaluator, by their
#: arguments and the arguments' types (frozen, so shared)
_GOALS = {}


def _goal(mode, gap, tiny, thr, work, max_seconds, batch, progress, evaluator, deadline):
    plain = progress is None and evaluator is None and deadline is None and max_seconds is None
    if not plain:
        return Goal(mode, gap, tiny, thr, int(work), max_seconds, int(batch), progress, evaluator, deadline)
    key = (mode, type(gap), gap, type(tiny), tiny, thr, work, batch)
    g = _GOALS.get(key)
    if g is None:
        if len(_GOALS) > 64:
            _GOALS.clear()
        g = _GOALS[key] = Goal(mode, gap, tiny, thr, int(work), None, int(batch))
    return g


def certified_max(fun, lo, hi, *, output=None, absolute=False, gap=1e-2, tiny=1e-12,
                  work=DEFAULT_WORK, max_seconds=None, lower_hint=None, batch=4096, progress=None,
                  method="centred", evaluator=None):
    """Certified maximum of an output (or the max of several) over a box.

    Parameters
    ----------
    fun : FloatFunction
    lo, hi : array_like
        (n,) box corners (doubles); a zero-width dimension is a fixed value.
    output : int, str, sequence or None
        Output(s); a sequence means the objective is their max; None needs a
        scalar function.
    absolute : bool
        Maximize ``|y_k|``.
    gap : float
        Stop when ``upper - lower <= gap * max(|lower|, tiny)``.
    tiny : float
        Floor of the gap scale.
    work : int
        Most cells to evaluate (the deterministic budget: the same call gives
        the same result on any machine).
    max_seconds : float or None
        Optional wall-clock cap on top of ``work`` (None: no cap; with a cap
        the result may depend on the machine's speed).
    lower_hint : array_like, optional
        (k, n) or (n,) points (projected into the box) seeding the attained
        value.
    batch : int
        Cells bisected per round (each gives two children, evaluated at once).
    progress : callable, optional
        Called about every 0.25 s with a dict (lower, upper, work, seconds, open).
    method : {"centred", "natural"}
        Mean-value form (with the monotonicity rule) or natural enclosure.
    evaluator : object, optional
        Bounds the batches of cells (:mod:`dracon.verify.certify.parallel`;
        None: in this process). The result does not depend on it.

    Returns
    -------
    MaxResult
        ``method`` is ``"vec-centred"`` or ``"vec-natural"``.
    """
    deadline = deadline_of(max_seconds)  # the cap counts the kernel's compilation too
    sel = select_outputs(fun, output)
    if output is None and fun.m != 1:
        raise ValueError(f"the function has {fun.m} outputs: choose output=")
    if method not in ("centred", "natural"):
        raise ValueError("method must be 'centred' or 'natural'")
    lo, hi = check_box(fun, lo, hi)
    be = FloatBackend(fun, sel, absolute, method == "centred", prune=True)
    r = branch_and_bound(be, lo, hi, _goal("max", gap, tiny, None, work, max_seconds, batch, progress, evaluator, deadline),
                         lower_hint)
    notes = []
    if method == "centred" and not be.kern.smooth:
        notes.append("graph has jumps: mean-value form off, natural enclosure only")
    return max_result(r, be, sel, absolute, "vec-" + method, tiny, notes)


def certified_max_abs(fun, lo, hi, **kw):
    """:func:`certified_max` with ``absolute=True`` (maximum of ``|y|``)."""
    return certified_max(fun, lo, hi, absolute=True, **kw)


class _ArbOpinion:
    """The arb evaluator's opinion on a violation found in floats (the
    second, independent arithmetic): True/False if it confirms
    objective(x) > threshold, None if it cannot be run (e.g. unsupported
    operation)."""

    def __init__(self, fun, sel, absolute, threshold):
        self.fun, self.sel, self.absolute, self.threshold = fun, sel, absolute, threshold

    def __call__(self, x):
        from dracon.verify.certify.arb_engine import ArbFunction, to_arb

        y, xs, p, pv = self.fun.graph()
        try:
            F = ArbFunction.from_expr(y, xs, p, pv)
            vals = F.eval_arb(x, output=list(self.sel))
            T = to_arb(self.threshold)
        except (UnsupportedOperationError, ValueError, TypeError):
            return None
        for v in vals:
            v = abs(v) if self.absolute else v
            if v.is_finite() and v > T:
                return True
        return False


def certify_le(fun, lo, hi, threshold, *, output=None, absolute=False, work=DEFAULT_WORK,
               max_seconds=None, lower_hint=None, batch=4096, progress=None, method="centred", evaluator=None):
    """Decide whether the objective is <= ``threshold`` on the whole box.

    Parameters
    ----------
    fun : FloatFunction
    lo, hi : array_like
        (n,) box corners.
    threshold : float, int, str or Fraction
        Entered exactly (a str as the decimal it spells, bracketed by doubles).
    output, absolute, work, max_seconds, lower_hint, batch, progress, method, evaluator
        As in :func:`certified_max`.

    Returns
    -------
    LeResult
        ``"pass"`` only if every cell of a cover of the box has a certified
        upper bound <= threshold; ``"fail"`` only with a point of the box
        whose value is certainly > threshold (interval lower endpoint) and
        > threshold in CasADi floats (and, where the arb arithmetic can
        evaluate the graph, in arb); otherwise ``"undecided"``.
    """
    deadline = deadline_of(max_seconds)  # the cap counts the kernel's compilation too
    sel = select_outputs(fun, output)
    if output is None and fun.m != 1:
        raise ValueError(f"the function has {fun.m} outputs: choose output=")
    tlo, thi = float_bounds(threshold)
    thr = (tlo, thi, 0.5 * (tlo + thi))
    lo, hi = check_box(fun, lo, hi)
    be = FloatBackend(fun, sel, absolute, method == "centred")
    r = branch_and_bound(be, lo, hi, _goal("le", 0.0, 0.0, thr, work, max_seconds, batch, progress, evaluator, deadline), lower_hint)
    return le_result(r, be, thr, sel, absolute, "vec-" + method, _ArbOpinion(fun, sel, absolute, threshold))
