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

__all__ = ["DEFAULT_CASE", "cases", "load", "design", "latex", "simulate", "verify", "propose", "codegen"]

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


def verify(file=None, case=None, gap=0.01, budget=5.0, checks=None, progress=None, engine="vec"):
    """Verify the design's bounds by workspace optimization and certificates.

    Parameters
    ----------
    file, case
        As in :func:`design`.
    gap : float
        Target relative gap between attained and certified values (> 0).
    budget : float
        Seconds for all certification together (> 0).
    checks : sequence of str, optional
        Keep only these checks (names in ``dracon.verify.checks.CHECK_NAMES``).
    progress : callable(str), optional
    engine : {"vec", "arb"}
        Certified evaluator: :mod:`dracon.verify.ivec` (vectorized,
        outward-rounded floats) or :mod:`dracon.verify.interval` (arb balls).

    Returns
    -------
    VerifyResult
    """
    from dataclasses import replace

    from dracon.verify.checks import CHECK_NAMES, verify as _verify

    problems = []
    if not (isinstance(gap, (int, float)) and 0 < gap < 10):
        problems.append(f"--gap: must be a number in (0, 10), got {gap!r}")
    if not (isinstance(budget, (int, float)) and 0 < budget <= 3600):
        problems.append(f"--budget: must be a number of seconds in (0, 3600], got {budget!r}")
    for c in checks or ():
        if c not in CHECK_NAMES:
            problems.append(f"--check: unknown check {c!r} (known: {', '.join(CHECK_NAMES)})")
    if engine not in ("vec", "arb"):
        problems.append(f"--engine: must be 'vec' or 'arb', got {engine!r}")
    if problems:
        raise DesignError(problems)
    from dracon.verify import interval, ivec

    mod = ivec if engine == "vec" else interval
    res = _verify(design(file, case), gap=gap, budget=budget, progress=progress, engine=mod)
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
        raise DesignError([f"--margin: must be in [0, 1], got {margin!r}"])
    result = design(file, case)
    return _propose(result, operating_set(result.design), margin=margin, progress=progress)


def codegen(file=None, case=None, out=None, precision="double", period=None, check=False, target="host"):
    """Generate the design's C controller (CasADi) into ``out``, optionally proving it.

    Parameters
    ----------
    file, case
        As in :func:`design`.
    out : str or Path
        Output directory: new, empty, or written by a previous codegen.
    precision : {"double", "float"}
    period : float, optional
        Sample period, s (default: the design's ``[simulate] period``, else 1 ms).
    check : bool
        Compile with gcc and clang (strict warnings, sanitizers) and compare
        against CasADi and the Python sampled-data run.
    target : {"host", "cortex-m4"}
        ``cortex-m4`` adds the Cortex-M4F cross build and sizes and the armhf
        run under qemu-arm.

    Returns
    -------
    CodegenResult
    """
    from dracon.codegen.run import codegen as _codegen

    return _codegen(design(file, case), out, precision=precision, period=period, run_check=check, target=target)
