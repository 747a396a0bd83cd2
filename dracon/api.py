"""The commands of the ``dracon`` CLI as plain Python functions.

Each returns a result object; the CLI (:mod:`dracon.cli`) only parses
arguments, calls one of these and prints. A notebook can call them directly
and chain them: a stage given a :class:`DesignResult` uses it as it is,
without redoing the design::

    >>> from dracon import api
    >>> result = api.design("yuan-book-1988")
    >>> result.matching.satisfied
    False
    >>> checked = api.verify(result)          # no second design step

Sources
-------
Every function takes its design as ``source``, one of

- a :class:`~dracon.design.synthesis.DesignResult` (used as it is),
- a :class:`~dracon.design.config.Design` (validated, not yet designed),
- a path to a TOML design file (``str`` or :class:`pathlib.Path`),
- the name of a built-in design (``str``, see :func:`cases`),

or by the keywords ``file=`` (a path) or ``case=`` (a built-in name). With
none of these, the paper's case :data:`DEFAULT_CASE` is used. A ``str`` is a
built-in name when it is one, else a path.

Errors name the offending parameter (``gap: must be ...``); the CLI shows
them with its flags (``--gap: must be ...``).
"""

from __future__ import annotations

from pathlib import Path, PurePath

from dracon.design.cases import DEFAULT_CASE, case_names, load_case
from dracon.design.config import Design, load_design
from dracon.design.synthesis import DesignResult, compute_design
from dracon.errors import DesignError

__all__ = ["DEFAULT_CASE", "cases", "load", "design", "latex", "simulate", "verify", "propose", "dynamics",
           "codegen", "robustness", "tune", "report"]

# Above this many joints the sympy face is not built (its expressions grow
# too large to be worth displaying).
LATEX_MAX_JOINTS = 3

_SOURCE_KINDS = "a DesignResult, a Design, a path (str or Path) or a built-in design name"


def cases():
    """List the built-in designs.

    Returns
    -------
    list of (str, str)
        (name, description) pairs, sorted by name.
    """
    return [(name, load_case(name).description) for name in case_names()]


def _resolve(source=None, file=None, case=None):
    """The one place a source is taken: a Design or a DesignResult.

    Parameters
    ----------
    source : DesignResult, Design, str, Path or None
    file : str or Path, optional
    case : str, optional

    Returns
    -------
    Design or DesignResult
        A DesignResult only when one was given (it is never recomputed).

    Raises
    ------
    DesignError
        Naming the parameter: an unknown type, more than one source, an
        unknown case or an invalid file.
    """
    given = [k for k, v in (("source", source), ("file", file), ("case", case)) if v is not None]
    if len(given) > 1:
        raise DesignError([f"{given[-1]}: give one source (source, file or case), got {' and '.join(given)}"])
    if file is not None:
        if not isinstance(file, (str, PurePath)):
            raise DesignError([f"file: must be a path (str or Path), got {type(file).__name__}"])
        return load_design(file)
    if case is not None:
        if not isinstance(case, str):
            raise DesignError([f"case: must be a built-in design name (str), got {type(case).__name__}"])
        return load_case(case)
    if source is None:
        return load_case(DEFAULT_CASE)
    if isinstance(source, (DesignResult, Design)):
        return source
    if isinstance(source, PurePath):
        return load_design(source)
    if isinstance(source, str):
        if source in case_names():
            return load_case(source)
        if _looks_like_path(source):
            return load_design(source)
        raise DesignError([f"source: {source!r} is neither a built-in design (known: "
                           f"{', '.join(case_names())}) nor an existing file"])
    raise DesignError([f"source: must be {_SOURCE_KINDS}, got {type(source).__name__}"])


def _looks_like_path(text):
    p = Path(text)
    return p.exists() or p.suffix != "" or len(p.parts) > 1


def load(source=None, *, file=None, case=None):
    """Load a design (default: the paper's) without running the design step.

    Parameters
    ----------
    source : DesignResult, Design, str or Path, optional
        See the module's Sources; a DesignResult gives its ``design``.
    file : str or Path, optional
    case : str, optional

    Returns
    -------
    Design

    Raises
    ------
    DesignError
    """
    d = _resolve(source, file, case)
    return d.design if isinstance(d, DesignResult) else d


def design(source=None, *, file=None, case=None):
    """Run the design step (model, split, gains, findings).

    Parameters
    ----------
    source : DesignResult, Design, str or Path, optional
        See the module's Sources; a DesignResult is returned as it is.
    file : str or Path, optional
        A TOML design file.
    case : str, optional
        A built-in design (default ``"yuan-book-1988"``).

    Returns
    -------
    DesignResult
        ``str()`` is the readable summary, ``.to_dict()`` the JSON form.
    """
    d = _resolve(source, file, case)
    return d if isinstance(d, DesignResult) else compute_design(d)


def latex(source=None, *, file=None, case=None):
    """LaTeX of the sympy face of the design's model: M(q), C(q, dq), g(q).

    Parameters
    ----------
    source, file, case
        As in :func:`design` (no design step is run).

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

    d = load(source, file=file, case=case)
    if d.n > LATEX_MAX_JOINTS:
        raise DesignError([f"latex: the sympy face is only built for up to {LATEX_MAX_JOINTS} joints, "
                           f"this robot has {d.n}"])
    return derive_sympy(d.robot).latex()


def simulate(source=None, *, file=None, case=None, **options):
    """Simulate the closed loop (the paper's Figures 2 to 7 and baselines).

    Parameters
    ----------
    source, file, case
        As in :func:`design`; a DesignResult is used as it is.
    **options
        Fields of :class:`dracon.simulate.SimOptions`; they override
        the design file's ``[simulate]`` table.

    Returns
    -------
    SimulationResult
    """
    from dracon.simulate import SimOptions, simulate as _simulate

    result = design(source, file=file, case=case)
    opts = SimOptions(**{**result.design.simulate, **options})
    return _simulate(result, opts)


def verify(source=None, *, file=None, case=None, gap=0.01, work=None, max_seconds=None, checks=None,
           progress=None, arithmetic="float", budget=None, engine=None, workers=None, scheduler=None):
    """Verify the design's bounds by workspace optimization and certificates.

    The verdicts and numbers depend only on the input and ``work``, not on
    the machine: the budget is a count of cells, the wall clock is an
    optional cap.

    Parameters
    ----------
    source, file, case
        As in :func:`design`; a DesignResult is used as it is.
    gap : float
        Target relative gap between attained and certified values, in (0, 1].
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
    workers : int, optional
        Local worker processes that bound the branch and bound's cells
        (default: the number of cores; 1: none). Same numbers for any count.
    scheduler : str, optional
        Address of an existing Dask scheduler (``"tcp://host:8786"``) whose
        workers bound the cells instead of local processes.

    Returns
    -------
    VerifyResult
    """
    from dataclasses import replace

    from dracon.verify.certify import parallel

    from dracon.verify.checks import ARITHMETICS, CHECK_NAMES, DEFAULT_WORK, verify as _verify

    cap_name = "max_seconds"
    if max_seconds is None and budget is not None:
        max_seconds, cap_name = budget, "budget"  # its deprecated name: the error names what was given
    if engine is not None:
        arithmetic = "float" if engine == "vec" else engine
    work = DEFAULT_WORK if work is None else work
    problems = []
    # A relative gap above 1 would let the certified end be more than twice
    # the attained one and still count as converged: refused.
    if isinstance(gap, bool) or not (isinstance(gap, (int, float)) and 0 < gap <= 1):
        problems.append(f"gap: must be a number in (0, 1], got {gap!r}")
    if isinstance(work, bool) or not isinstance(work, int) or not 1 <= work <= 10**9:
        problems.append(f"work: must be a whole number of cells in [1, 10^9], got {work!r}")
    problems += [] if max_seconds is None else _seconds_problems(cap_name, max_seconds)
    problems += _checks_problems(checks, CHECK_NAMES)
    if arithmetic not in ARITHMETICS:
        problems.append(f"arithmetic: must be one of {', '.join(map(repr, ARITHMETICS))}, got {arithmetic!r}")
    problems += _worker_problems(workers, scheduler)
    if problems:
        raise DesignError(problems)
    try:  # first, so an address that does not answer fails within seconds
        pool = parallel.make_workers(workers, scheduler)
    except ConnectionError as exc:
        raise DesignError([str(exc)]) from exc
    with pool:  # the run's evaluator, passed down and closed at the end
        res = _verify(design(source, file=file, case=case), gap=gap, work=work, max_seconds=max_seconds,
                      arithmetic=arithmetic, progress=progress, evaluator=pool)
    if checks:
        res = replace(res, checks=tuple(c for c in res.checks if c.name in checks))
    return res


def _seconds_problems(name, seconds):
    """Problems with a wall-clock cap ``name`` (a number of seconds in (0, 86400])."""
    if isinstance(seconds, bool) or not (isinstance(seconds, (int, float)) and 0 < seconds <= 86400):
        return [f"{name}: must be a number of seconds in (0, 86400] or none, got {seconds!r}"]
    return []


def _checks_problems(checks, known):
    """Problems with verify's ``checks`` (None, or a list of names from ``known``)."""
    if checks is None:
        return []
    if isinstance(checks, str) or not isinstance(checks, (list, tuple, set, frozenset)):
        return [f"checks: must be a list of check names ({', '.join(known)}), got {checks!r}"]
    return [f"checks: unknown check {c!r} (known: {', '.join(known)})" for c in checks if c not in known]


def _worker_problems(workers, scheduler):
    """Problems with verify's ``workers`` / ``scheduler`` (list of str)."""
    out = []
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 4096):
        out.append(f"workers: must be a whole number of processes in [1, 4096], got {workers!r}")
    if scheduler is not None and not (isinstance(scheduler, str) and scheduler.strip()):
        out.append(f"scheduler: must be a Dask scheduler address such as 'tcp://host:8786', got {scheduler!r}")
    return out


def propose(source=None, *, file=None, case=None, margin=0.05, progress=None, write=None):
    """Propose a per-joint beta and rho satisfying the pointwise form.

    Parameters
    ----------
    source, file, case
        As in :func:`design` (a DesignResult is used as it is); its beta
        and rho are replaced.
    margin : float
        rho = least rho found times (1 + margin), margin in [0, 1].
    write : str or Path, optional
        When feasible, write the design with the proposed beta and rho
        there (commented TOML, see :mod:`dracon.tune.writer`).

    Returns
    -------
    Proposal
        ``written``: the path written, or None.
    """
    from dracon.verify.operating import operating_set
    from dracon.verify.propose import propose as _propose

    from dracon.tune import write_path_problems

    problems = [] if isinstance(margin, (int, float)) and 0 <= margin <= 1 else [
        f"margin: must be in [0, 1], got {margin!r}"]
    problems += [] if write is None else write_path_problems(write)  # before the search, not after it
    if problems:
        raise DesignError(problems)
    result = design(source, file=file, case=case)
    prop = _propose(result, operating_set(result.design), margin=margin, progress=progress)
    if write is not None and prop.feasible:
        from dataclasses import replace

        from dracon.tune import write_proposal

        prop = replace(prop, written=str(write_proposal(result, prop, write)))
    return prop


def dynamics(source=None, *, file=None, case=None, q=None, qd=None):
    """M(q), c(q, q'), g(q) and the friction torque of a design's robot at one state.

    Parameters
    ----------
    source, file, case
        As in :func:`design` (only the robot is used; a DesignResult's
        derived model is reused).
    q : sequence of float
        n joint positions, rad.
    qd : sequence of float, optional
        n joint velocities, rad/s (default zero).

    Returns
    -------
    ModelState

    Raises
    ------
    DesignError
        Wrong number of entries or non-finite values (naming q / qd).
    """
    import math

    from dracon.design.dynamics import derive, evaluate

    given = _resolve(source, file, case)
    d = given.design if isinstance(given, DesignResult) else given
    problems = []
    for flag, vals in (("q", q), ("qd", qd)):
        if vals is None:
            if flag == "q":
                problems.append(f"q: missing (give {d.n} comma-separated joint positions)")
            continue
        if isinstance(vals, (str, bytes)) or not hasattr(vals, "__len__"):
            problems.append(f"{flag}: must be a sequence of {d.n} joint values, got {vals!r}")
        elif len(vals) != d.n:
            problems.append(f"{flag}: robot {d.robot.name!r} has {d.n} joints, got {len(vals)} values")
        elif not all(isinstance(x, (int, float)) and math.isfinite(x) for x in vals):
            problems.append(f"{flag}: values must be finite numbers, got {list(vals)}")
    if problems:
        raise DesignError(problems)
    dyn = given.dynamics if isinstance(given, DesignResult) else derive(d.robot)
    return evaluate(dyn, q, qd)


def codegen(source=None, *, file=None, case=None, out=None, precision="double", period=None, check=False, target="host"):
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

    return _codegen(design(source, file=file, case=case), out, precision=precision, period=period, run_check=check, target=target)


def robustness(source=None, *, file=None, case=None, runs=100, payload=(0.0, 0.0), mass_scale=(1.0, 1.0),
               offset=0.0, seed=0, workers=None, scheduler=None, period=None, drive=None, progress=None):
    """Monte-Carlo robustness: the sampled-data run over random payloads, link masses and offsets.

    Parameters
    ----------
    source, file, case
        As in :func:`design`; a DesignResult is used as it is.
    runs : int
        Number of runs (1 to ``dracon.simulate.robustness.MAX_RUNS``).
    payload, mass_scale : (float, float)
        Ranges (LO, HI) of the tip payload (kg) and of each link's mass factor.
    offset : float
        Initial position offsets are drawn in [-offset, offset] rad.
    seed : int
        Run i's parameters come from ``SeedSequence(seed, spawn_key=(i,))``.
    workers : int, optional
        Local worker processes (default: the number of cores; 1: this
        process). The results do not depend on it.
    scheduler : str, optional
        A Dask scheduler's address instead of local workers.
    period : float, optional
        h, s (default: the design's ``[simulate]`` period, else 0.001).
    drive : DriveModel, optional
        The drive of every run (default: the design's ``[drive]``).
    progress : callable(str), optional
        Receives a progress line at most every second (runs done, worst so far, time left).

    Returns
    -------
    RobustnessResult

    Raises
    ------
    DesignError
        Naming the parameter (runs, payload, mass_scale, offset, seed,
        workers, scheduler, period).
    """
    from dracon.simulate import SimOptions
    from dracon.design.drive_model import DriveModel
    from dracon.simulate.robustness import StudySpec, execution_problems, run_study
    from dracon.verify.certify.parallel import default_workers

    if workers is None:
        workers = 1 if scheduler is not None else min(default_workers(), 64)
    problems = execution_problems(workers, scheduler)
    if period is not None and not (isinstance(period, (int, float)) and not isinstance(period, bool)
                                   and 0 < period <= 1.0):
        problems.append(f"period: must be a number of seconds in (0, 1], got {period!r}")
    for name, pair in (("payload", payload), ("mass_scale", mass_scale)):
        if isinstance(pair, (str, bytes, dict)) or not hasattr(pair, "__len__"):
            problems.append(f"{name}: must be a range (LO, HI) of two numbers, got {pair!r}")
    if drive is not None and not isinstance(drive, DriveModel):
        problems.append(f"drive: must be a DriveModel, got {type(drive).__name__}")
    if not any(p.startswith(("payload:", "mass_scale:")) for p in problems):
        try:
            spec = StudySpec(runs, tuple(payload), tuple(mass_scale), offset, seed)
        except DesignError as exc:
            problems = exc.problems + problems
    if problems:
        raise DesignError(problems)
    result = design(source, file=file, case=case)
    sim = {k: v for k, v in result.design.simulate.items() if k in ("t_end", "settle", "rtol", "atol")}
    h = period if period is not None else result.design.simulate.get("period", 1e-3)
    opts = SimOptions(**sim, period=float(h), baselines=False, check=False)
    return run_study(result, spec, period=float(h), options=opts, workers=workers, scheduler=scheduler,
                     drive=drive, progress=progress)


def tune(source=None, *, file=None, case=None, tolerance=None, period=None, torque_limit=None,
         torque_ratio=None, payload=None, mass_scale=(1.0, 1.0), drive=None, margin=0.05, write=None,
         certify_seconds=120.0, progress=None, torque_baseline="corner", explore=30, polish=40, ridge=0,
         w0=None):
    """Search a design that tracks within ``tolerance`` in sampled data (``dracon tune``).

    Parameters
    ----------
    source, file, case
        As in :func:`design`: the arm, trajectory, boxes and starting point.
    tolerance : float
        Largest ``|q_d - q|`` allowed on every joint, rad (> 0).
    period : float, optional
        Sampling period, s (default: the design's ``[simulate]`` period, else 0.001).
    torque_limit : sequence of float, optional
        Per joint (or one for all), N m (> 0).
    torque_ratio : float, optional
        Limit every joint's peak demand to this many times the computed-torque
        baseline's peak at each corner (> 0).
    torque_baseline : {"corner", "nominal"}
        The baseline ``torque_ratio`` multiplies: the one on each corner's
        plant, or the nominal plant's at every corner (one limit per joint).
    explore, polish, ridge : int
        Candidates of the search's explore stage, trials of its polish and
        ridge (PID gains, default none) stages (0 to 5000 each).
    payload, mass_scale : (float, float), optional
        Ranges of the tip payload (kg, default the design's ``[simulate]``
        payload) and of the factor on every link mass.
    drive : DriveModel or dict, optional
        Replaces the design's ``[drive]`` (fields of
        :class:`dracon.design.drive_model.DriveModel`).
    margin : float
        Of rho, as :func:`propose`.
    write : str or Path, optional
        Write the chosen design there as a commented TOML design file.
    certify_seconds : float or None
        Wall-clock cap on ``verify`` of the chosen design (None: not run;
        its verdicts follow from its default work count below the cap).
    progress : callable(str), optional
    w0 : float, str or sequence, optional
        Every candidate's w_i(0), N m or ``"holding"`` (:func:`dracon.tune.with_w0`;
        not 0 deviates from docs/method.md s.4); default the design's ``w0``.

    Returns
    -------
    TuneResult
        ``written`` is the path written (or None).

    Raises
    ------
    DesignError
        Naming each bad parameter.
    """
    from dataclasses import replace

    from dracon.design.drive_model import DriveModel
    from dracon.tune import tune as _tune, tune_problems, with_w0, write_path_problems, write_tuned
    given = _resolve(source, file, case)
    d = given.design if isinstance(given, DesignResult) else given
    drive = DriveModel(**drive) if isinstance(drive, dict) else drive
    period = d.simulate.get("period", 1e-3) if period is None else period
    payload = (d.simulate.get("payload", 0.0),) * 2 if payload is None else payload
    problems = tune_problems(d, tolerance, period, torque_limit, torque_ratio, payload, mass_scale, margin,
                             explore, polish, torque_baseline, ridge, w0)
    if drive is not None and not isinstance(drive, DriveModel):
        problems.append(f"drive: must be a DriveModel or a dict of its fields, got {type(drive).__name__}")
    problems += [] if write is None else write_path_problems(write)  # before the search, not after it
    problems += [] if certify_seconds is None else _seconds_problems("certify_seconds", certify_seconds)
    if problems:
        raise DesignError(problems)
    if drive is not None:
        d = given = replace(d, drive=drive.checked(d.robot))
    result = design(given) if isinstance(given, DesignResult) and drive is None else compute_design(d)
    result = result if w0 is None else replace(result, design=with_w0(result.design, w0))  # same model
    spec = _tune_spec(d.n, tolerance, period, torque_limit, payload, mass_scale, torque_ratio, torque_baseline)
    res = _tune(result, spec, margin=margin, progress=progress, certify_seconds=certify_seconds,
                explore=explore, polish=polish, ridge=ridge)
    if write is not None and res.design is not None:
        res = replace(res, written=str(write_tuned(res, write)))
    return res


def _tune_spec(n, tolerance, period, torque_limit, payload, mass_scale, torque_ratio, torque_baseline):
    """The TuneSpec of validated :func:`tune` parameters (one torque limit repeated for every joint)."""
    from dracon.tune import TuneSpec

    lims = None if torque_limit is None else (
        list(torque_limit) if isinstance(torque_limit, (list, tuple)) else [torque_limit])
    lim = None if lims is None else tuple(float(x) for x in (lims if len(lims) == n else lims * n))
    return TuneSpec(float(tolerance), float(period), lim, tuple(float(x) for x in payload),
                    tuple(float(x) for x in mass_scale), None if torque_ratio is None else float(torque_ratio),
                    torque_baseline)


def report(source=None, *, file=None, case=None, out=None, force=False, pdf=False, progress=None, target="host",
           verify_result=None, closure_result=None, simulate_result=None, codegen_result=None,
           tune_tolerance=None, robustness_runs=None, payload=None, mass_scale=None, offset=0.0, seed=0,
           tune_result=None, robustness_result=None):
    """Write the design report: design, verify, closure, simulate and codegen in one directory.

    On request it also runs and reports :func:`tune` (``tune_tolerance``)
    and :func:`robustness` (``robustness_runs``), the plant's uncertainty
    given by ``payload`` and ``mass_scale`` for both (and ``offset``,
    ``seed`` for robustness).

    Stages already computed are handed in and not run again: the report is
    then the same, apart from its timestamp line, as when it computes them
    itself (with its own settings: verify with ``gap`` 0.01 and ``work``
    ``dracon.reports.pipeline.VERIFY_WORK``, simulate with the design's
    ``[simulate]`` table, codegen with ``check=True``), e.g.
    ``api.report(result, verify_result=api.verify(result, work=2000))``.

    Parameters
    ----------
    source, file, case
        As in :func:`design` (a DesignResult is used as it is). With none of
        them, the design a given result was computed from, else the paper's.
    out : str or Path, optional
        Output directory (default ``report-<design name>`` in the current directory).
    force : bool
        Replace an ``out`` that holds other files.
    pdf : bool
        Also print ``report.pdf`` with headless Chromium.
    progress : object, optional
        With ``start(stage)`` and ``done(stage, ok)``
        (:class:`dracon.reports.progress.StageProgress` draws them).
    target : {"host", "cortex-m4"}
        What codegen's check covers.
    verify_result, closure_result, simulate_result, codegen_result : optional
        From :func:`verify` (which also gives the closure check),
        ``dracon.verify.closure.closure``, :func:`simulate`, :func:`codegen`
        on this design (codegen's files are copied beside the report).
    tune_tolerance : float, optional
        Also run :func:`tune` with this ``tolerance`` (rad), without its
        wall-clock verify of the chosen design (``certify_seconds=None``).
    robustness_runs : int, optional
        Also run :func:`robustness` with this many ``runs``.
    payload, mass_scale : (float, float), optional
        Ranges LO, HI of the tip payload (kg) and of every link's mass
        factor, for tune and robustness (default: each one's own).
    offset : float
        Robustness: initial position offsets in [-offset, offset] rad.
    seed : int
        Robustness: the seed of the draws.
    tune_result, robustness_result : optional
        From :func:`tune` / :func:`robustness` on this design: reported as
        they are (not run again).

    Returns
    -------
    ReportResult
        ``failed`` lists the stages that failed (the report says why).

    Raises
    ------
    DesignError
        Bad input, ``out`` holding other files without ``force``, ``pdf``
        without Chromium, a given result of another design: before anything
        is written.
    """
    import sys

    from dracon.reports.build import build_report

    given = [k for k, v in (("source", source), ("file", file), ("case", case)) if v is not None]
    src = _resolve(source, file, case) if given else None
    # The report runs its stages through this module, handed in (reports/ does not import it).
    given = {"verify": verify_result, "closure": closure_result, "simulate": simulate_result,
             "codegen": codegen_result, "tune": tune_result, "robustness": robustness_result}
    requests = _report_requests(load(src) if src is not None else None, tune_tolerance, robustness_runs,
                                payload, mass_scale, offset, seed)
    return build_report(src, out, api=sys.modules[__name__], force=force, pdf=pdf, progress=progress,
                        target=target, given=given, requests=requests)


def _renamed(problems, old, new):
    """Problems whose parameter is ``old`` named ``new`` instead (list of str)."""
    return [new + p[len(old):] if p.startswith(old + ":") else p for p in problems]


def _report_requests(d, tolerance, runs, payload, mass_scale, offset, seed):
    """The report's tune / robustness requests as those functions' keyword arguments (checked first).

    Returns
    -------
    dict
        ``"tune"`` and / or ``"robustness"`` -> keyword arguments.

    Raises
    ------
    DesignError
        Naming ``tune_tolerance``, ``robustness_runs``, ``payload``, ... .
    """
    from dracon.simulate.robustness import StudySpec
    from dracon.tune import tune_problems

    shared = {k: v for k, v in (("payload", payload), ("mass_scale", mass_scale)) if v is not None}
    out, problems = {}, []
    if tolerance is not None:
        d = d if d is not None else load()
        out["tune"] = {"tolerance": tolerance, **shared}
        rng = (shared.get("payload", (d.simulate.get("payload", 0.0),) * 2), shared.get("mass_scale", (1.0, 1.0)))
        problems += _renamed(tune_problems(d, tolerance, d.simulate.get("period", 1e-3), None, None, *rng, 0.05),
                             "tolerance", "tune_tolerance")
    if runs is not None:
        out["robustness"] = {"runs": runs, "payload": (0.0, 0.0), "mass_scale": (1.0, 1.0), **shared,
                             "offset": offset, "seed": seed}
        r = out["robustness"]
        try:
            StudySpec(runs, tuple(r["payload"]), tuple(r["mass_scale"]), offset, seed)
        except (DesignError, TypeError) as exc:
            problems += _renamed(getattr(exc, "problems", [str(exc)]), "runs", "robustness_runs")
    if problems:
        raise DesignError(list(dict.fromkeys(problems)))
    return out
