"""Numbers as the report prints them (results.json keeps them whole)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["num", "vec", "mat", "coordinate_names", "witness"]

NONE = "n/a"


def num(x, digits=4):
    """A number with ``digits`` significant digits; None -> "n/a"; inf/nan spelled out."""
    if x is None:
        return NONE
    if isinstance(x, str):
        return x
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == 0:
        return "0"
    return f"{x:.{digits}g}"


def vec(v, digits=4):
    """A vector as ``[a, b, ...]``."""
    if v is None:
        return NONE
    return "[" + ", ".join(num(x, digits) for x in np.ravel(np.asarray(v, dtype=float))) + "]"


def mat(m, digits=4):
    """A matrix as ``[[a, b], [c, d]]``."""
    if m is None:
        return NONE
    a = np.atleast_2d(np.asarray(m, dtype=float))
    return "[" + ", ".join(vec(row, digits) for row in a) + "]"


def coordinate_names(n):
    """Names of the operating-set coordinates X = [q (n), dq (n), r (n)]: q1.., q1'.., r1.."""
    return [f"q{i + 1}" for i in range(n)] + [f"q{i + 1}'" for i in range(n)] + [f"r{i + 1}" for i in range(n)]


def witness(x, n, digits=4):
    """A witness point with its coordinate names (``q1 = 0.4, ..., r2 = 1.2``); None -> "none".

    A dict (a witness with named fields) is shown as ``key = value`` pairs.
    """
    if x is None:
        return "none"
    if isinstance(x, dict):  # a structured witness (the closure check's): its named entries
        return ", ".join(f"{k} = {vec(v, digits) if isinstance(v, (list, tuple)) else num(v, digits)}"
                         for k, v in x.items())
    x = list(np.ravel(np.asarray(x, dtype=float)))
    names = coordinate_names(n) if len(x) == 3 * n else [f"q{i + 1}" for i in range(len(x))]
    return ", ".join(f"{k} = {num(v, digits)}" for k, v in zip(names, x))
