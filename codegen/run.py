"""One ``dracon codegen`` run: validate, generate, write (all or nothing), check."""

from __future__ import annotations

from dataclasses import dataclass

from dracon.codegen.check import TARGETS, check, tools_for
from dracon.codegen.output import check_out_dir, write_files
from dracon.codegen.sources import generate
from dracon.codegen.toolchain import require
from dracon.errors import DesignError
from dracon.results import Result, jsonable

__all__ = ["CodegenResult", "codegen"]


@dataclass(frozen=True, repr=False)
class CodegenResult(Result):
    """What ``dracon codegen`` did.

    Attributes
    ----------
    out : Path
        The output directory.
    prefix, precision, target : str
    period : float
        s.
    hash : str
        Content hash of the design (sha256; in the header and the manifest).
    written : bool
        False when the directory already held this hash (nothing rewritten).
    files : tuple of str
    report : CheckReport or None
        With ``check=True``.
    """

    out: object
    prefix: str
    precision: str
    target: str
    period: float
    hash: str
    written: bool
    files: tuple
    report: object = None

    @property
    def passed(self):
        """bool: every check passed (True when none was run)."""
        return self.report is None or self.report.passed

    def headline(self):
        return f"{self.prefix} {self.precision} -> {self.out}" + ("" if self.written else " (unchanged)")

    def summary(self):
        lines = [f"{'wrote' if self.written else 'unchanged (same design hash)'} {len(self.files)} files in "
                 f"{self.out}", f"  prefix {self.prefix}, precision {self.precision}, period {self.period:g} s",
                 f"  design hash {self.hash}"]
        lines += [f"  {f}" for f in self.files]
        if self.report is not None:
            lines.append(self.report.summary())
        return "\n".join(lines)

    def to_dict(self):
        return jsonable({"out": str(self.out), "prefix": self.prefix, "precision": self.precision,
                         "target": self.target, "period": self.period, "hash": self.hash, "written": self.written,
                         "files": list(self.files), "passed": self.passed, "check": None if self.report is None else self.report.to_dict()})


def codegen(design_result, out, *, precision="double", period=None, run_check=False, target="host"):
    """Generate the C controller of a design into ``out``; optionally check it.

    Parameters
    ----------
    design_result : DesignResult
    out : str or Path
        Output directory (see :func:`dracon.codegen.output.check_out_dir`).
    precision : {"double", "float"}
    period : float, optional
        Sample period, s.
    run_check : bool
        Compile and prove the files (:func:`dracon.codegen.check.check`).
    target : {"host", "cortex-m4"}
        What the check covers.

    Returns
    -------
    CodegenResult

    Raises
    ------
    DesignError
        Every bad option, the output directory, a missing compiler: before
        anything is written.
    """
    problems = []
    if precision not in ("double", "float"):
        problems.append(f"precision: must be 'double' or 'float', got {precision!r}")
    if target not in TARGETS:
        problems.append(f"target: must be one of {', '.join(TARGETS)}, got {target!r}")
    try:
        check_out_dir(out)
    except DesignError as exc:
        problems += exc.problems
    if problems:
        raise DesignError(problems)
    if run_check:
        require(*tools_for(target))
    gen = generate(design_result, precision, period)
    path, written = write_files(gen.files, out, gen.hash)
    report = check(design_result, gen, target) if run_check else None
    return CodegenResult(path, gen.prefix, precision, target, gen.period, gen.hash, written,
                         tuple(sorted(gen.files)), report)
