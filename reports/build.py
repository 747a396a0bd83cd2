"""``dracon report``: run the stages, write the report directory all at once.

The directory is built in a temporary sibling and moved into place at the
end, so an interrupted or failing build leaves nothing half-written. It
holds ``report.html`` (self-contained), ``report.md``, ``results.json``,
``figures/*.svg`` (the Markdown's images), ``c/`` (the generated C) and,
when asked, ``report.pdf``.
"""

from __future__ import annotations

import json
import re
import shutil
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import matplotlib

from dracon.errors import DesignError
from dracon.writable import folder_problem, path_problem, write_problem
from dracon.codegen.emit import CodegenError
from dracon.results import Result, jsonable, to_json

from .chromium import find_chromium, print_pdf
from .html import render_html
from .markdown import render_markdown
from .pipeline import CODEGEN_SUBDIR, Pipeline, StageOutcome, given_stages, run_pipeline
from .plots import matching_heatmap, robustness_svgs, simulation_svgs, tune_svgs
from .progress import QuietProgress
from .provenance import timestamp
from .measure import joint_sizes, step_timing
from .report import MEASURED_KEY, assemble, figure_list

__all__ = ["build_report", "ReportResult", "default_out", "FILES"]

FILES = ("report.html", "report.md", "results.json")


@dataclass(frozen=True, repr=False)
class ReportResult(Result):
    """What ``dracon report`` wrote.

    Attributes
    ----------
    out : Path
    files : tuple of str
        Paths relative to ``out``, sorted.
    failed : tuple of (str, str)
        (stage, why) of each stage that failed.
    pdf : bool
    pipeline : Pipeline
        The stage results the report was made from (not in ``to_dict()``).
    """

    out: Path
    files: tuple
    failed: tuple
    pdf: bool
    pipeline: object = None

    @property
    def complete(self):
        """bool: every stage gave its result."""
        return not self.failed

    def headline(self):
        state = "complete" if self.complete else f"{len(self.failed)} stage(s) failed"
        return f"report in {self.out}: {len(self.files)} files, {state}"

    def summary(self):
        lines = [self.headline()] + [f"  stage {s} failed: {why}" for s, why in self.failed]
        return "\n".join(lines + [f"  {self.out / 'report.html'}"])

    def to_dict(self):
        return {"out": str(self.out), "files": list(self.files), "failed": [list(f) for f in self.failed],
                "pdf": self.pdf, "complete": self.complete}


def default_out(name):
    """The default directory of a design's report: ``report-<name>`` (a safe file name)."""
    return Path(f"report-{re.sub(r'[^A-Za-z0-9._-]', '_', name)[:80]}")


def _check_out(out, force):
    if out.exists() and not out.is_dir():
        raise DesignError([f"out: {out} exists and is not a directory"])
    if out.is_dir() and any(out.iterdir()) and not force:
        raise DesignError([f"out: {out} exists and holds other files; give --force to replace it"])
    if not out.parent.is_dir():
        raise DesignError([f"out: the parent directory {out.parent} does not exist"])
    # The report is written beside ``out`` first, then renamed into place.
    problem = folder_problem(out.parent, "out")
    if problem is not None:
        raise DesignError([problem])


def _draw(pipeline):
    figs = {}
    dr, sim = pipeline.result("design"), pipeline.result("simulate")
    # Text from design files is shown as text, never parsed as mathtext.
    with matplotlib.rc_context({"text.parse_math": False}):
        if dr is not None and dr.design.n == 2:
            figs["heatmap"] = matching_heatmap(dr)
        if sim is not None:
            figs["simulation"] = simulation_svgs(sim)
        for name, draw in (("tune", tune_svgs), ("robustness", robustness_svgs)):
            if pipeline.result(name) is not None:
                figs[name] = draw(pipeline.result(name))
    return figs


def _figures(pipeline, progress):
    """The figures, and the pipeline with a "figures" outcome (a failure is reported, not raised)."""
    progress.start("figures")
    try:
        figs = _draw(pipeline)
    except (KeyboardInterrupt, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001 - the report says the figures failed, and why
        progress.done("figures", ok=False)
        why = f"{type(exc).__name__}: {' '.join(str(exc).split())[:400]}"
        return {}, Pipeline({**pipeline.outcomes, "figures": StageOutcome("figures", "failed", None, why)})
    progress.done("figures")
    return figs, pipeline


def _write(tmp, doc, results, figs):
    (tmp / "figures").mkdir()
    for stem, _, svg in figure_list(figs):
        (tmp / "figures" / f"{stem}.svg").write_text(svg, encoding="utf-8")
    (tmp / "report.html").write_text(render_html(doc), encoding="utf-8")
    (tmp / "report.md").write_text(render_markdown(doc), encoding="utf-8")
    # The machine-dependent entry on one line (the reproducibility of everything else is line by line).
    mark = "@@" + MEASURED_KEY + "@@"
    text = to_json({**results, MEASURED_KEY: mark}).replace(json.dumps(mark), json.dumps(jsonable(results[MEASURED_KEY])))
    (tmp / "results.json").write_text(text + "\n", encoding="utf-8")


def _measure(pipeline, c_dir, progress):
    """ns per step (always, with gcc) and Cortex-M4F flash per joint (when the check has none)."""
    cg = pipeline.result("codegen")
    if cg is None:
        return {}
    progress.start("measure")
    n, got = len(pipeline.result("design").design.joints), {}
    try:
        got["timing"] = step_timing(c_dir, cg.prefix, n)
        if not (cg.report is not None and cg.report.to_dict().get("sizes")):
            got["sizes"] = joint_sizes(c_dir, cg.prefix, n)
    except CodegenError:
        pass  # a measurement that cannot be made is left out (the section says how to get it), not a failure
    progress.done("measure")
    return got


def _relocated(pipeline, tmp, out):
    """The pipeline with the codegen result it computed pointing at the C files' final place."""
    cg = pipeline.result("codegen")
    if cg is None or Path(cg.out) != tmp / CODEGEN_SUBDIR:
        return pipeline  # not computed here (given, or failed): left as it is
    moved = StageOutcome("codegen", "ok", replace(cg, out=out / CODEGEN_SUBDIR))
    return Pipeline({**pipeline.outcomes, "codegen": moved})


def _written(write, out, *args):
    """``write(*args)``; an OSError of it (disk full, a folder gone) is the DesignError that names ``out``."""
    try:
        write(*args)
    except OSError as exc:
        raise DesignError([write_problem(out, "out", exc)]) from None


def _move_into_place(tmp, out):
    old = None
    if out.exists():
        old = Path(tempfile.mkdtemp(prefix=".report-old-", dir=out.parent))
        out.rename(old / "previous")
    tmp.rename(out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def build_report(source, out, *, api, force=False, pdf=False, progress=None, target="host", given=None,
                 requests=None):
    """Run design, verify, closure, simulate, codegen and write the report.

    Stage results already computed (``given``) are used as they are; the
    report is then the same as when it computes them (apart from its
    timestamp line).

    Parameters
    ----------
    source : DesignResult, Design, str, Path or None
        As :func:`dracon.api.design` (None: the paper's case).
    out : str, Path or None
        None: :func:`default_out` of the design's name, in the current
        directory.
    api : module
        :mod:`dracon.api`, which runs the stages (see :mod:`.pipeline`).
    force : bool
        Replace an ``out`` that holds other files.
    pdf : bool
        Also print ``report.pdf`` with headless Chromium.
    progress : object, optional
        ``start(name)`` / ``done(name, ok)`` (see :mod:`.progress`).
    target : {"host", "cortex-m4"}
        Codegen check target.
    given : dict, optional
        Stage name ("verify", "closure", "simulate", "codegen") -> its
        result, already computed for this design: not computed again (see
        :func:`.pipeline.given_stages`).
    requests : dict, optional
        ``"tune"`` / ``"robustness"`` -> keyword arguments of
        :func:`dracon.api.tune` / :func:`dracon.api.robustness`: also run
        (and report) those stages.

    Returns
    -------
    ReportResult

    Raises
    ------
    DesignError
        Bad input: the design, ``out`` (exists with files, no --force),
        ``pdf`` without Chromium, or a given result of another design;
        raised before anything is written.
    """
    progress = progress or QuietProgress()
    given, carried = given_stages(given)
    if carried is not None and (source is None or source is carried.design):
        source = carried
    if out is not None and (problem := path_problem(out, "out")) is not None:
        raise DesignError([problem])
    design = api.load(source)
    out = Path(out if out is not None else default_out(design.name)).absolute()
    _check_out(out, force)
    chromium = find_chromium() if pdf else None
    if pdf and chromium is None:
        raise DesignError(["pdf: headless Chromium is needed for --pdf and was not found "
                           "(install Debian's chromium package, or set DRACON_CHROMIUM)"])
    tmp = Path(tempfile.mkdtemp(prefix=".report-", dir=out.parent))
    tmp.chmod(0o755)  # mkdtemp's 0700 would become the report directory's mode
    try:
        pipeline = run_pipeline(source if source is not None else design, tmp, progress, api, target=target,
                                given=given, requests=requests)
        figs, pipeline = _figures(pipeline, progress)
        progress.start("write")
        measured = _measure(pipeline, tmp / CODEGEN_SUBDIR, progress)
        doc, results = assemble(pipeline, figs, timestamp(), design.name, measured)
        _written(_write, out, tmp, doc, results, figs)
        if pdf:
            print_pdf(chromium, tmp / "report.html", tmp / "report.pdf")
        progress.done("write")
        files = tuple(sorted(str(p.relative_to(tmp)) for p in tmp.rglob("*") if p.is_file()))
        _written(_move_into_place, out, tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    pipeline = _relocated(pipeline, tmp, out)
    failed = tuple((o.name, o.error) for o in pipeline.failed)
    return ReportResult(out, files, failed, pdf, pipeline)
