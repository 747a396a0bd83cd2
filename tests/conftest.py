"""Expensive results shared by the tests of one process.

A stage of the pipeline (design, verify, propose, simulate) gives the same
result for the same input and options: that is tested once, by the tests of
determinism (``tests/test_verify.py::test_same_input_same_numbers`` and the
like), which compute afresh and never use these fixtures. Everywhere else a
test needs a stage's result, not its recomputation, so the results are
computed once per test process:

- ``stages``: the memo itself. ``stages.verify(...)`` takes the arguments of
  :func:`dracon.api.verify` and returns the result of the first identical
  call (same case name or same file contents, same options).
- ``shared_stages``: puts the memo in place of ``dracon.api``'s stage
  functions for one test, so the CLI run in-process (``dracon.cli.main``)
  reuses results too; what the CLI itself does (parsing, printing, exit
  status) still runs.
- Named results: ``paper_design`` and the rest below.

With ``--dist loadgroup`` the files that share results run on one worker
(``GROUPS``); every other file is its own group, as with ``--dist loadfile``;
the longest groups are handed out first (``FIRST``, ordered by the measured
``COST``; ``tools/suite_balance.py`` checks the balance from a run's durations).
"""

import inspect
import os
import sys
from pathlib import Path, PurePath

# With PYTHONDONTWRITEBYTECODE set (as in many containers, and on this project's
# machines) every xdist worker and every `python -m dracon` a test starts would compile
# dracon and the test modules from source, pytest's assertion rewriting included: about
# 2.5 s of CPU per worker's collection and 1-2 s per subprocess. The suite writes the
# bytecode caches (__pycache__/, ignored by git); what the tests run is the same source.
sys.dont_write_bytecode = False

import numpy as np
import pytest

# The real stage functions, taken before any test replaces them: when collection starts, in the
# process that runs the tests (dracon is imported there, not in pytest-xdist's controller,
# which only hands out the tests: about 1.5 s less before the workers start).
_REAL = {}


def pytest_collectstart(collector):
    if not _REAL:
        from dracon import api

        _REAL.update({name: getattr(api, name) for name in ("design", "verify", "propose", "simulate")})

# Files whose tests share stage results (the paper's, the robust case's and
# planar-3-link's; PUMA's design): one xdist group each, so each result is
# computed once. Kept small enough that a group is not the longest job of a
# 2-worker run.
GROUPS = {
    "paper": ("test_readme.py", "test_robust_case.py", "test_api.py", "test_verify.py",
              "test_certified_numbers.py", "test_trig_model.py", "test_tune.py", "test_propose_fast.py",
              "test_pointwise_rounds.py",
              # the report's in-process paper stages reuse the process's compact model and its
              # certified differences from the paper's verify (verify/checks.py caches them)
              "test_report.py"),
    "puma": ("test_motors.py", "test_scale.py", "test_scale_e.py"),
    # One Sphinx build of docs/ (``docs_build``) for both files.
    "docs": ("test_docs.py", "test_docs_offline.py"),
    # One build of franka-panda's Taylor forms (``panda_inertia``).
    "arm7": ("test_inverse_taylor.py", "test_scale_arm7.py"),
}


# Seconds of test time of each group in one measured 2-worker run (the longest groups
# there; a file not named here is its own group, with GROUPS above). Only their order matters:
# the groups are handed out longest first (FIRST), then the rest in collection order; each
# worker takes the next group when it runs dry (pytest-xdist keeps one more queued), so no long
# group is left to start last and the workers finish together. Figures of any run will do,
# quiet or loaded, as long as they come from one run. When files change, re-measure and check
# the balance: ``python -m pytest -q -n 2 --dist loadgroup -p no:cacheprovider --durations=0 >
# run.txt; python tools/suite_balance.py run.txt`` prints each group's seconds beside these,
# when each worker would end under this order, and a table to paste here (on a loaded machine
# the CPU seconds of tools/suite_cpu.py instead of the --durations lines).
# (Measured 2026-12-15 in session 8 after its changes, quiet, --durations: 117.5 s of test time in
# all, 64.5 s wall; tools/suite_balance.py: the workers end within 0.1 s of each other.)
COST = {"paper": 42, "test_codegen_c.py": 14, "docs": 12, "puma": 9, "test_arb_engine.py": 5, "test_float_engine.py": 5,
        "test_simulate.py": 4, "test_cli.py": 4, "test_codegen_cross.py": 4, "test_report_extras.py": 3,
        "test_drive.py": 3, "test_robustness.py": 3, "arm7": 3, "test_scale_d.py": 1}
FIRST = tuple(sorted(COST, key=COST.get, reverse=True))


def pytest_configure(config):
    # One compile cache directory for the session (dracon.codegen.toolchain): made here, in the
    # controller (or the one process without xdist), before the workers start, so the workers and
    # every `dracon` they start inherit it, and a file compiled by one (the paper's codegen check:
    # tests/test_report.py's fresh `dracon report` and in-process stages, tests/test_codegen_c.py)
    # is not compiled again by the others. Only diagnostic-free compiles are kept, under a key of
    # every input (see the module); tests/test_codegen_c.py checks that a hit gives the compiler's files.
    if not os.environ.get("PYTEST_XDIST_WORKER") and not os.environ.get("DRACON_COMPILE_CACHE_DIR"):
        import shutil
        import tempfile

        cache = tempfile.mkdtemp(prefix="dracon-compile-cache-")
        os.environ["DRACON_COMPILE_CACHE_DIR"] = cache
        config.add_cleanup(lambda: shutil.rmtree(cache, ignore_errors=True))
        config.add_cleanup(lambda: os.environ.pop("DRACON_COMPILE_CACHE_DIR", None))
    # xdist registers the mark; without xdist (-p no:xdist) it is still known.
    config.addinivalue_line("markers", "xdist_group(name): run these tests on one xdist worker")
    # xdist would order the groups by their number of tests (test_config's
    # 700 quick ones first); the order of FIRST is by cost instead.
    if getattr(config.option, "loadscopereorder", False):
        config.option.loadscopereorder = False


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    # Before xdist reads the marks (it appends the group to the node id).
    group_of = {f: g for g, files in GROUPS.items() for f in files}
    for item in items:
        name = Path(str(item.fspath)).name
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(group_of.get(name, name)))
    rank = {g: i for i, g in enumerate(FIRST)}

    def order(pair):
        index, item = pair
        return rank.get(item.get_closest_marker("xdist_group").args[0], len(FIRST)), index

    items[:] = [item for _, item in sorted(enumerate(items), key=order)]


class _Uncacheable(Exception):
    """An argument that has no stable key (a callable, an object)."""


def _freeze(value):
    """A hashable key for an option value."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, PurePath):
        return str(value)
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    if isinstance(value, np.ndarray):
        return (value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, dict):
        return tuple(sorted((k, _freeze(v)) for k, v in value.items()))
    raise _Uncacheable(type(value).__name__)


class Stages:
    """Memo of dracon.api's stages for one test process (see the module)."""

    def __init__(self):
        self._designs = {}  # source key -> DesignResult
        self._results = {}  # (stage, id(DesignResult), options) -> result
        self._keep = []     # the DesignResults keyed by id, kept alive

    @staticmethod
    def _source_key(source, file, case):
        """('case', name) or ('file', path, contents); None when not cacheable."""
        given = [v for v in (source, file, case) if v is not None]
        if len(given) > 1:
            return None
        from dracon import api
        from dracon.design.cases import case_names

        if not given:
            return ("case", api.DEFAULT_CASE)
        s = given[0]
        if case is not None or (isinstance(s, str) and file is None and s in case_names()):
            return ("case", s) if isinstance(s, str) else None
        if isinstance(s, (str, PurePath)):
            p = Path(s)
            return ("file", str(p.resolve()), p.read_bytes()) if p.is_file() else None
        return None

    def design(self, source=None, *, file=None, case=None):
        """As :func:`dracon.api.design`, computed once per source."""
        key = self._source_key(source, file, case)
        if key is None:
            return _REAL["design"](source, file=file, case=case)
        if key not in self._designs:
            self._designs[key] = _REAL["design"](source, file=file, case=case)
        return self._designs[key]

    def _stage(self, stage, source, file, case, options, skip=("progress",)):
        result = self.design(source, file=file, case=case)
        # Every option with its default filled in, so that the CLI's call
        # (all options given) and a test's (some given) share one key.
        bound = inspect.signature(_REAL[stage]).bind(result, **options)
        bound.apply_defaults()
        full = {k: v for k, v in bound.arguments.items() if k not in ("source", "file", "case", "options")}
        full.update(bound.arguments.get("options", {}))
        if stage == "verify" and full["work"] is None:
            from dracon.verify.checks import DEFAULT_WORK

            full["work"] = DEFAULT_WORK  # what api.verify takes for None
        if stage == "verify" and full["workers"] is None and full["scheduler"] is None:
            from dracon.verify.certify import parallel

            # What api.verify takes for None (one under xdist, see _one_verify_process_under_xdist):
            # a call that names that count shares the result.
            full["workers"] = parallel.default_workers()
        try:
            key = (stage, id(result), _freeze({k: v for k, v in full.items() if k not in skip}))
        except _Uncacheable:
            return _REAL[stage](result, **options)
        if key not in self._results:
            self._results[key] = _REAL[stage](result, **options)
            self._keep.append(result)
        return self._results[key]

    def verify(self, source=None, *, file=None, case=None, **options):
        """As :func:`dracon.api.verify` (``progress`` is not part of the key: it only reports)."""
        return self._stage("verify", source, file, case, options)

    def propose(self, source=None, *, file=None, case=None, **options):
        """As :func:`dracon.api.propose`; a call that writes a file is not memoized."""
        if options.get("write") is not None:
            return _REAL["propose"](self.design(source, file=file, case=case), **options)
        return self._stage("propose", source, file, case, options)

    def simulate(self, source=None, *, file=None, case=None, **options):
        """As :func:`dracon.api.simulate`."""
        return self._stage("simulate", source, file, case, options, skip=())


STAGES = Stages()


@pytest.fixture(scope="session")
def stages():
    """The process's memo of stage results (see the module)."""
    return STAGES


@pytest.fixture
def shared_stages(stages, monkeypatch):
    """dracon.api's design, verify, propose, simulate answered from the memo for one test."""
    from dracon import api

    for name in _REAL:
        monkeypatch.setattr(api, name, getattr(stages, name))
    return stages


@pytest.fixture(scope="session")
def paper_design(stages):
    """``api.design(case="yuan-book-1988")``."""
    return stages.design(case="yuan-book-1988")


@pytest.fixture(scope="session")
def paper_lp_terms(paper_design):
    """``lp_terms_function(paper_design)``: the pointwise form's LP terms (a symbolic step of a second)."""
    from dracon.verify.rho import lp_terms_function

    return lp_terms_function(paper_design)


@pytest.fixture(scope="session")
def paper_verify(stages):
    """``api.verify(case="yuan-book-1988")`` (gap 0.01, the default work)."""
    return stages.verify(case="yuan-book-1988")


@pytest.fixture(scope="session")
def robust_verify(stages):
    """``api.verify(case="yuan-book-1988-robust", gap=0.01)`` (the default work, 100000,
    as the README's line gives it)."""
    return stages.verify(case="yuan-book-1988-robust", gap=0.01, work=100000)


@pytest.fixture(scope="session")
def paper_propose(stages):
    """``api.propose(case="yuan-book-1988")`` (margin 0.05, as ``dracon propose``)."""
    return stages.propose(case="yuan-book-1988", margin=0.05)


@pytest.fixture(scope="session")
def planar3_design(stages):
    """``api.design(case="planar-3-link")``."""
    return stages.design(case="planar-3-link")


@pytest.fixture(scope="session")
def puma_design(stages):
    """``api.design(case="puma560")`` (7 s: the diagonal beta's Nelder-Mead over 6 joints)."""
    return stages.design(case="puma560")


@pytest.fixture(scope="session")
def panda_inertia():
    """franka-panda's M(q2..q7) (q1 does not enter) as (M (7, 7) SX, x (6, 1) SX, the float
    ``casadi.Function`` of it, its :class:`~dracon.verify.certify.trigpoly.TaylorForms`): the
    Taylor forms take about a second to build, and tests/test_inverse_taylor.py and
    tests/test_scale_arm7.py (one group) hand the same ones to their enclosures of this M."""
    import casadi as ca

    from dracon.design import models
    from dracon.design.dynamics import derive
    from dracon.verify.certify.inverse import MatrixEnclosure

    m = derive(models.franka_panda())
    x = ca.SX.sym("x", 6)
    M = ca.substitute(ca.SX(m.M_expr), m.q, ca.vertcat(0, x))
    return M, x, ca.Function("M", [x], [M]), MatrixEnclosure(M, x).taylor


@pytest.fixture(scope="session")
def docs_build(tmp_path_factory):
    """One build of docs/ as ``python -m sphinx -W --keep-going -q -b html`` does it, in this
    process (about 1.3 s of CPU; 2.1 s in a fresh one, most of it importing what this process has
    imported already): (the finished build as a process, the html directory). The tests assert on
    its exit status and its stderr, which holds what a fresh process would print there: Sphinx's
    warnings (errors under -W), anything written to stderr, and the Python warnings shown under
    Python's default filters."""
    import contextlib
    import io
    import subprocess
    import warnings

    application = pytest.importorskip("sphinx.application")
    from sphinx.util.console import nocolor

    nocolor()  # plain text, as Sphinx writes to a stderr that is not a terminal
    root = Path(__file__).resolve().parents[1]
    out = tmp_path_factory.mktemp("docs")
    log, err = io.StringIO(), io.StringIO()
    with warnings.catch_warnings(record=True) as caught, pytest.MonkeyPatch.context() as mp, \
            contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        mp.chdir(root)
        warnings.resetwarnings()  # Python's default filters, as in a fresh `python -m sphinx`
        for category in (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning):
            warnings.simplefilter("ignore", category)
        app = application.Sphinx(str(root / "docs"), str(root / "docs"), str(out / "html"), str(out / "doctrees"),
                                 "html", status=None, warning=log, warningiserror=True, keep_going=True)
        app.build()
    shown = "".join(warnings.formatwarning(w.message, w.category, w.filename, w.lineno) for w in caught)
    run = subprocess.CompletedProcess(["sphinx", "-W", "--keep-going", "-q", "-b", "html"], app.statuscode, "",
                                      log.getvalue() + err.getvalue() + shown)
    return run, out / "html"


@pytest.fixture(scope="session", autouse=True)
def _one_verify_process_under_xdist():
    """Under pytest-xdist every core already runs a test worker: a verify that
    gives no ``workers`` bounds its cells in its own process instead of
    forking one helper per core (about 1 s of fork and pickling per call,
    no speed-up on busy cores). The numbers are the same for any worker
    count (tests/test_scale.py runs explicit pools and compares); outside
    xdist the default (one process per core) is left as it is. Session-scoped
    and autouse, so it is in place before the session's shared results
    (``paper_verify``, ...) are computed, not only during each test."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        yield
        return
    from dracon.verify.certify import parallel

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(parallel, "default_workers", lambda: 1)
        yield
