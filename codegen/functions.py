"""The CasADi Functions that are generated, collected from a design result.

Every function here is built from the design's one law Function
(:func:`dracon.design.law.joint_law` / :func:`~dracon.design.law.joint_step`)
or its derived model (``design_result.dynamics.fd``); nothing restates the
law. The trajectory generator evaluates the design's polynomial pieces, the
ones the simulation integrates (:func:`trajectory_pieces`, imported here
and only here).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import casadi as ca

from dracon.design.law import joint_laws, joint_step
from dracon.errors import DesignError
from dracon.design.trajectory import trajectory_pieces

__all__ = ["ControllerFunctions", "controller_functions", "desired_function", "c_prefix", "check_identifier",
           "C_RESERVED", "DEFAULT_PERIOD"]

DEFAULT_PERIOD = 1e-3  # s, the period of the sampled-data run when the design gives none

# C89/C99/C11 keywords and names of the C library a prefix must not shadow.
C_RESERVED = frozenset(
    """auto break case char const continue default do double else enum extern float for goto if inline
    int long register restrict return short signed sizeof static struct switch typedef union unsigned
    void volatile while _Bool _Complex _Imaginary _Alignas _Alignof _Atomic _Generic _Noreturn
    _Static_assert _Thread_local main errno assert math stdio stdlib string exit abort free malloc
    in out""".split())
_IDENT_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,31}")


def check_identifier(field, value):
    """The problem with ``value`` as a C identifier, or None.

    An identifier here is ASCII ``[A-Za-z][A-Za-z0-9_]*`` of at most 32
    characters, without ``__`` (reserved to the implementation), not ending
    in ``_`` and not a C keyword or C library name (:data:`C_RESERVED`).
    """
    if (not isinstance(value, str) or not _IDENT_RE.fullmatch(value) or "__" in value
            or value.endswith("_") or value in C_RESERVED):
        return (f"{field}: must be a C identifier [A-Za-z][A-Za-z0-9_]* of at most 32 characters, "
                f"without '__', not ending in '_', not a C keyword, got {value!r}")
    return None


def c_prefix(design_name):
    """The symbol prefix derived from a design name.

    Lower case, with ``-`` and ``.`` replaced by ``_`` (``yuan-book-1988``
    -> ``yuan_book_1988``); the result must pass :func:`check_identifier`.

    Raises
    ------
    DesignError
    """
    p = design_name.lower().replace("-", "_").replace(".", "_") if isinstance(design_name, str) else design_name
    bad = check_identifier("name", p)
    if bad:
        raise DesignError([f"{bad} (the C prefix derived from the design name {design_name!r})"])
    return p


def _horner(c, x):
    """sum_k c_k x^k and its first two derivatives, by Horner's rule."""
    d0 = d1 = d2 = 0.0
    for k in range(len(c) - 1, -1, -1):
        d2 = d2 * x + 2.0 * d1
        d1 = d1 * x + d0
        d0 = d0 * x + float(c[k])
    return d0, d1, d2


def desired_function(trajectory, reference, name="desired"):
    """The trajectory generator of one joint: t -> (q_d, q_d', r).

    Piece selection as :func:`dracon.design.trajectory.desired`: the piece
    [a, b) holding t (right-continuous; the first piece also before 0, the
    last, the held final position, to +inf).

    Parameters
    ----------
    trajectory : Trapezoid or Quintic
    reference : ReferenceModel
        r = (q_d'' - a2 q_d' - a1 q_d) / beta_m, the input that makes the
        reference model (3-1) follow x_d (as ``ReferenceModel.reference_input``).
    name : str

    Returns
    -------
    casadi.Function
        Input ``t`` (s); outputs ``qd`` (rad), ``dqd`` (rad/s), ``r``.
    """
    t = ca.SX.sym("t")
    pieces = trajectory_pieces(trajectory)
    q = dq = ddq = None
    for a, b, c in reversed(pieces):
        pq, pdq, pddq = _horner(c, t - a)
        if q is None:
            q, dq, ddq = pq, pdq, pddq
        else:
            inside = t < b
            q, dq, ddq = ca.if_else(inside, pq, q), ca.if_else(inside, pdq, dq), ca.if_else(inside, pddq, ddq)
    r = (ddq - reference.a2 * dq - reference.a1 * q) / reference.beta_m
    return ca.Function(name, [t], [q, dq, r], ["t"], ["qd", "dqd", "r"])


@dataclass(frozen=True)
class ControllerFunctions:
    """Everything generated for one design.

    Attributes
    ----------
    prefix : str
    period : float
        s.
    steps : tuple of casadi.Function
        Joint i's sampled-data step (:func:`dracon.design.law.joint_step`),
        inputs ``q, dq, qm, dqm, r, w``, outputs ``u, s, psi, w_next``.
    desired : tuple of casadi.Function
        Joint i's trajectory generator (:func:`desired_function`).
    fd : casadi.Function
        The plant model ``fd(q, dq, tau) -> ddq`` of the design.
    breakpoints : tuple of tuple of float
        Joint i's trajectory piece starts, s.
    """

    prefix: str
    period: float
    steps: tuple
    desired: tuple
    fd: ca.Function
    breakpoints: tuple


def controller_functions(design_result, period=None):
    """Collect the Functions to generate for a design result.

    Parameters
    ----------
    design_result : DesignResult
    period : float, optional
        Sample period h, s. Default: the design's ``[simulate] period``, else
        :data:`DEFAULT_PERIOD`.

    Returns
    -------
    ControllerFunctions

    Raises
    ------
    DesignError
        For a bad period or a design name or joint name that is no C identifier.
    """
    d = design_result.design
    if period is None:
        period = d.simulate.get("period") or DEFAULT_PERIOD
    problems = []
    if isinstance(period, bool) or not isinstance(period, (int, float)) or not (
            math.isfinite(period) and 0 < period <= 10):
        problems.append(f"period: must be a number of seconds in (0, 10], got {period!r}")
    for i, jd in enumerate(d.joints):
        bad = check_identifier(f"joints[{i}].name", jd.name)
        if bad:
            problems.append(bad)
    try:
        prefix = c_prefix(d.name)
    except DesignError as exc:
        problems += exc.problems
    if problems:
        raise DesignError(problems, d.source or None)
    laws = joint_laws(design_result)
    steps = tuple(joint_step(f, float(period), name=f"step_j{i + 1}") for i, f in enumerate(laws))
    desired = tuple(desired_function(jd.trajectory, g.reference, name=f"desired_j{i + 1}")
                    for i, (g, jd) in enumerate(zip(design_result.joints, d.joints)))
    cuts = tuple(tuple(float(a) for a, _, _ in trajectory_pieces(jd.trajectory)) for jd in d.joints)
    return ControllerFunctions(prefix, float(period), steps, desired, design_result.dynamics.fd, cuts)
