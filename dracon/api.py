"""The commands of the ``dracon`` CLI as plain Python functions.

Each returns a result object; the CLI (:mod:`dracon.cli`) only parses
arguments, calls one of these and prints. A notebook can call them directly::

    >>> from dracon import api
    >>> result = api.design(case="yuan-book-1988")
    >>> result.matching.satisfied
    False
"""

from __future__ import annotations

from dracon.design.cases import case_names, load_case
from dracon.design.config import load_design
from dracon.design.synthesis import compute_design
from dracon.errors import DesignError

__all__ = ["DEFAULT_CASE", "cases", "load", "design", "latex", "simulate", "verify", "propose"]

# Above this many joints the sympy face is not built (its expressions grow
# too large to be worth displaying).
LATEX_MAX_JOINTS = 3

DEFAULT_CASE = "yuan-book-1988"


def cases():
    """List the built-in designs.

    Returns
    -------
    list of (str, str)
        (name, description) pairs, sorted by name.
    """
    return [(name, load_case(name).description) for name in case_names()]


def load(file=None, case=None):
    """Load a design from a TOML file or a built-in case (default: the paper's).

    Parameters
    ----------
    file : str or Path, optional
    case : str, optional
        Built-in design name; exclusive with ``file``.

    Returns
    -------
    Design

    Raises
    ------
    DesignError
    """
    if file is not None and case is not None:
        raise DesignError(["arguments: give a FILE or --case, not both"])
    if file is not None:
        return load_design(file)
    return load_case(case or DEFAULT_CASE)


def design(file=None, case=None):
    """Run the design step (model, split, gains, findings).

    Parameters
    ----------
    file : str or Path, optional
        A TOML design file.
    case : str, optional
        A built-in design (default ``"yuan-book-1988"``).

    Returns
    -------
    DesignResult
        ``.summary()`` is the readable text, ``.to_dict()`` the JSON form.
    """
    return compute_design(load(file, case))


def latex(file=None, case=None):
    """LaTeX of the sympy face of the design's model: M(q), C(q, dq), g(q).

    Parameters
    ----------
    file, case
        As in :func:`design`.

    Returns
    -------
    dict of str
        Keys ``"M"``, ``"C"``, ``"g"``.

    Raises
    ------
    DesignError
        For robots with more than ``LATEX_MAX_JOINTS`` joints.
    """
    from dracon.design.dynamics import derive_sympy

    d = load(file, case)
    if d.n > LATEX_MAX_JOINTS:
        raise DesignError([f"--latex: the sympy face is only built for up to {LATEX_MAX_JOINTS} joints, "
                           f"this robot has {d.n}"])
    return derive_sympy(d.robot).latex()


def simulate(file=None, case=None, **options):
    """Simulate the closed loop (the paper's Figures 2 to 7 and baselines).

    Parameters
    ----------
    file, case
        As in :func:`design`.
    **options
        Fields of :class:`dracon.verify.simulate.SimOptions`; they override
        the design file's ``[simulate]`` table.

    Returns
    -------
    SimulationResult
    """
    from dracon.verify.simulate import SimOptions, simulate as _simulate

    result = design(file, case)
    opts = SimOptions(**{**result.design.simulate, **options})
    return _simulate(result, opts)


def verify(file=None, case=None, gap=0.01, work=None, max_seconds=None, checks=None, progress=None,
           arithmetic="float", *, budget=None, engine=None):
    """Verify the design's bounds by workspace optimization and certificates.

    The verdicts and numbers depend only on the input and ``work``, not on
    the machine: the budget is a count of cells, the wall clock is an
    optional cap.

    Parameters
    ----------
    file, case
        As in :func:`design`.
    gap : float
        Target relative gap between attained and certified values (> 0).
    work : int, optional
        Most cells the certified branch and bound evaluates per quantity
        (default :data:`dracon.verify.checks.DEFAULT_WORK`, which converges
        the built-in cases).
    max_seconds : float, optional
        Wall-clock cap on the whole certification (default: none). With a
        cap a slower machine can leave a quantity undecided.
    checks : sequence of str, optional
        Keep only these checks (names in ``dracon.verify.checks.CHECK_NAMES``).
    progress : callable(str), optional
    arithmetic : {"float", "arb"}
        Certified arithmetic: outward-rounded float64 vectors (default) or
        arb balls (slower, independent).
    budget : float, optional
        Former name of ``max_seconds`` (seconds), kept so old calls work.
    engine : {"vec", "float", "arb"}, optional
        Former name of ``arithmetic`` ("vec" means "float").

    Returns
    -------
    VerifyResult
    """
    from dataclasses import replace

    from dracon.verify.checks import ARITHMETICS, CHECK_NAMES, DEFAULT_WORK, verify as _verify

    if max_seconds is None and budget is not None:
        max_seconds = budget
    if engine is not None:
        arithmetic = "float" if engine == "vec" else engine
    work = DEFAULT_WORK if work is None else work
    problems = []
    if not (isinstance(gap, (int, float)) and 0 < gap < 10):
        problems.append(f"gap: must be a number in (0, 10), got {gap!r}")
    if isinstance(work, bool) or not isinstance(work, int) or not 1 <= work <= 10**9:
        problems.append(f"work: must be a whole number of cells in [1, 10^9], got {work!r}")
    if max_seconds is not None and not (isinstance(max_seconds, (int, float)) and 0 < max_seconds <= 86400):
        problems.append(f"max_seconds: must be a number of seconds in (0, 86400] or none, got {max_seconds!r}")
    for c in checks or ():
        if c not in CHECK_NAMES:
            problems.append(f"checks: unknown check {c!r} (known: {', '.join(CHECK_NAMES)})")
    if arithmetic not in ARITHMETICS:
        problems.append(f"arithmetic: must be one of {', '.join(map(repr, ARITHMETICS))}, got {arithmetic!r}")
    if problems:
        raise DesignError(problems)
    res = _verify(design(file, case), gap=gap, work=work, max_seconds=max_seconds, arithmetic=arithmetic,
                  progress=progress)
    if checks:
        res = replace(res, checks=tuple(c for c in res.checks if c.name in checks))
    return res


def propose(file=None, case=None, margin=0.05, progress=None):
    """Propose a per-joint beta and rho satisfying the pointwise form.

    Parameters
    ----------
    file, case
        As in :func:`design`; its beta and rho are replaced.
    margin : float
        rho = least rho found times (1 + margin), margin in [0, 1].

    Returns
    -------
    Proposal
    """
    from dracon.verify.operating import operating_set
    from dracon.verify.propose import propose as _propose

    if not (isinstance(margin, (int, float)) and 0 <= margin <= 1):
        raise DesignError([f"margin: must be in [0, 1], got {margin!r}"])
    result = design(file, case)
    return _propose(result, operating_set(result.design), margin=margin, progress=progress)
