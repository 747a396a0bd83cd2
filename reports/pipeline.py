"""The stages a report runs, each called through :mod:`dracon.api` in exactly one place.

The API is handed in (``api``: the :mod:`dracon.api` module, which calls
this package from :func:`dracon.api.report`), so that this package does not
import it back: no import cycle.

A stage that fails does not stop the report: its :class:`StageOutcome`
carries the error, the stages that need its result are marked not run, and
the report says which stage failed and why. Only bad input (the design
itself cannot be loaded) is raised.

Later stages (drive models, tuning) plug in through :data:`EXTRA_STAGES`:
``(name, title, function(design_result) -> Result)``; their ``to_dict()``
goes to results.json and a table of it into the report.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

from dracon.errors import DesignError
from dracon.results import Result

__all__ = ["StageOutcome", "Pipeline", "run_pipeline", "STAGE_NAMES", "EXTRA_STAGES", "VERIFY_WORK",
           "CODEGEN_SUBDIR"]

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

# Hook for the drive / tune stages: (name, title, callable(DesignResult) -> Result).
EXTRA_STAGES = ()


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


def run_pipeline(source, work_dir, progress, api, target="host"):
    """Run design, verify, closure, simulate, codegen (and EXTRA_STAGES).

    Parameters
    ----------
    source : DesignResult, Design, str or Path
        As :func:`dracon.api.design`.
    work_dir : Path
        The report's (temporary) directory; codegen writes into
        ``work_dir / CODEGEN_SUBDIR``.
    progress : object
        With ``start(name)`` and ``done(name, ok)``.
    api : module
        :mod:`dracon.api` (or an object with its ``load``, ``design``,
        ``verify``, ``simulate`` and ``codegen``).
    target : {"host", "cortex-m4"}
        What codegen's check covers.

    Returns
    -------
    Pipeline

    Raises
    ------
    DesignError
        When the design cannot be loaded (bad file, unknown case).
    """
    api.load(source)  # bad input is raised, not reported
    out = {"design": _run("design", partial(_design, api), source, progress)}
    dr = out["design"].result
    stages = [("verify", partial(_verify, api)), ("closure", _closure), ("simulate", partial(_simulate, api)),
              ("codegen", partial(_codegen, api, work_dir=work_dir, target=target))]
    stages += [(name, fn) for name, _, fn in EXTRA_STAGES]
    for name, fn in stages:
        if dr is None:
            out[name] = StageOutcome(name, "not run", None, "the design stage failed")
            continue
        out[name] = _run(name, fn, dr, progress)
    return Pipeline(out)
