"""The stages a report runs, each called through :mod:`dracon.api` in exactly one place.

The API is handed in (``api``: the :mod:`dracon.api` module, which calls
this package from :func:`dracon.api.report`), so that this package does not
import it back: no import cycle.

Stage results already computed are handed in (``given``: stage name ->
result, see :func:`given_stages`) and used as they are: that stage's
function is not called, and the report is the same, byte for byte apart
from its timestamp, as when the report computed them. The closure check
is part of a verify result (``VerifyResult.closure``), so a verify result,
given or computed, also gives the closure stage.

A stage that fails does not stop the report: its :class:`StageOutcome`
carries the error, the stages that need its result are marked not run, and
the report says which stage failed and why. Only bad input (the design
itself cannot be loaded) is raised.

The stages of :data:`OPTIONAL_STAGES` (``tune``, ``robustness``) run only on
request (``requests``: stage name -> the keyword arguments of
:func:`dracon.api.tune` / :func:`dracon.api.robustness`) or when their
result is given; a report without them has neither their stage nor their
key in results.json.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

from dracon.errors import DesignError
from dracon.results import Result

__all__ = ["StageOutcome", "Pipeline", "run_pipeline", "given_stages", "STAGE_NAMES", "OPTIONAL_STAGES",
           "VERIFY_WORK", "CODEGEN_SUBDIR", "GIVEN_STAGES"]

# Cells of certified branch and bound per quantity for the report's verify: a
# count, not a time, so the report is the same on any machine. Modest (a
# fifth of verify's default) yet enough for the built-in cases: the paper's
# arm converges with 3674 cells in all, planar-3-link with 9394; a design
# that needs more gets an undecided bound, and `dracon verify --work` is the
# place for a longer run.
VERIFY_WORK = 20000
VERIFY_GAP = 0.01
CODEGEN_SUBDIR = "c"

STAGE_NAMES = ("design", "verify", "closure", "simulate", "codegen")
# Run on request only, after the others.
OPTIONAL_STAGES = ("tune", "robustness")
# The stages whose result can be handed in (the design comes as the source).
GIVEN_STAGES = ("verify", "closure", "simulate", "codegen", *OPTIONAL_STAGES)


@dataclass(frozen=True, repr=False)
class StageOutcome(Result):
    """What one stage gave.

    Attributes
    ----------
    name : str
    status : {"ok", "failed", "not run"}
    result : Result or None
    error : str
        Why it failed or was not run ("" when ok).
    """

    name: str
    status: str
    result: object = None
    error: str = ""

    def headline(self):
        return f"{self.name}: {self.status}" + (f" ({self.error})" if self.error else "")

    def to_dict(self):
        return {"name": self.name, "status": self.status, "error": self.error}


@dataclass(frozen=True, repr=False)
class Pipeline(Result):
    """Every stage's outcome, in order (``outcomes``: dict name -> StageOutcome)."""

    outcomes: dict

    def __getitem__(self, name):
        return self.outcomes[name]

    def result(self, name):
        """The stage's result, or None when it failed or did not run."""
        o = self.outcomes.get(name)
        return o.result if o is not None and o.status == "ok" else None

    @property
    def failed(self):
        """list of StageOutcome: the stages that failed."""
        return [o for o in self.outcomes.values() if o.status == "failed"]

    def headline(self):
        return ", ".join(o.headline() for o in self.outcomes.values())

    def to_dict(self):
        return {"stages": [o.to_dict() for o in self.outcomes.values()]}


# The one call of each stage.

def _design(api, source):
    return api.design(source)


def _verify(api, design_result):
    return api.verify(design_result, gap=VERIFY_GAP, work=VERIFY_WORK)


def _closure(design_result):
    from dracon.verify.closure import closure

    return closure(design_result)


def _simulate(api, design_result):
    return api.simulate(design_result)


def _codegen(api, design_result, work_dir, target):
    return api.codegen(design_result, out=work_dir / CODEGEN_SUBDIR, check=True, target=target)


def _tune(api, design_result, options):
    # certify_seconds=None: the tuner's verify of the chosen design has a wall-clock budget, which
    # would make the report depend on the machine; its closure check is in the result and shown.
    return api.tune(design_result, certify_seconds=None, **options)


def _robustness(api, design_result, options):
    return api.robustness(design_result, **options)


def _message(exc):
    if isinstance(exc, DesignError):
        return "; ".join(exc.problems)
    return f"{type(exc).__name__}: {' '.join(str(exc).split())[:400]}"


def _run(name, fn, arg, progress):
    progress.start(name)
    try:
        result = fn(arg)
    except (KeyboardInterrupt, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001 - a failing stage is reported, not raised
        progress.done(name, ok=False)
        return StageOutcome(name, "failed", None, _message(exc))
    progress.done(name, ok=True)
    return StageOutcome(name, "ok", result)


def _design_of(result):
    """The DesignResult a verify or simulate result was computed from (None for the other stages)."""
    # A TuneResult's ``design`` is the design it chose, not the one it started from: not looked at.
    for cls, attr in (("VerifyResult", "design"), ("SimulationResult", "design_result")):
        d = getattr(result, attr, None) if type(result).__name__ == cls else None
        if hasattr(d, "dynamics") and hasattr(d, "design"):
            return d
    return None


def given_stages(given, names=None):
    """Check stage results handed to the report; the DesignResult they carry (or None).

    Parameters
    ----------
    given : dict
        Stage name (one of :data:`GIVEN_STAGES`) -> its result; None
        values are dropped.
    names : sequence of str, optional
        The stages that may be given (default: GIVEN_STAGES).

    Returns
    -------
    dict, DesignResult or None
        The given results without the None values, and the design result
        one of them was computed from.

    Raises
    ------
    DesignError
        Naming each ``<stage>_result`` that is not a result, or that was
        computed from another design than the others.
    """
    names = tuple(names) if names is not None else GIVEN_STAGES
    given = {k: v for k, v in (given or {}).items() if v is not None}
    problems = [f"{k}_result: no such stage (known: {', '.join(names)})" for k in given if k not in names]
    problems += [f"{k}_result: must be a result of the {k} stage, got {type(v).__name__}"
                 for k, v in given.items() if k in names and not isinstance(v, Result)]
    if problems:
        raise DesignError(problems)
    carried = [d for d in map(_design_of, given.values()) if d is not None]
    return given, (carried[0] if carried else None)


def _same_design(a, b):
    if a is b:
        return True
    from .provenance import design_hash

    return design_hash(a.to_dict()) == design_hash(b.to_dict())


def _check_given(given, dr):
    """Every given result belongs to ``dr`` (DesignError naming the ones that do not)."""
    from dracon.codegen.functions import c_prefix

    name = dr.design.name
    problems = []
    for k, v in given.items():
        d = _design_of(v)
        if d is not None and not _same_design(d, dr):
            problems.append(f"{k}_result: computed from another design ({d.design.name!r}, or the same name "
                            f"with other numbers) than the report's {name!r}")
        elif k == "closure" and getattr(v, "case", name) != name:
            problems.append(f"closure_result: the closure check of {v.case!r}, not of {name!r}")
        elif k in ("tune", "robustness") and getattr(v, "case", getattr(v, "design_name", name)) != name:
            problems.append(f"{k}_result: a {k} study of another design, not of {name!r}")
        elif k == "codegen" and getattr(v, "prefix", None) != c_prefix(name):
            problems.append(f"codegen_result: C prefix {getattr(v, 'prefix', None)!r} is not {name!r}'s "
                            f"{c_prefix(name)!r}")
    if problems:
        raise DesignError(problems)


def _adopt_codegen(result, work_dir):
    """Copy a given codegen result's files into ``work_dir / CODEGEN_SUBDIR`` (its report place)."""
    import shutil
    from pathlib import Path

    src, dst = Path(result.out), Path(work_dir) / CODEGEN_SUBDIR
    missing = [f for f in result.files if not (src / f).is_file()]
    if missing:
        raise DesignError([f"codegen_result: {', '.join(missing)} missing from its directory {src}"])
    dst.mkdir()
    for f in result.files:
        shutil.copy2(src / f, dst / f)
    return result


def _use(name, result, progress):
    """A stage's outcome from a result at hand (its function is not called)."""
    progress.start(name)
    progress.done(name, ok=True)
    return StageOutcome(name, "ok", result)


def run_pipeline(source, work_dir, progress, api, target="host", given=None, requests=None):
    """Run design, verify, closure, simulate, codegen (tune, robustness on request), reusing ``given`` results.

    Parameters
    ----------
    source : DesignResult, Design, str or Path
        As :func:`dracon.api.design` (a DesignResult is used as it is).
    work_dir : Path
        The report's (temporary) directory; codegen writes into
        ``work_dir / CODEGEN_SUBDIR`` (a given codegen result's files are
        copied there).
    progress : object
        With ``start(name)`` and ``done(name, ok)``.
    api : module
        :mod:`dracon.api` (or an object with its ``load``, ``design``,
        ``verify``, ``simulate`` and ``codegen``).
    target : {"host", "cortex-m4"}
        What codegen's check covers.
    given : dict, optional
        Stage name -> result already computed (see :func:`given_stages`);
        those stages are not run again.
    requests : dict, optional
        ``"tune"`` / ``"robustness"`` -> keyword arguments of
        :func:`dracon.api.tune` / :func:`dracon.api.robustness`: run those
        stages too.

    Returns
    -------
    Pipeline

    Raises
    ------
    DesignError
        When the design cannot be loaded (bad file, unknown case), or a
        given result does not belong to the design.
    """
    given, carried = given_stages(given)
    if carried is not None and (source is None or source is carried.design):
        source = carried  # the design the given results were computed from, not a second design step
    api.load(source)  # bad input is raised, not reported
    out = {"design": _run("design", partial(_design, api), source, progress)}
    dr = out["design"].result
    if dr is not None:
        _check_given(given, dr)
        if "codegen" in given:
            _adopt_codegen(given["codegen"], work_dir)
    stages = [("verify", partial(_verify, api)), ("closure", _closure), ("simulate", partial(_simulate, api)),
              ("codegen", partial(_codegen, api, work_dir=work_dir, target=target))]
    requests = dict(requests or {})
    makers = {"tune": _tune, "robustness": _robustness}
    stages += [(name, partial(makers[name], api, options=requests.get(name, {}))) for name in OPTIONAL_STAGES
               if name in requests or name in given]
    for name, fn in stages:
        if dr is None:
            out[name] = StageOutcome(name, "not run", None, "the design stage failed")
        elif name in given:
            out[name] = _use(name, given[name], progress)
        elif name == "closure" and getattr(out["verify"].result, "closure", None) is not None:
            # verify made this very call (closure(design_result)): its result, not a second run.
            out[name] = _use(name, out["verify"].result.closure, progress)
        else:
            out[name] = _run(name, fn, dr, progress)
    return Pipeline(out)
