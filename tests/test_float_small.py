"""The float engine's small-batch paths give the bits of its array paths.

``float_scalar`` bounds tiny batches in Python floats, ``float_tape``'s fast
interval rules replace some of ``float_ops``'s, and ``float_bb`` prunes seed
points by their float values: none may change a number. Each test compares
against the independent implementation it replaces (the array path, the
one-object-per-node affine reference, ``float_ops``'s rules), bit for bit
(sign bits included), on seeded random graphs and boxes.
"""

from __future__ import annotations

import math
import pickle

import casadi as ca
import numpy as np
import pytest

from dracon.verify.certify import branch, float_affine, float_ops, float_scalar, float_tape
from dracon.verify.certify.float_bb import certified_max
from dracon.verify.certify.float_tape import FloatFunction


def _same(a, b):
    """Bit-for-bit equality of float arrays (NaN equal to NaN, -0 unlike +0)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))


def _random_expr(rng, x, depth, minmax=True):
    """A random scalar SX graph over ``x`` from the operations float_scalar has rules for
    (fmax / fmin / sign only if ``minmax``: the derivatives of the first two are comparisons,
    which it has not)."""
    if depth == 0 or rng.random() < 0.15:
        return x[int(rng.integers(x.numel()))] if rng.random() < 0.8 else ca.SX(float(rng.normal()))
    a = _random_expr(rng, x, depth - 1, minmax)
    op = int(rng.integers(13 if minmax else 10))
    op = op if minmax or op < 4 else op + 2
    if op < 6:
        b = _random_expr(rng, x, depth - 1, minmax)
        return [a + b, a - b, a * b, a / (2.5 + ca.cos(b)), ca.fmax(a, b), ca.fmin(a, b)][op]
    return [ca.sin(a), ca.cos(a), ca.sqrt(1.0 + a * a), a ** 2, ca.fabs(a), 3.7 * a - 2.0 / (1.5 + ca.sin(a)),
            0.5 * ca.sign(a)][op - 6]


def _random_function(seed, n=2, m=2, depth=4, minmax=True):
    rng = np.random.default_rng(seed)
    x = ca.SX.sym("x", n)
    y = ca.vertcat(*[_random_expr(rng, x, depth, minmax) for _ in range(m)])
    return FloatFunction.from_expr(y, x)


def _random_cells(rng, n, k, scale):
    a = rng.normal(size=(k, n)) * scale
    w = np.abs(rng.normal(size=(k, n))) * scale * rng.choice([0.0, 1e-6, 0.1, 1.0], size=(k, n))
    return a, a + w


def _array_path(monkeypatch, *args):
    monkeypatch.setattr(float_scalar, "SMALL_CELLS", -1)  # evaluate_cells takes its array path
    r = float_tape.evaluate_cells(*args)
    monkeypatch.undo()
    return r


@pytest.mark.parametrize("seed", range(12))
def test_small_batch_same_bits_as_array_path(seed, monkeypatch):
    # tolerance: none (bit for bit, every field of the cell bounds)
    F = _random_function(seed)
    rng = np.random.default_rng(100 + seed)
    checked = 0
    for affine in ("full", False):
        F.affine = affine
        for trial in range(4):
            sel = (0, 1) if trial % 2 else (1,)
            kern = F.kernel(sel)
            lo1, hi1 = _random_cells(rng, F.n, 2, [0.3, 1.0, 4.0][trial % 3])
            if trial == 3:
                hi1[0, 0] = lo1[0, 0]  # a cell of zero width in one dimension
            lo, hi = np.vstack([lo1, lo1[:1]]), np.vstack([hi1, hi1[:1]])  # two distinct cells, one twice
            ck = rng.integers(len(sel), size=3)
            cs = rng.choice([1.0, -1.0], size=3)
            for centred in (True, False):
                if not float_scalar.usable(kern, F.n, centred, affine):
                    continue
                small = float_tape.evaluate_cells(F, kern, lo, hi, ck, cs, centred)
                ref = _array_path(monkeypatch, F, kern, lo, hi, ck, cs, centred)
                for name in ("blo", "bhi", "ub", "c", "clo", "chi", "score", "inc", "dec", "flat"):
                    assert _same(getattr(small, name), getattr(ref, name)), (seed, affine, trial, centred, name)
                checked += 1
    assert checked >= 8  # the natural form always has rules here (the centred one where J has)


@pytest.mark.parametrize("seed", range(12))
def test_affine_cell_matches_reference(seed):
    # the one-object-per-node affine reference (float_affine.run_affine_reference); bit for bit;
    # one box dimension too (the rules' paths for one noise symbol)
    F = _random_function(seed, n=3 if seed < 8 else 1, m=1, depth=5, minmax=False)
    kern = F.kernel((0,))
    assert float_scalar.supported(kern.full)
    rng = np.random.default_rng(seed)
    for _ in range(5):
        lo, hi = _random_cells(rng, F.n, 1, 1.0)
        ylo, yhi = float_scalar.run_affine_cell(kern.full, lo[0].tolist(), hi[0].tolist(), F.n)
        rlo, rhi = float_affine.run_affine_reference(kern.full, lo.T.copy(), hi.T.copy(), F.n)
        assert _same(ylo, rlo[:, 0]) and _same(yhi, rhi[:, 0])
        ilo, ihi = float_scalar.run_interval(kern.val, lo[0].tolist(), hi[0].tolist())
        tlo, thi = kern.val.run(lo.T.copy(), hi.T.copy())
        assert _same(ilo, tlo[:, 0]) and _same(ihi, thi[:, 0])


def test_fast_tape_rules_match_float_ops():
    # float_tape's replacements of float_ops's rules, on intervals with NaN, inf, zero width,
    # huge arguments and both ends one array; bit for bit
    rng = np.random.default_rng(7)
    unary = [(f, g) for f, g in float_tape.FAST_RULES.items() if f is not float_ops.div]
    assert len(unary) == 4
    for trial in range(40):
        scale = 10.0 ** int(rng.integers(-3, 8))
        a = rng.normal(size=64) * scale
        b = a + np.abs(rng.normal(size=64)) * scale * rng.choice([0.0, 1e-9, 1.0, 10.0], size=64)
        a[::17], b[::13] = np.nan, np.inf
        c = rng.normal(size=64) * scale
        d = c + np.abs(rng.normal(size=64)) * scale
        with np.errstate(all="ignore"):
            for f, g in unary:
                for x in ((a, b), (a, a)):
                    assert all(_same(u, v) for u, v in zip(f(x), g(x)))
            assert all(_same(u, v) for u, v in zip(float_ops.div((a, b), (c, d)), float_tape.FAST_RULES[float_ops.div]((a, b), (c, d))))


def test_trig_rules_of_points_match_float_ops():
    # float_scalar's sin / cos of an interval with equal ends (one library call) against
    # float_ops's rule on arrays, signed zeros and both zero orders included; bit for bit
    rng = np.random.default_rng(11)
    pts = [0.0, -0.0, 1.0, -2.5, math.pi, 2.0**20, 2.0**21] + rng.uniform(-9, 9, 40).tolist()
    pairs = [(t, t) for t in pts] + [(-0.0, 0.0), (0.0, -0.0)]
    for mine, ref in ((float_scalar._sin, float_ops.sin), (float_scalar._cos, float_ops.cos)):
        for a, b in pairs:
            lo, hi = ref((np.array([a]), np.array([b])))
            assert _same(mine((a, b)), [lo[0], hi[0]])


def test_numpy_sin_of_a_float_is_the_array_value():
    # float_scalar calls np.sin / np.cos on Python floats; the array path on arrays: the same
    # function? (seeded sample over the range the trig rules use, 2^20); bit for bit
    rng = np.random.default_rng(3)
    X = np.concatenate([rng.uniform(-7, 7, 3000), rng.uniform(-2.0**20, 2.0**20, 1000)])
    for fn in (np.sin, np.cos):
        assert _same(fn(X), [float(fn(float(t))) for t in X])


@pytest.mark.parametrize("seed", range(6))
def test_float_objective_bounds_attained_values(seed):
    # the pruning rule's premise: at a point, the interval's attained value (lo, or
    # max(lo, -hi) for |y|) never exceeds the plain-float value along the tape
    F = _random_function(seed, n=2, m=2)
    kern = F.kernel((0, 1))
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(300, 2)) * 2.0
    lo, hi = F.eval_points(P, output=(0, 1))
    for absolute in (False, True):
        g = float_scalar.float_objective(kern.val, P, [], absolute)
        with np.errstate(invalid="ignore"):
            att = np.maximum(lo, -hi) if absolute else lo
        att = np.where(np.isfinite(lo) & np.isfinite(hi), att, -np.inf).max(axis=1)
        assert np.all(np.isnan(g) | (att <= g))


def test_certified_max_unchanged_by_the_small_paths(monkeypatch):
    # 2-cell searches (the paper's Ebar kind: a rational function of cos q), a monotone one
    # (faces), a 2-output one and longer ones, with every new path switched off as the
    # reference; bit for bit
    from dracon.verify.certify.float_bb import FloatBackend

    q = ca.SX.sym("q", 2)
    ebar = (1000.0 * (-309.0 - 328.5 * ca.cos(q[1]))) / (132370.875 - 53956.125 * ca.cos(2 * q[1]))
    cases = [(ebar, True, None), (ca.sin(q[0]) * ca.cos(q[1]) + 0.3 * q[0] * q[1] ** 2, False, None),
             (ca.exp(0.1 * q[0]) + q[1], False, None), (ca.vertcat(ebar, ca.cos(q[0]) * q[1]), True, [0, 1]),
             (ca.sqrt(2.0 + ca.sin(3 * q[0] * q[1])), True, None),
             (ca.sin(5 * q[0]) * ca.cos(4 * q[1]) + q[0] * q[1] / (3.0 + q[0]), False, None)]
    box = (np.array([-0.1, -0.1]), np.array([1.6, 1.6]))
    results, closed = [], []
    at_root = branch._closed_at_root

    def counted(*args):  # the root-closing path, counted where it returns a result
        r = at_root(*args)
        closed.append(r is not None)
        return r

    monkeypatch.setattr(branch, "_closed_at_root", counted)
    for switched_off in (False, True):
        if switched_off:
            monkeypatch.setattr(branch, "_closed_at_root", lambda *a: None)
            monkeypatch.setattr(float_scalar, "SMALL_CELLS", -1)
            monkeypatch.setattr(float_scalar, "float_objective", lambda *a: None)
            monkeypatch.setattr(FloatBackend, "SMALL_FINISH", 0)
        out = []
        for y, absolute, output in cases:
            F = FloatFunction.from_expr(y, q)
            r = certified_max(F, *box, absolute=absolute, output=output, gap=1e-4)
            out.append((r.lower, r.upper, r.work, r.open_cells, tuple(r.witness), r.value_float, r.status,
                        tuple(r.notes)))
        results.append(out)
    assert [_same(a[:2] + a[4] + a[5:6], b[:2] + b[4] + b[5:6]) for a, b in zip(*results)] == [True] * len(cases)
    assert results[0] == results[1]
    assert any(closed) and not all(closed)  # both driver paths ran
    assert results[0][0][2] == 2 and max(r[2] for r in results[0]) > 20  # tiny and longer searches


def test_eval_float_buffer_and_pickling():
    # the CasADi function buffer gives a plain call's values (exact), and a function that has
    # used it still pickles (the buffer is dropped and made again)
    x = ca.SX.sym("x", 2)
    y = ca.vertcat(ca.sin(x[0]) * x[1] / (2 + ca.cos(x[1])), x[0] ** 2 - 0.1 * x[1])
    F = FloatFunction.from_expr(y, x)
    x0 = np.array([0.3, -1.2])
    ref = np.asarray(ca.Function("f", [x], [y])(x0), dtype=float).ravel()
    assert _same(F.eval_float(x0), ref)
    with ca.global_pickle_context():  # as parallel.py ships a back end
        data = pickle.dumps(F)
    with ca.global_unpickle_context():
        G = pickle.loads(data)
    assert _same(G.eval_float(x0), ref)


def test_seed_sample_is_the_generators():
    # the cached (seed, n) sample of seed_points is what a fresh generator draws; exact
    from dracon.verify.certify.float_bb import FloatBackend

    F = _random_function(1, n=3, m=1)
    be = FloatBackend(F, (0,), False, True, seed=0)
    lo, hi = np.zeros(3), np.array([1.0, 2.0, 3.0])
    P = be.seed_points(lo, hi, None)
    U = np.random.default_rng(0).random((256, 3))
    assert _same(P[-256:], lo + (hi - lo) * U)
    assert math.isfinite(P.sum())


@pytest.mark.parametrize("seed", range(6))
def test_a_cells_bounds_do_not_depend_on_its_batch(seed, monkeypatch):
    # tolerance: none (bit for bit). The parallel evaluators split a batch into contiguous
    # parts (verify/certify/parallel.py), so a cell must get the same bounds whatever else
    # is in its batch: here a batch mixing cells flat in some dimensions with cells active
    # in them, against each cell alone and the batch in two halves.
    F = _random_function(300 + seed, n=3)
    rng = np.random.default_rng(400 + seed)
    kern = F.kernel((0, 1))
    lo, hi = _random_cells(rng, F.n, 8, 1.0)
    hi[::2, seed % 3] = lo[::2, seed % 3]  # every other cell flat in one dimension
    hi[1, :] = lo[1, :]  # a point
    ck = rng.integers(2, size=8)
    cs = rng.choice([1.0, -1.0], size=8)
    for centred in (True, False):
        whole = _array_path(monkeypatch, F, kern, lo, hi, ck, cs, centred)
        halves = [_array_path(monkeypatch, F, kern, lo[s], hi[s], ck[s], cs[s], centred)
                  for s in (slice(0, 3), slice(3, 8))]
        for name in ("blo", "bhi", "ub", "score", "inc", "dec", "flat"):
            joined = np.concatenate([np.asarray(getattr(h, name)) for h in halves])
            assert _same(getattr(whole, name), joined), (seed, centred, name)
            for j in range(8):
                alone = float_tape.evaluate_cells(F, kern, lo[j:j + 1], hi[j:j + 1], ck[j:j + 1], cs[j:j + 1], centred)
                assert _same(np.asarray(getattr(whole, name))[j], np.asarray(getattr(alone, name))[0]), (seed, centred, name, j)


@pytest.mark.parametrize("seed", range(6))
def test_backend_small_finish_same_bits_as_array_path(seed, monkeypatch):
    # tolerance: none (bit for bit). FloatBackend bounds a batch of at most 4 items on at most 2
    # cells in Python floats from start to end (float_scalar.small_items, _finish_items); the
    # reference is the same call with float_scalar's paths off (evaluate_cells' arrays, then
    # _finish_small). Batches as a search makes them: |y|'s two signs on one cell, several
    # outputs, faces (monotone cells), a cell of zero width; graphs with sin and cos of one
    # argument (the library values a cell's affine rules share).
    from dracon.verify.certify.float_bb import FloatBackend

    rng = np.random.default_rng(500 + seed)
    x = ca.SX.sym("x", 2)
    pair = rng.normal() * x[0] + x[1]
    y = ca.vertcat(_random_expr(rng, x, 4, minmax=False) + ca.sin(pair) * ca.cos(pair),
                   ca.cos(x[0]) / (2.5 + ca.sin(x[0])) + 0.1 * x[1])
    F = FloatFunction.from_expr(y, x)
    checked = 0
    for sel, absolute in (((0,), True), ((0, 1), False), ((1,), False), ((0, 1), True)):
        for trial in range(3):
            lo1, hi1 = _random_cells(rng, 2, 2, [0.05, 0.5, 2.0][trial])
            if trial == 2:
                hi1[1, 0] = lo1[1, 0]
            results = []
            for off in (False, True):
                be = FloatBackend(F, sel, absolute, True)
                comp = be.components()
                k = min(4, 2 * comp.size)
                comp = np.resize(comp, k)
                lo, hi = lo1[np.arange(k) % 2], hi1[np.arange(k) % 2]
                if off:
                    monkeypatch.setattr(float_scalar, "SMALL_CELLS", -1)
                ev = be.evaluate(lo, hi, comp)
                monkeypatch.undo()
                results.append((ev, be._best_point))
            (a, pa), (b, pb) = results
            for name in ("lo", "hi", "ub", "keep", "dirty", "score", "points", "point_lower"):
                assert _same(getattr(a, name), getattr(b, name)), (seed, sel, trial, name)
            assert a.count == b.count and pa[0] == pb[0] and pa[1] == pb[1]
            assert (pa[2] is None) == (pb[2] is None) and (pa[2] is None or (_same(pa[2], pb[2])
                                                                           and _same(pa[3], pb[3])))
            checked += 1
    assert checked == 12


def test_seed_points_are_the_centre_corners_and_sample():
    # exact: seed_points against the points written out one by one (the centre, every corner
    # of the free dimensions in binary order, the seeded sample, hints projected into the box)
    from dracon.verify.certify.float_bb import FloatBackend

    rng = np.random.default_rng(3)
    for n, width in ((1, 1.0), (1, 0.0), (3, 1.0), (11, 1.0)):  # (one dimension: free, then fixed)
        F = _random_function(7, n=n, m=1)
        be = FloatBackend(F, (0,), False, True)
        lo = rng.normal(size=n)
        hi = lo + width * np.abs(rng.normal(size=n)) * (np.arange(n) % 3 != 1)  # some dimensions fixed
        hints = rng.normal(size=(2, n))
        act = [i for i in range(n) if hi[i] > lo[i]]
        pts = [0.5 * (lo + hi)]
        if len(act) <= 10:
            for bits in range(2 ** len(act)):
                p = lo.copy()
                for t, i in enumerate(act):
                    if bits >> t & 1:
                        p[i] = hi[i]
                pts.append(p)
        pts += list(lo + (hi - lo) * np.random.default_rng(0).random((256, n)))
        pts += list(np.minimum(np.maximum(hints, lo), hi))
        assert _same(be.seed_points(lo, hi, hints), np.array(pts))
