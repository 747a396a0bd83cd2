"""Preparing CasADi SX graphs for the certified evaluators.

Both certified engines (:mod:`dracon.verify.certify.arb_engine`, arb balls, and
:mod:`dracon.verify.certify.float_engine`, outward-rounded floats) take an expression or a
function, split its inputs into box variables x and fixed parameters p, and
flatten its outputs column-major into one vector y with labels. That front
end is shared here; the arithmetic of the two engines stays independent.
"""

from __future__ import annotations

import math
import operator

import casadi as ca

import numpy as np

__all__ = ["labels", "prepare_expr", "prepare_function", "select_outputs", "check_box"]


def labels(name, shape):
    """Labels of the column-major flattened entries of a (r, c) output."""
    r, c = shape
    if r * c == 1:
        return [name]
    if c == 1:
        return [f"{name}[{i}]" for i in range(r)]
    return [f"{name}[{i},{j}]" for j in range(c) for i in range(r)]


def prepare_expr(expr, x, p, p_values, names, flatten):
    """(x, p, y, p values, labels) of an SX expression.

    Parameters
    ----------
    expr : casadi.SX
        Any shape; flattened column-major to y.
    x : casadi.SX
        (n, 1) column of distinct symbols: the box variables.
    p : casadi.SX or None
        (k, 1) column of distinct symbols held at ``p_values``.
    p_values : sequence or None
    names : list of str or None
        Output labels (default ``y[...]``).
    flatten : callable(values, size) -> list
        The engine's conversion of parameter values.
    """
    expr, x = ca.SX(expr), ca.SX(x)
    for sym, what in ((x, "x"), (p, "p")):
        if sym is None:
            continue
        sym = ca.SX(sym)
        if sym.size2() != 1 or not all(sym[i].is_symbolic() for i in range(sym.numel())):
            raise ValueError(f"{what} must be a column of distinct SX symbols")
    p = ca.SX(0, 1) if p is None else ca.SX(p)
    pvals = [] if p.numel() == 0 else flatten(p_values, p.numel())
    y = ca.vec(ca.densify(expr))
    if names is None:
        names = labels("y", expr.shape)
    return x, p, y, pvals, list(names)


def prepare_function(f, vary, fixed, flatten):
    """(x, p, y, p values, labels) of a function with several named inputs.

    Parameters
    ----------
    f : casadi.Function
    vary : sequence of str
        Inputs making up x, in this order (each flattened column-major).
    fixed : dict or None
        ``{name: values}`` for every other input.
    flatten : callable(values, size) -> list
    """
    fixed = dict(fixed or {})
    if not f.is_a("SXFunction"):
        f = f.expand()
    names = [f.name_in(i) for i in range(f.n_in())]
    unknown = [nm for nm in list(vary) + list(fixed) if nm not in names]
    if unknown:
        raise ValueError(f"unknown inputs {unknown}; the function has {names}")
    missing = [nm for nm in names if nm not in vary and nm not in fixed]
    if missing or len(set(vary) | set(fixed)) != len(vary) + len(fixed):
        raise ValueError(f"every input must be in exactly one of vary/fixed: {names}")
    for i, nm in enumerate(names):
        if not f.sparsity_in(i).is_dense():
            raise ValueError(f"input {nm} is not dense")
    syms = {nm: ca.SX.sym(nm, f.sparsity_in(i).shape) for i, nm in enumerate(names)}
    outs = f.call([syms[nm] for nm in names])
    y = ca.vertcat(*[ca.vec(ca.densify(o)) for o in outs])
    x = ca.vertcat(*[ca.vec(syms[nm]) for nm in vary])
    p = ca.vertcat(*[ca.vec(syms[nm]) for nm in fixed]) if fixed else ca.SX(0, 1)
    pvals = []
    for nm in fixed:
        pvals += flatten(fixed[nm], syms[nm].numel())
    labs = []
    for i, o in enumerate(outs):
        labs += labels(f.name_out(i), o.shape)
    return x, p, y, pvals, labs


def select_outputs(fun, output):
    """Output positions of a function: None (all), an index, a label or a sequence of them."""
    if output is None:
        return tuple(range(fun.m))
    if isinstance(output, (int, np.integer)):
        return (int(output),)
    if isinstance(output, str):
        return (fun.index(output),)
    return tuple(fun.index(o) if isinstance(o, str) else int(o) for o in output)


def check_box(fun, lo, hi):
    """The box corners as (n,) float arrays; ValueError unless finite with lo <= hi."""
    # (n,) float64 arrays are taken as they are (what asarray and reshape would give)
    if type(lo) is not np.ndarray or lo.ndim != 1 or lo.dtype != np.float64:
        lo = np.asarray(lo, dtype=float).reshape(-1)
    if type(hi) is not np.ndarray or hi.ndim != 1 or hi.dtype != np.float64:
        hi = np.asarray(hi, dtype=float).reshape(-1)
    if lo.shape != (fun.n,) or hi.shape != (fun.n,):
        raise ValueError(f"lo and hi must have shape ({fun.n},)")
    a, b = lo.tolist(), hi.tolist()  # the checks in Python floats (the same tests)
    if not (all(map(math.isfinite, a)) and all(map(math.isfinite, b))):
        raise ValueError("box corners must be finite")
    if any(map(operator.gt, a, b)):
        raise ValueError("need lo <= hi")
    return lo, hi
