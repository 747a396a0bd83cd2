"""Affine evaluation of a float tape one *group* of instructions at a time.

:func:`dracon.verify.certify.float_affine.run_affine` walks a tape one
instruction at a time; on the small batches of a best-first search (2-8
cells a round) nearly all of its time is the fixed cost of the ~40 numpy
calls each affine rule makes, not arithmetic. Here the instructions are
scheduled by level (an instruction's level is one more than its operands'
highest) and the instructions of one level that apply the same rule and
give nodes of the same shape class form a group, evaluated by one pass of
the rule over stacked arrays: the calls per group are about those of one
instruction.

The same bits as ``run_affine``: every rule is the same sequence of
elementwise float operations, applied to rows of stacked arrays instead of
separate arrays, and the one reduction (the sum of ``|v_i|`` over the noise
symbols) runs over the same axis in the same order (``tests`` check it
bit for bit). A node whose ``v`` is not an (n, k) array in ``run_affine``
(constants, parameters, intervals re-entered; products of those) is stored
as its broadcast to (n, k), which gives the same elementwise results; its
``A = |v|`` is read from one row. Its shape class is known from the tape
alone: the nodes of a group share theirs, and where operands of both
classes meet in one group (products, quotients) the sums are taken per row
by a mask. Only used where it pays and where numpy sums in the same order
(see :func:`pays`).
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from dracon.verify.certify import float_ops

__all__ = ["Schedule", "schedule", "pays", "run_grouped", "MAX_WORDS", "MIN_MEAN_GROUP",
           "CELLS_PER_GROUP_SIZE"]

_S0, _TINY0, _E0, _HALF0, _TWO0 = float_ops.AFFINE_CONSTANTS0
_RT0, _RC0 = float_ops.ROUND_T0, float_ops.ROUND_C0
_abs, _reduce, _isfinite = np.abs, np.add.reduce, np.isfinite
_max, _min, _where = np.maximum, np.minimum, np.where
_rdown, _rup = float_ops.round_down, float_ops.round_up

#: most float64 words (nodes x n x k) the stacked v arrays may take (16 MB)
MAX_WORDS = 1 << 21
#: fewest instructions per group on average for the grouping to pay
MIN_MEAN_GROUP = 1.75
#: most cells per instruction per group: the copies of the stacked operands
#: grow with the cells, the calls saved with the group size (measured
#: crossover, CPU time: about 150 cells for the 2-link tapes, groups of 2.2;
#: about 260 for the 3-link M and D, groups of 5.4)
CELLS_PER_GROUP_SIZE = 48


class Schedule:
    """A tape as groups of equal operations by level, for ``n`` noise symbols.

    Attributes
    ----------
    n_nodes : int
        Value-producing instructions (SSA numbering; assignments are aliases).
    twod : (n_nodes,) bool array
        The node's ``v`` is an (n, k) array in ``run_affine`` (else a scalar
        or a (k,) array, stored broadcast).
    inputs, params : list of (ssa, row)
        Box variables (noise symbols) and fixed parameters (intervals).
    consts : list of (ssa, value)
    groups : list of (rule, out ids, a ids, b ids or None, constants or None, operand classes)
        In an order where every operand comes first; the classes of the
        operands are True / False, or a (G,) mask where they differ.
    outputs : list of (output position, ssa)
    mean_group : float
        Instructions per group (what the grouping saves).
    """

    def __init__(self, tape, n):
        slot, twod, level = {}, [], []
        self.inputs, self.params, self.consts, self.outputs = [], [], [], []
        groups = defaultdict(list)

        def new(is2d, lev):
            twod.append(bool(is2d))
            level.append(lev)
            return len(twod) - 1

        for kind, o, a, b in tape.ops:
            if kind == float_ops.K_IN:
                slot[o] = new(a < n, 0)
                (self.inputs if a < n else self.params).append((slot[o], a))
            elif kind == float_ops.K_CONST:
                slot[o] = new(False, 0)
                self.consts.append((slot[o], a))
            elif kind == float_ops.K_OUT:
                self.outputs.append((o, slot[a]))
            elif kind == float_ops.K_ASSIGN or (kind == float_ops.K_IPOW and b == 1):
                slot[o] = slot[a]
            else:
                rule, ins, const, is2d = _classify(kind, a, b, [twod[slot[i]] for i in _operands(kind, a)])
                ids = [slot[i] for i in ins]
                lev = 1 + max(level[i] for i in ids)
                slot[o] = new(is2d, lev)
                key = (lev, rule, is2d)  # operands of either class: mul and div mask them per row
                groups[key].append((slot[o], ids, const))
        self.n_nodes, self.n = len(twod), n
        self.twod = np.array(twod, dtype=bool)
        self.groups = [_pack(key[1], members, self.twod) for key, members in
                       sorted(groups.items(), key=lambda kv: kv[0][0])]
        self.mean_group = sum(len(m) for m in groups.values()) / max(len(groups), 1)


def _operands(kind, a):
    return list(a) if kind == float_ops.K_BINARY else [a]


def _classify(kind, a, b, twods):
    """(rule name, operand slots, constant, output is 2-D) of one instruction."""
    any2d = any(twods)
    if kind == float_ops.K_BINARY:
        name = {float_ops.add: "add", float_ops.sub: "sub", float_ops.mul: "mul", float_ops.div: "div"}.get(b)
        if name is None:
            return ("ibin", b), list(a), None, False
        return name, list(a), None, any2d
    if kind == float_ops.K_UNARY:
        if b in (float_ops.neg, float_ops.twice, float_ops.sq):
            return b.__name__, [a], None, any2d
        if b in float_ops.DERIVATIVES:
            return ("lin", b), [a], None, any2d
        return ("iun", b, None), [a], None, False
    if kind == float_ops.K_MULC:
        return "mulc", [a], b, any2d
    if kind == float_ops.K_DIVC:
        if b != 0 and np.isfinite(b):
            return "divc", [a], b, any2d
        return ("iun", float_ops.divc, float(b)), [a], None, False
    # K_IPOW, exponent other than 1
    if b == 2:
        return "sq", [a], None, any2d
    return ("iun", float_ops.ipow, int(b)), [a], None, False


def _pack(rule, members, twod):
    out = np.array([m[0] for m in members])
    a = np.array([m[1][0] for m in members])
    bb = np.array([m[1][1] for m in members]) if len(members[0][1]) > 1 else None
    const = np.array([m[2] for m in members], dtype=float)[:, None] if members[0][2] is not None else None
    classes = (_mask(twod[a]), None if bb is None else _mask(twod[bb]))
    return rule, out, a, bb, const, classes


def _mask(flags):
    """A group's operand classes: True / False when all agree, else the (G,) mask."""
    flags = np.asarray(flags, dtype=bool)
    return bool(flags[0]) if np.all(flags == flags[0]) else flags


def schedule(tape, n):
    """The :class:`Schedule` of a tape for ``n`` noise symbols (made once, kept on the tape)."""
    key = ("level_schedule", n)
    if key not in tape.memo:
        tape.memo[key] = Schedule(tape, n)
    return tape.memo[key]


def pays(tape, n, k):
    """Whether the grouped evaluation is used for ``k`` cells: at least 2
    cells when there are 8 or more noise symbols (numpy sums the 8 or more
    |v_i| of ONE cell pairwise, of several cells in sequence: the grouped
    layout must match run_affine's), at least :data:`MIN_MEAN_GROUP`
    instructions per group, at most :data:`CELLS_PER_GROUP_SIZE` cells per
    instruction of a group, and stacks within :data:`MAX_WORDS`."""
    if k < 2 and n >= 8:
        return False
    s = schedule(tape, n)
    return (s.mean_group >= MIN_MEAN_GROUP and k <= CELLS_PER_GROUP_SIZE * s.mean_group
            and s.n_nodes * max(n, 1) * k <= MAX_WORDS)


# ---------------------------------------------------------------------------
# Evaluation: each rule is run_affine's (float_affine._f*) on stacked arrays
# (G, k) for c, e, lo, hi, A, R and (G, n, k) for v.
# ---------------------------------------------------------------------------


def _node(c, v, e, nlo, nhi, twod, A=None):
    """float_affine._fnode for a group (``twod``: the class of ``v``)."""
    if A is None:
        A = _abs(v) if np.ndim(v) == 0 else _absum(v, twod)
    R = (A + e) * _S0 + _TINY0
    lo = c - R
    hi = c + R
    return (c, v, e, _max(lo - (_abs(lo) + _RT0) * _RC0, nlo), _min(hi + (_abs(hi) + _RT0) * _RC0, nhi), A, R)


def _absum(v, twod):
    """float_affine._absum per row: the sum over the noise symbols for the
    rows whose class is 2-D (``twod`` True, or a (G,) mask), |v| otherwise."""
    if twod is True:
        return _reduce(_abs(v), 1) * _S0 + _TINY0
    if twod is False:
        return _abs(v[:, 0, :])
    return _where(twod[:, None], _reduce(_abs(v), 1) * _S0 + _TINY0, _abs(v[:, 0, :]))


_rnd = float_ops.affine_rounding


def _from_interval(nat):
    lo, hi = nat
    c = _HALF0 * lo + _HALF0 * hi
    e = _rup(_max(hi - c, c - lo))
    return _node(c, 0.0, e, lo, hi, False)


def _add(x, y, twod):
    xc, xv, xe, xlo, xhi, xA, _ = x
    yc, yv, ye, ylo, yhi, yA, _ = y
    e = ((xe + ye) + _rnd(_abs(xc), _abs(yc), xA, yA)) * _S0 + _TINY0
    return _node(xc + yc, xv + yv, e, _rdown(xlo + ylo), _rup(xhi + yhi), twod)


def _sub(x, y, twod):
    xc, xv, xe, xlo, xhi, xA, _ = x
    yc, yv, ye, ylo, yhi, yA, _ = y
    e = ((xe + ye) + _rnd(_abs(xc), _abs(yc), xA, yA)) * _S0 + _TINY0
    return _node(xc - yc, xv - yv, e, _rdown(xlo - yhi), _rup(xhi - ylo), twod)


def _mul(x, y, twods):
    xc, xv, xe, xlo, xhi, _, rx = x
    yc, yv, ye, ylo, yhi, _, ry = y
    c = xc * yc
    a = xc[:, None, :] * yv
    b = yc[:, None, :] * xv
    e = ((((_abs(xc) * ye) * _S0 + _TINY0) + ((_abs(yc) * xe) * _S0 + _TINY0) + ((rx * ry) * _S0 + _TINY0)
          + _rnd(_abs(c), _absum(a, twods[2]), _absum(b, twods[1]))) * _S0 + _TINY0)
    nlo, nhi = float_ops.mul((xlo, xhi), (ylo, yhi))
    return _node(c, a + b, e, nlo, nhi, twods[0])


def _mulc(x, K, twod):
    xc, xv, xe, xlo, xhi, _, _ = x
    c = xc * K
    v = xv * K[:, :, None]
    A = _absum(v, twod)
    e = (((xe * _abs(K)) * _S0 + _TINY0) + _rnd(_abs(c), A)) * _S0 + _TINY0
    pos = K >= 0  # float_ops.mulc, per row
    return _node(c, v, e, _rdown(_where(pos, xlo, xhi) * K), _rup(_where(pos, xhi, xlo) * K), twod, A)


def _divc(x, K, twod):
    xc, xv, xe, xlo, xhi, _, _ = x
    c = xc / K
    v = xv / K[:, :, None]
    A = _absum(v, twod)
    e = (((xe / _abs(K)) * _S0 + _TINY0) + _rnd(_abs(c), A)) * _S0 + _TINY0
    pos = K > 0  # float_ops.divc, per row (K finite and nonzero)
    return _node(c, v, e, _rdown(_where(pos, xlo, xhi) / K), _rup(_where(pos, xhi, xlo) / K), twod, A)


def _neg(x, twod):
    c, v, e, lo, hi, A, _ = x
    return _node(-c, -v, e, -hi, -lo, twod, A)


def _twice(x, twod):
    c, v, e, lo, hi, _, _ = x
    return _node(_TWO0 * c, _TWO0 * v, _TWO0 * e, _TWO0 * lo, _TWO0 * hi, twod)


def _sq(x, twod):
    xc, xv, xe, xlo, xhi, _, rx = x
    c0 = xc * xc
    v = (_TWO0 * xc)[:, None, :] * xv
    h = _HALF0 * ((rx * rx) * _S0 + _TINY0)
    A = _absum(v, twod)
    e = ((((_TWO0 * _abs(xc)) * xe) * _S0 + _TINY0) + h + _rnd(_abs(c0), _abs(h), A)) * _S0 + _TINY0
    nlo, nhi = float_ops.sq((xlo, xhi))
    return _node(c0 + h, v, e, nlo, nhi, twod, A)


def _lin(fn, x, twod):
    """float_affine._flinearize's rule for ``fn`` on a group."""
    dfn, dfn_of_range = float_ops.DERIVATIVES[fn]
    xc, xv, xe, a, b, _, _ = x
    m = _min(_max(xc, a), b)
    k = a.shape[1]
    lo2, hi2 = fn((np.concatenate((a, m), axis=1), np.concatenate((b, m), axis=1)))
    nat, F0, F1 = (lo2[:, :k], hi2[:, :k]), lo2[:, k:], hi2[:, k:]
    P = dfn((a, b)) if dfn_of_range is None else dfn_of_range(nat)
    fm, er0, s, dev, dist, sd, c = float_ops.affine_linearization(F0, F1, P, xc, a, b, m)
    v = s[:, None, :] * xv
    A = _absum(v, twod)
    e = float_ops.affine_linearization_error(s, xe, xc, m, er0, dev, dist, fm, sd, c, A)
    good = _isfinite(c) & _isfinite(e) & _isfinite(dev) & _isfinite(dist)
    if np.all(good):
        return _node(c, v, e, nat[0], nat[1], twod, A)
    # per node as float_affine: a node all good on the batch keeps its form
    fb = _from_interval(nat)
    allgood = np.all(good, axis=1)
    c = _where(good, c, fb[0])
    e = _where(good, e, fb[2])
    v2, v1 = _where(good[:, None, :], v, 0.0), _where(allgood[:, None, None], v, 0.0)
    v = v2 if twod is True else v1 if twod is False else _where(twod[:, None, None], v2, v1)
    return _node(c, v, e, nat[0], nat[1], twod)


def _div(x, y, twods):
    iy = _lin(float_ops.inv, y, twods[2])
    r = _mul(x, iy, twods)
    nlo, nhi = float_ops.div((x[3], x[4]), (y[3], y[4]))
    return _node(r[0], r[1], r[2], _max(r[3], nlo), _min(r[4], nhi), twods[0], r[5])


class _State:
    """The stacked node arrays of one evaluation: ``F`` (N, 6, k) holds
    c, e, lo, hi, A, R of every node, ``V`` (N, n, k) its v."""

    def __init__(self, N, n, k):
        self.F = np.zeros((N, 6, k))
        self.V = np.zeros((N, n, k))

    def get(self, ids):
        g = self.F[ids]
        return (g[:, 0], self.V[ids], g[:, 1], g[:, 2], g[:, 3], g[:, 4], g[:, 5])

    def lohi(self, ids):
        g = self.F[ids]
        return g[:, 2], g[:, 3]

    def put(self, ids, node):
        c, v, e, lo, hi, A, R = node
        buf = np.empty((ids.size, 6, self.F.shape[2]))
        buf[:, 0], buf[:, 1], buf[:, 2], buf[:, 3], buf[:, 4], buf[:, 5] = c, e, lo, hi, A, R
        self.F[ids] = buf
        self.V[ids] = v


_UNARY = {"neg": _neg, "twice": _twice, "sq": _sq}
_BINARY = {"add": lambda x, y, t: _add(x, y, t[0]), "sub": lambda x, y, t: _sub(x, y, t[0]), "mul": _mul,
           "div": _div}


def _group(st, sch, rule, out, a, b, const, classes):
    twod = bool(sch.twod[out[0]])
    x = st.get(a)
    if b is not None:
        if isinstance(rule, tuple):  # ("ibin", interval rule)
            return _from_interval(rule[1]((x[3], x[4]), st.lohi(b)))
        return _BINARY[rule](x, st.get(b), (twod,) + classes)
    if isinstance(rule, tuple):
        if rule[0] == "lin":
            return _lin(rule[1], x, twod)
        # ("iun", interval rule, its constant argument or None)
        return _from_interval(rule[1]((x[3], x[4])) if rule[2] is None else rule[1]((x[3], x[4]), rule[2]))
    if rule == "mulc":
        return _mulc(x, const, twod)
    if rule == "divc":
        return _divc(x, const, twod)
    return _UNARY[rule](x, twod)


def run_grouped(tape, zlo, zhi, n):
    """:func:`dracon.verify.certify.float_affine.run_affine`, group by group
    (the same arguments, the same bits; use where :func:`pays`)."""
    sch = schedule(tape, n)
    k = zlo.shape[1]
    st = _State(sch.n_nodes, n, k)
    ylo = np.zeros((tape.n_out, k))
    yhi = np.zeros((tape.n_out, k))
    with np.errstate(all="ignore"):
        mid = np.minimum(np.maximum(0.5 * zlo + 0.5 * zhi, zlo), zhi)
        rad = float_ops.round_up(np.maximum(zhi - mid, mid - zlo))
        if sch.inputs:
            ids = np.array([i for i, _ in sch.inputs])
            rows = np.array([r for _, r in sch.inputs])
            v = np.zeros((ids.size, n, k))
            v[np.arange(ids.size), rows] = np.where(zhi[rows] > zlo[rows], rad[rows], 0.0)
            st.put(ids, _node(mid[rows], v, 0.0, zlo[rows], zhi[rows], True))
        if sch.params:
            ids = np.array([i for i, _ in sch.params])
            rows = np.array([r for _, r in sch.params])
            st.put(ids, _from_interval((zlo[rows], zhi[rows])))
        if sch.consts:
            ids = np.array([i for i, _ in sch.consts])
            vals = np.array([float(c) for _, c in sch.consts])[:, None]
            st.put(ids, _node(vals, 0.0, 0.0, vals, vals, False))
        for rule, out, a, b, const, classes in sch.groups:
            st.put(out, _group(st, sch, rule, out, a, b, const, classes))
        if sch.outputs:
            pos = np.array([p for p, _ in sch.outputs])
            ids = np.array([i for _, i in sch.outputs])
            ylo[pos], yhi[pos] = st.lohi(ids)
    return ylo, yhi
