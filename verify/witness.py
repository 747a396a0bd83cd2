"""Points of the operating set as a user reads them: coordinates by name.

A point is X = [q (n), dq (n), r (n)] (:mod:`dracon.verify.operating`);
failing checks print theirs as ``q1 = -0.1, ..., q1' = -0.5, ..., r1 = 2.05``
and give ``{"q": [...], "qd": [...], "r": [...]}`` in JSON.
"""

from __future__ import annotations

import numpy as np

__all__ = ["witness_coordinates", "witness_text"]


def witness_coordinates(x):
    """A point X = [q, dq, r] of the operating set split by part, or None.

    Parameters
    ----------
    x : (3n,) array_like or None

    Returns
    -------
    dict or None
        ``{"q": [...], "qd": [...], "r": [...]}`` (each (n,)); None when
        ``x`` is not a flat point of 3n numbers.
    """
    if x is None or isinstance(x, dict):
        return None
    a = np.asarray(x, float).ravel()
    if a.size == 0 or a.size % 3:
        return None
    n = a.size // 3
    return {"q": a[:n].tolist(), "qd": a[n:2 * n].tolist(), "r": a[2 * n:].tolist()}


def witness_text(x, names=None):
    """``"q1 = -0.1, q2 = -0.064, q1' = -0.5, ..., r1 = 2.05"`` for a point X = [q, dq, r].

    Parameters
    ----------
    x : (3n,) array_like
    names : sequence of str, optional
        Joint names; appended as ``(joint 1 = shoulder, ...)``.
    """
    c = witness_coordinates(x)
    if c is None:
        return ""
    n = len(c["q"])
    parts = ([f"q{i + 1} = {v:.6g}" for i, v in enumerate(c["q"])]
             + [f"q{i + 1}' = {v:.6g}" for i, v in enumerate(c["qd"])]
             + [f"r{i + 1} = {v:.6g}" for i, v in enumerate(c["r"])])
    text = ", ".join(parts)
    if names:
        text += " (" + ", ".join(f"joint {i + 1} = {nm}" for i, nm in enumerate(names[:n])) + ")"
    return text
