"""``dracon`` command line: parses, calls :mod:`dracon.api`, prints.

Exit status
-----------
0
    Success (``verify``: every check passes; ``propose``: a passing design).
1
    No passing result: a check fails or is undecided (``verify``,
    ``codegen --check``), no passing design is found (``propose``), or a
    numerical solver (CasADi) failed on this input.
2
    Bad input: every problem is listed, with the flag or the design file's
    key path it concerns (with ``--json``: ``{"errors": [...]}`` on stdout).
    Also a model the certified engine does not support.
3
    Internal error: a bug in dracon, said in one line (please report it).
130
    Interrupted (Ctrl-C).

No exception reaches the terminal as a traceback. The API names its
parameters in errors (``gap: must be ...``); this module shows them with the
command's flags (``--gap: must be ...``).
"""

from __future__ import annotations

import argparse
import io
import _thread
import re
import signal
import sys
import threading
import textwrap
import warnings
from pathlib import Path

from dracon import __version__
from dracon.design.cases import DEFAULT_CASE
from dracon.errors import DesignError, DesignWarning, DraconError
from dracon.results import to_json
from dracon.verify.certify.results import DEFAULT_WORK

__all__ = ["main", "CtrlC", "UsageError", "flagged",
           "EXIT_OK", "EXIT_NOT_PASSED", "EXIT_BAD_INPUT", "EXIT_INTERNAL", "EXIT_INTERRUPTED"]

EXIT_OK, EXIT_NOT_PASSED, EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


class _Api:
    """:mod:`dracon.api`, imported when a command first calls it: ``--help`` and a command line
    argparse rejects need none of what it imports (CasADi, SciPy, the design step; ~0.5 s).
    Each attribute is looked up at call time, so a replaced API function is the one called."""

    def __getattr__(self, name):
        from dracon import api as module

        return getattr(module, name)


api = _Api()

# API parameters whose CLI spelling differs from the argparse dest.
_PARAM_ALIASES = {"checks": "check", "source": "file", "arithmetic": "engine"}

_EXIT_LINES = {
    0: "success",
    1: "a numerical solver (CasADi) failed on this input",
    2: "bad input, every problem listed (with --json: {\"errors\": [...]} on stdout)",
    3: "internal error, a bug in dracon (please report it)",
    130: "interrupted (Ctrl-C)",
}


def _exit_epilog(meaning=None):
    """The 'exit status' section of a --help; ``meaning``: status -> command-specific text."""
    lines = {**_EXIT_LINES, **(meaning or {})}
    return "exit status:\n" + "\n".join(f"  {k:<4} {v}" for k, v in sorted(lines.items()))


class UsageError(Exception):
    """A command line argparse rejects (unknown flag, bad value, ...)."""

    def __init__(self, parser, message):
        super().__init__(message)
        self.parser = parser


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Shows every default; a None or off-switch default is said in the help text."""

    def _get_help_string(self, action):
        # The hook ArgumentDefaultsHelpFormatter itself uses to add "(default: ...)".
        text = action.help or ""
        if action.default in (None, False) or "default" in text:
            return text
        return super()._get_help_string(action)

    def _split_lines(self, text, width):
        # As argparse's, but names such as yuan-book-1988 stay whole.
        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False)


class _Parser(argparse.ArgumentParser):
    """ArgumentParser that raises UsageError and records each dest's flag."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _HelpFormatter)
        if kwargs.get("description"):  # raw text (for the epilog), so wrap it here
            kwargs["description"] = textwrap.fill(kwargs["description"], 79)
        self.flags = {}
        self.commands = {}
        super().__init__(*args, **kwargs)

    def add_argument(self, *args, **kwargs):
        action = super().add_argument(*args, **kwargs)
        if action.option_strings:
            self.flags[action.dest] = max(action.option_strings, key=len)
        else:
            self.flags[action.dest] = action.metavar or action.dest.upper()
        return action

    def error(self, message):
        raise UsageError(self, message)


def _add_source(p):
    p.add_argument("file", nargs="?", metavar="FILE", help="TOML design file (default: the built-in --case)")
    p.add_argument("--case", help=f"built-in design, when no FILE is given (default: {DEFAULT_CASE}); "
                                  "see `dracon cases`")
    p.add_argument("--json", action="store_true", help="print one JSON object (default: readable text)")


def _parser():
    ap = _Parser(
        prog="dracon",
        description="Decentralized robust adaptive control (Yuan & Book, ACC 1988): "
        "design, verification and C code generation.",
        epilog=_exit_epilog({1: "a check fails or is undecided (verify), no passing design (propose), "
                                   "or a numerical solver failed"}),
    )
    ap.add_argument("--version", action="version", version=f"dracon {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, build in _COMMANDS.items():
        ap.commands[name] = build(sub)
    return ap


def _cases_parser(sub):
    p = sub.add_parser("cases", help="list the built-in designs",
                       description="List the built-in designs (names for --case) and what each is.",
                       epilog=_exit_epilog())
    p.add_argument("--json", action="store_true", help="print one JSON object (default: readable text)")
    return p


def _design_parser(sub):
    p = sub.add_parser(
        "design", help="derive the model, split, gains; check stated numbers",
        description="Run the design step: derive M, C, g of the robot, resolve beta, evaluate the "
        "matching condition (2-7a) over the position box, compute each joint's gains (3-2) to (3-4) "
        "and compare every number the design's source states ([claims]) with what dracon computes.",
        epilog=_exit_epilog())
    _add_source(p)
    p.add_argument("--latex", action="store_true",
                   help="print M, C, g as LaTeX from the sympy face instead (default: the design summary)")
    return p


def _verify_parser(sub):
    p = sub.add_parser(
        "verify", help="bound verification: workspace optimization and certificates",
        description="Bracket every workspace sup of the method (attained by local optimization, "
        "certified by outward-rounded branch and bound) and decide the checks: reference model, "
        "Lyapunov equation, matching condition, rho.",
        epilog=_exit_epilog({0: "every check passes", 1: "a check fails or is undecided, or a solver failed"}))
    _add_source(p)
    p.add_argument("--gap", type=float, default=0.01, help="target relative gap between attained and "
                                                           "certified values, in (0, 1]")
    p.add_argument("--budget", type=float, dest="budget_seconds", metavar="SECONDS",
                   help="deprecated former name of --max-seconds: a wall-clock cap in seconds, not the work "
                   "budget (that is --work); prints a deprecation line on stderr (default none)")
    p.add_argument("--work", type=int, default=None, metavar="N",
                   help="most cells the certified branch and bound evaluates per quantity (default "
                   f"{DEFAULT_WORK}, which converges the built-in cases; the verdict depends only on the "
                   "input and N)")
    p.add_argument("--max-seconds", type=float, default=None, dest="max_seconds", metavar="S",
                   help="optional wall-clock cap on all certification (default none; with a cap a slow "
                   "machine can leave a quantity undecided)")
    p.add_argument("--check", action="append",
                   help="keep only this check, repeatable (default: all of reference_model, lyapunov, "
                        "matching, rho)")
    p.add_argument("--engine", choices=("float", "arb", "vec"), default="float", dest="arithmetic",
                   help="certified arithmetic: outward-rounded float64 vectors (float) or arb balls (arb); "
                   "vec is an alias of float")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes bounding the cells (default: the number of cores; the "
                   "numbers do not depend on N)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="address of an existing Dask scheduler (tcp://host:8786) whose workers bound the "
                   "cells instead of local processes (default none: local processes)")
    p.add_argument("--progress", action="store_true",
                   help="progress lines on stderr even with --json (default: shown without --json only)")
    return p


def _propose_parser(sub):
    p = sub.add_parser(
        "propose", help="propose a per-joint beta and rho that pass the pointwise form",
        description="Design helper: choose a per-joint beta minimizing the torque the design may ask "
        "for, and the least rho of the pointwise form with a margin, by point exchange over the "
        "operating set.",
        epilog=_exit_epilog({0: "a passing design was found", 1: "no passing design found, or a solver failed"}))
    _add_source(p)
    p.add_argument("--margin", type=float, default=0.05,
                   help="relative margin: every ratio of the pointwise form stays below 1 / (1 + margin)")
    p.add_argument("--write", metavar="OUT.toml",
                   help="when a passing design is found, write it there as a commented design file "
                        "(default: nothing written)")
    return p


def _simulate_parser(sub):
    p = sub.add_parser(
        "simulate", help="closed-loop simulation, the paper's Figures 2-7, baselines",
        description="Simulate the closed loop of the adaptive controllers (3-5) and (3-13), a sampled-data "
        "run and the PD and computed-torque baselines, and measure tracking. Options not given come "
        "from the design's [simulate] table.",
        epilog=_exit_epilog({1: "a numerical solver (the integrator) failed"}))
    _add_source(p)
    p.add_argument("--out", help="write figures (SVG and PNG) into this directory (default: no figures)")
    p.add_argument("--t-end", type=float, dest="t_end",
                   help="final time, s (default: the design's [simulate] t_end, else the trajectory's end)")
    p.add_argument("--period", type=float,
                   help="sampling period of the sampled-data run, s (default: [simulate] period, else 0.001)")
    p.add_argument("--no-sampled", action="store_true", help="skip the sampled-data run (default: run it)")
    p.add_argument("--payload", type=float,
                   help="extra tip mass in the simulated plant, kg (default: [simulate] payload, else 0)")
    p.add_argument("--mass-scale", type=float, dest="mass_scale",
                   help="factor on the plant's masses (default: [simulate] mass_scale, else 1)")
    p.add_argument("--no-baselines", action="store_true",
                   help="skip PD and computed torque (default: run them)")
    return p


# ---------------------------------------------------------------------------
# The commands: each takes the parsed arguments and returns the exit status.


def _progress(msg):
    print(msg, file=sys.stderr, flush=True)


def _numbers(flag):
    """argparse type: comma-separated floats; a bad value names ``flag`` (exit 2)."""

    def parse(text):
        try:
            return [float(x) for x in text.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag}: must be comma-separated numbers, got {text!r}") from None

    return parse


def _dynamics_parser(sub):
    p = sub.add_parser(
        "dynamics", help="print M(q), c(q, dq), g(q) and the friction torque at one state",
        description="Evaluate the derived model at one state: the inertia matrix M(q), the "
        "Coriolis/centrifugal torque c(q, dq) = C(q, dq) dq, gravity g(q) and the friction torque, "
        "to compare with other tools.",
        epilog=_exit_epilog())
    _add_source(p)
    p.add_argument("--q", type=_numbers("--q"), required=True, help="joint positions Q1,Q2,... (rad)")
    p.add_argument("--qd", type=_numbers("--qd"), help="joint velocities (rad/s, default 0)")
    return p


def _dynamics(args):
    st = api.dynamics(**_source(args), q=args.q, qd=args.qd)
    if args.json:
        d = st.to_dict()
        print(to_json({k: d[k] for k in ("M", "c", "g", "friction")}))
    else:
        print(st.summary())
    return EXIT_OK


def _codegen_parser(sub):
    p = sub.add_parser(
        "codegen", help="generate the per-joint C controller (CasADi); --check proves it",
        description="Generate the design's controller as standalone C from the law Function: one step per "
        "joint reading that joint's signals only, the trajectory generator, a whole-arm wrapper, the plant "
        "model, a header, a Makefile, a CMakeLists.txt and an example main. --check compiles it strictly "
        "(gcc, clang, sanitizers) and compares it with CasADi and the Python sampled-data run.",
        epilog=_exit_epilog({0: "written (and, with --check, every check passes)",
                             1: "a check fails or is undecided (--check)"}))
    _add_source(p)
    p.add_argument("--out", required=True, help="output directory (new, empty, or from a previous codegen)")
    p.add_argument("--precision", default="double", help="double or float")
    p.add_argument("--period", type=float, help="sample period, s (default: the design's [simulate] period, "
                   "else 0.001)")
    p.add_argument("--check", action="store_true",
                   help="compile (gcc, clang, sanitizers) and compare with CasADi and the Python sampled run "
                   "(default: generate only)")
    p.add_argument("--target", default="host", help="host or cortex-m4 (cross build, sizes, qemu-arm)")
    return p


def _codegen(args):
    res = api.codegen(**_source(args), out=args.out, precision=args.precision, period=args.period,
                      check=args.check, target=args.target)
    print(to_json(res) if args.json else res.summary())
    return EXIT_OK if res.passed else EXIT_NOT_PASSED


def _source(args):
    """The api's source keywords from FILE and --case."""
    if args.file is not None and args.case is not None:
        raise DesignError(["--case: give a FILE or --case, not both"])
    return {"file": args.file, "case": args.case}


def _cases(args):
    rows = api.cases()
    if args.json:
        from dracon.design.cases import case_info

        print(to_json({"cases": [case_info(n) for n, _ in rows]}))
    else:
        width = max(len(n) for n, _ in rows)
        for n, d in rows:
            print(f"{n:<{width}}  {d}")
    return EXIT_OK


def _design(args):
    if args.latex:
        tex = api.latex(**_source(args))
        if args.json:
            print(to_json(tex))
        else:
            for k in ("M", "C", "g"):
                print(f"{k} = {tex[k]}\n")
        return EXIT_OK
    result = api.design(**_source(args))
    print(to_json(result) if args.json else result.summary())
    return EXIT_OK


def _verify(args):
    max_seconds = args.max_seconds
    if args.budget_seconds is not None:
        print("dracon verify: --budget is deprecated: it is the wall-clock cap --max-seconds (seconds); "
              "the work budget is --work N (cells)", file=sys.stderr)
        if max_seconds is None:
            max_seconds = args.budget_seconds
    res = api.verify(**_source(args), gap=args.gap, work=args.work, max_seconds=max_seconds,
                     checks=args.check, progress=_progress if args.progress or not args.json else None,
                     arithmetic="float" if args.arithmetic == "vec" else args.arithmetic,
                     workers=args.workers, scheduler=args.scheduler)
    print(to_json(res) if args.json else res.summary())
    return EXIT_OK if res.passed else EXIT_NOT_PASSED


def _propose(args):
    prop = api.propose(**_source(args), margin=args.margin, progress=None if args.json else _progress,
                       write=args.write)
    print(to_json(prop) if args.json else prop.summary())
    return EXIT_OK if prop.feasible else EXIT_NOT_PASSED


def _simulate(args):
    opts = {}
    for k in ("t_end", "period", "payload", "mass_scale"):
        if getattr(args, k) is not None:
            opts[k] = getattr(args, k)
    if args.no_sampled:
        opts["period"] = None
    if args.no_baselines:
        opts["baselines"] = False
    _check_figure_dir(args)
    res = api.simulate(**_source(args), **opts)
    paths = []
    if args.out:
        from dracon.reports.figures import write_figures

        paths = write_figures(res, args.out)
    _print_with_figures(args, res, paths)
    return EXIT_OK


def _print_with_figures(args, res, paths):
    """A result and the figure files written for it: JSON with a "figures" list, or its summary."""
    if args.json:
        print(to_json({**res.to_dict(), "figures": [str(p) for p in paths]}))
    else:
        print(res.summary())
        for p in paths:
            print(f"wrote {p}")


def _robustness_parser(sub):
    p = sub.add_parser(
        "robustness", help="Monte-Carlo over payload, link masses and initial offsets",
        description="Run the sampled-data closed loop (3-13) through the design's [drive] on plants with a "
        "random tip payload, random per-link mass scales and random initial position offsets, and report "
        "the distribution of maximum and final tracking error, peak torque and time saturated, and the "
        "worst run with its parameters. Run i's parameters come from the seed and i alone, so results do "
        "not depend on the number of workers.",
        epilog=_exit_epilog({1: "some run diverged, or a solver failed"}))
    _add_source(p)
    p.add_argument("--runs", type=int, required=True, help="number of runs (1 to 100000)")
    p.add_argument("--payload", type=_numbers("--payload"), default=[0.0, 0.0],
                   help="tip payload range LO,HI, kg")
    p.add_argument("--mass-scale", type=_numbers("--mass-scale"), dest="mass_scale", default=[1.0, 1.0],
                   help="range LO,HI of each link's mass factor")
    p.add_argument("--offset", type=float, default=0.0, help="initial position offsets drawn in [-RAD, RAD] (default: 0)")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws (default: 0)")
    p.add_argument("--period", type=float,
                   help="sampling period, s (default: [simulate] period, else 0.001)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="local worker processes (default: the number of cores; the results do not depend on it)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="address of a running Dask scheduler (tcp://host:8786) instead of local workers")
    p.flags.update(workers="--workers", scheduler="--scheduler")  # a group's arguments bypass p.add_argument
    p.add_argument("--out", help="write the figures (SVG and PNG) into this directory (default: no figures)")
    p.add_argument("--progress", action="store_true",
                   help="progress lines on stderr even with --json (default: shown without --json only)")
    return p


def _check_figure_dir(args):
    """--out refused before the run when its figures could not be written there (nothing is created)."""
    if args.out:
        from dracon.writable import directory_problem

        problem = directory_problem(args.out, "out")
        if problem is not None:
            raise DesignError([problem])


def _robustness(args):
    _check_figure_dir(args)
    res = api.robustness(**_source(args), runs=args.runs, payload=args.payload, mass_scale=args.mass_scale,
                         offset=args.offset, seed=args.seed, workers=args.workers, scheduler=args.scheduler,
                         period=args.period, progress=_progress if args.progress or not args.json else None)
    paths = []
    if args.out:
        from dracon.reports.robustness_figures import write_robustness_figures

        paths = write_robustness_figures(res, args.out)
    _print_with_figures(args, res, paths)
    return EXIT_NOT_PASSED if res.diverged else EXIT_OK


def _tune_parser(sub):
    p = sub.add_parser(
        "tune", help="search a design that tracks within a tolerance in sampled data",
        description="Search each joint's reference model (bandwidth, damping), boundary layer and "
        "integral gain, with beta and rho from the design helper, scoring every candidate in the "
        "sampled-data run at the period (through the design's [drive]) over the payload and mass-scale "
        "range, its peak torque and chattering, beside the certificate's closure check.",
        epilog=_exit_epilog({0: "the specification is met", 1: "it cannot be met (the closest design is "
                                                                 "printed), or a solver failed"}))
    _add_source(p)
    p.add_argument("--tolerance", type=float, required=True, metavar="RAD",
                   help="largest tracking error |q_d - q| allowed on every joint, rad (required, no default)")
    p.add_argument("--period", type=float, metavar="S",
                   help="sampling period, s (default: the design's [simulate] period, else 0.001)")
    p.add_argument("--torque-limit", dest="torque_limit", metavar="N_M,...|Rx",
                   help="per-joint peak torque limits in N m (one value: every joint), or Rx: R times the "
                        "computed-torque baseline's peak at each payload (default: no limit)")
    p.add_argument("--torque-baseline", dest="torque_baseline", choices=("corner", "nominal"), default="corner",
                   help="the baseline Rx multiplies: the one at each payload and mass scale (corner), or the "
                        "nominal plant's at every payload (nominal: one limit per joint) (default: corner)")
    p.add_argument("--payload", type=_numbers("--payload"), metavar="LO,HI",
                   help="tip payload range, kg (default: the design's [simulate] payload, else 0)")
    p.add_argument("--mass-scale", type=_numbers("--mass-scale"), dest="mass_scale", metavar="LO,HI",
                   default=[1.0, 1.0], help="range of the factor on every link mass (default 1,1)")
    p.add_argument("--explore", type=int, default=30, metavar="N",
                   help="candidates drawn about the best in the search's explore stage, 0 to 5000 (seeded; more "
                        "search wider at a few tenths of a second each) (default 30)")
    p.add_argument("--polish", type=int, default=40, metavar="N",
                   help="trials of the search's polish stage, an evolution strategy from the best design with every "
                        "trial at every payload, 0 to 5000 (seeded) (default 40)")
    p.add_argument("--ridge", type=int, default=0, metavar="N",
                   help="trials of a last stage stepping in each joint's PID gains (c, k, k_i) from the polished "
                        "design, 0 to 5000 (seeded) (default 0: none)")
    p.add_argument("--drive", metavar="KEY=VALUE,...",
                   help="replace the design's [drive]: e.g. encoder_counts=131072,velocity=difference,delay=1 "
                        "(default: the design's [drive], else the ideal drive)")
    p.add_argument("--w0", metavar="N_M,...|holding",
                   help="initial integral signal w_i(0) of every candidate: N m (one value: every joint) or "
                        "holding (the nominal model's holding torque at the start); not 0 deviates from the "
                        "method's w_i(0) = 0 (default: the design's w0, else 0)")
    p.add_argument("--write", metavar="OUT.toml", help="write the chosen design there as a commented design file "
                                                       "(default: nothing written)")
    p.add_argument("--figure", metavar="OUT.png", help="draw the trade-off (error vs peak torque and vs the "
                                                        "certified ultimate bound) there (default: no figure)")
    p.flags["torque_ratio"] = "--torque-limit"  # its Rx form
    return p


def _drive_fields(text):
    """--drive KEY=VALUE,... -> dict (ints, floats, else strings); a bad item names --drive."""
    out = {}
    for item in filter(None, (x.strip() for x in text.split(","))):
        key, eq, val = item.partition("=")
        if not eq:
            raise DesignError([f"--drive: items must be KEY=VALUE, got {item!r}"])
        for conv in (int, float, str):
            try:
                out[key.strip()] = conv(val.strip())
                break
            except ValueError:
                continue
    return out


def _torque_limit(text):
    """--torque-limit text -> (limits or None, ratio or None)."""
    if text is None:
        return None, None
    t = text.strip()
    try:
        if t.lower().endswith("x"):
            return None, float(t[:-1])
        return [float(x) for x in t.split(",")], None
    except ValueError:
        raise DesignError([f"--torque-limit: must be comma-separated N m or Rx, got {text!r}"]) from None


def _w0_arg(text):
    """--w0 text -> None, "holding", or a list of numbers / "holding" (bad items: DesignError naming --w0)."""
    if text is None:
        return None
    out = []
    for item in (x.strip() for x in text.split(",")):
        try:
            out.append(item if item == "holding" else float(item))
        except ValueError:
            raise DesignError([f"--w0: must be N m (comma-separated per joint) or holding, got {text!r}"]) from None
    return out


def _tune(args):
    from dracon.design.drive_model import DriveModel

    limit, ratio = _torque_limit(args.torque_limit)
    drive = DriveModel(**_drive_fields(args.drive)) if args.drive else None
    res = api.tune(**_source(args), tolerance=args.tolerance, period=args.period, torque_limit=limit,
                   torque_ratio=ratio, torque_baseline=args.torque_baseline, payload=args.payload,
                   mass_scale=args.mass_scale, drive=drive, write=args.write, explore=args.explore,
                   polish=args.polish, ridge=args.ridge, progress=None if args.json else _progress,
                   w0=_w0_arg(args.w0))
    fig = None
    if args.figure:
        from dracon.reports.tune_figures import front_figure

        fig = str(front_figure(res, args.figure))
    if args.json:
        print(to_json({**res.to_dict(), "figure": fig}))
    else:
        print(res.summary())
        for p in (res.written, fig):
            if p:
                print(f"wrote {p}")
    return EXIT_OK if res.met else EXIT_NOT_PASSED


def _report_parser(sub):
    p = sub.add_parser(
        "report", help="the design report: design, verify, simulate, codegen in one directory",
        description="Run design, verify, the closure check, simulate and codegen (and, with --tune and "
        "--robustness, the tuner and a Monte-Carlo study), and write report.html "
        "(self-contained: inline SVG figures, MathML), report.md, results.json (every number, schema "
        "reports/results.schema.json) and the generated C into one directory; with --pdf also report.pdf "
        "(headless Chromium). A failing stage still gives a report that says why (exit 1).",
        epilog=_exit_epilog({1: "a stage failed (the report says which and why)",
                             2: "bad input, an output directory holding other files without --force, "
                                "or --pdf without Chromium"}))
    _add_source(p)
    p.add_argument("--out", help="output directory (default: report-NAME in the current directory)")
    p.add_argument("--force", action="store_true", help="replace an output directory that holds other files")
    p.add_argument("--pdf", action="store_true", help="also print report.pdf with headless Chromium")
    p.add_argument("--target", default="host", choices=("host", "cortex-m4"),
                   help="what codegen's check covers: cortex-m4 adds the cross build and the flash per joint "
                        "(about 5 s more)")
    g = p.add_argument_group("on request", "stages the report runs only when asked; --payload and --mass-scale "
                                           "give the plant's uncertainty to both")
    g.add_argument("--tune", type=float, dest="tune_tolerance", metavar="RAD",
                   help="also run `dracon tune --tolerance RAD` (sampled at the design's period, no torque "
                        "limit) and report the chosen design, its corners and the trade-off (default: not run)")
    g.add_argument("--robustness", type=int, dest="robustness_runs", metavar="RUNS",
                   help="also run `dracon robustness --runs RUNS` (in this process) and report the "
                        "distribution and the worst run (default: not run)")
    g.add_argument("--payload", type=_numbers("--payload"), metavar="LO,HI",
                   help="tip payload range, kg (default: tune's the design's [simulate] payload, robustness 0,0)")
    g.add_argument("--mass-scale", type=_numbers("--mass-scale"), dest="mass_scale", metavar="LO,HI",
                   help="range of the factor on every link mass (default 1,1)")
    g.add_argument("--offset", type=float, default=0.0, metavar="RAD",
                   help="robustness: initial position offsets drawn in [-RAD, RAD] (default 0)")
    g.add_argument("--seed", type=int, default=0, help="robustness: seed of the draws (default 0)")
    for dest, flag in (("tune_tolerance", "--tune"), ("robustness_runs", "--robustness"), ("payload", "--payload"),
                       ("mass_scale", "--mass-scale"), ("offset", "--offset"), ("seed", "--seed")):
        p.flags[dest] = flag  # a group's arguments bypass p.add_argument
    return p


def _report(args):
    from dracon.reports.progress import StageProgress

    res = api.report(**_source(args), out=args.out, force=args.force, pdf=args.pdf, target=args.target,
                     tune_tolerance=args.tune_tolerance, robustness_runs=args.robustness_runs,
                     payload=args.payload, mass_scale=args.mass_scale, offset=args.offset, seed=args.seed,
                     progress=None if args.json else StageProgress(sys.stderr))
    print(to_json(res) if args.json else res.summary())
    return EXIT_OK if res.complete else EXIT_NOT_PASSED


_COMMANDS = {"cases": _cases_parser, "design": _design_parser, "verify": _verify_parser,
             "propose": _propose_parser, "simulate": _simulate_parser, "dynamics": _dynamics_parser,
             "codegen": _codegen_parser, "robustness": _robustness_parser, "tune": _tune_parser,
             "report": _report_parser}
_RUN = {"cases": _cases, "design": _design, "verify": _verify, "propose": _propose, "simulate": _simulate,
        "dynamics": _dynamics, "codegen": _codegen, "robustness": _robustness, "tune": _tune, "report": _report}


# ---------------------------------------------------------------------------
# Errors: every kind ends in one report and one exit status.

_PROBLEM_HEAD = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)(?=(\[\d+\])*: )")


def flagged(problem, flags):
    """A problem with its leading API parameter name replaced by the CLI flag.

    Parameters
    ----------
    problem : str
        ``"gap: must be ..."``; problems about a design file's keys
        (``"joints[1].rho: ..."``) have no flag and are returned unchanged.
    flags : dict of str to str
        argparse dest -> flag (``{"gap": "--gap", "file": "FILE"}``).

    Returns
    -------
    str
    """
    m = _PROBLEM_HEAD.match(problem)
    if m is None:
        return problem
    name = _PARAM_ALIASES.get(m.group(1), m.group(1))
    if name not in flags:
        return problem
    return flags[name] + problem[m.end(1):]


def _one_line(text, limit=400):
    """Text of an engine's message on one line, without its source locations."""
    text = re.sub(r"\s*(at )?\.\.\./casadi/\S+:\d+:?", "", str(text))
    text = " ".join(part.strip() for part in text.splitlines() if part.strip())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _raised_in_casadi(exc):
    tb = exc.__traceback__
    while tb is not None:
        if "casadi" in Path(tb.tb_frame.f_code.co_filename).parts:
            return True
        tb = tb.tb_next
    return False


class _Failure:
    """How an exception is reported: exit status, messages, and their source."""

    def __init__(self, status, messages, source=None, listed=False):
        self.status, self.messages, self.source, self.listed = status, messages, source, listed

    def report(self, command, as_json):
        if as_json:
            out = {"errors": self.messages}
            if self.source:
                out["source"] = self.source
            print(to_json(out))
            return
        prefix = f"dracon {command}" if command else "dracon"
        if not self.listed:
            print(f"{prefix}: {self.messages[0]}", file=sys.stderr)
            return
        head = f"invalid design {self.source}" if self.source else "invalid input"
        lines = [f"{prefix}: {head}: {len(self.messages)} problem(s)"] + [f"  - {m}" for m in self.messages]
        print("\n".join(lines), file=sys.stderr)


def _classify(exc, flags):
    """The _Failure of an exception (flags: dest -> flag of the command)."""
    if isinstance(exc, DesignError):
        return _Failure(EXIT_BAD_INPUT, [flagged(p, flags) for p in exc.problems], exc.source, listed=True)
    # A simulation whose integrator failed (the loop diverged): a numerical outcome, not bad input.
    # Matched by name: dracon.simulate is not imported for the other commands.
    if any(c.__name__ == "SimulationError" for c in type(exc).__mro__):
        return _Failure(EXIT_NOT_PASSED, [_one_line(exc)])
    if isinstance(exc, DraconError):
        return _Failure(EXIT_BAD_INPUT, [_one_line(exc)])
    # Matched by name: the certified engine's error class lives in its own module.
    if any(c.__name__ == "UnsupportedOperationError" for c in type(exc).__mro__):
        return _Failure(EXIT_BAD_INPUT, [f"the certified engine does not support this model: {_one_line(exc)}"])
    if isinstance(exc, RuntimeError) and _raised_in_casadi(exc):
        return _Failure(EXIT_NOT_PASSED, [f"a CasADi solver failed: {_one_line(exc)}"])
    return _Failure(EXIT_INTERNAL, [f"internal error ({type(exc).__name__}: {_one_line(exc, 200)}); "
                                    "please report it with the command that caused it"])


def _usage(exc, as_json):
    if as_json:
        print(to_json({"errors": [exc.args[0]]}))
    else:
        exc.parser.print_usage(sys.stderr)
        print(f"{exc.parser.prog}: error: {exc.args[0]}", file=sys.stderr)
    return EXIT_BAD_INPUT


class CtrlC:
    """SIGINT handling that a solver cannot swallow (a context manager).

    CasADi turns a KeyboardInterrupt raised while IPOPT or an integrator
    runs into a failed solve (``NonIpopt_Exception_Thrown``) and carries on,
    so one Ctrl-C would not end a long ``verify``. After the first Ctrl-C
    this re-delivers the interrupt every ``period`` seconds until Python
    code receives it and :meth:`stop` is called. In between, what is
    written to ``sys.stderr`` (CasADi's ``WARNING("KeyboardInterruptException")``,
    progress) is dropped, so that the interruption ends with one line.
    """

    def __init__(self, period=0.1):
        self.period = period
        self.pressed = threading.Event()
        self.stopped = threading.Event()
        self.previous = None
        self.stderr = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc):
        self.stop()
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)

    def stop(self):
        """The interrupt was received: no further re-delivery, later ones ignored."""
        self.stopped.set()
        if self.stderr is not None:
            sys.stderr, self.stderr = self.stderr, None

    def _handler(self, signum, frame):
        if self.stopped.is_set():
            return
        if not self.pressed.is_set():
            self.pressed.set()
            self.stderr, sys.stderr = sys.stderr, io.StringIO()
            threading.Thread(target=self._redeliver, daemon=True).start()
        raise KeyboardInterrupt

    def _redeliver(self):
        while not self.stopped.wait(self.period):
            _thread.interrupt_main()


def _interrupted(command, ctrl_c):
    # A re-delivered interrupt may still land before stop() takes effect.
    while True:
        try:
            ctrl_c.stop()
            print(f"dracon{' ' + command if command else ''}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        except KeyboardInterrupt:
            continue


def main(argv=None):
    """Entry point of the ``dracon`` console script and ``python -m dracon``.

    Parameters
    ----------
    argv : list of str, optional
        Default ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit status (see the module docstring).
    """
    with CtrlC() as ctrl_c, warnings.catch_warnings():
        warnings.simplefilter("always", DesignWarning)  # every run says them, not only the first
        warnings.showwarning = _WarningPrinter(warnings.showwarning)
        return _main(sys.argv[1:] if argv is None else list(argv), ctrl_c)


class _WarningPrinter:
    """``warnings.showwarning`` that prints a DesignWarning as one line on stderr.

    ``dracon: warning: robot.links[0].com: ...``; other warnings go to the
    ``showwarning`` it replaces.
    """

    def __init__(self, previous):
        self.previous = previous

    def __call__(self, message, category, filename, lineno, file=None, line=None):
        if issubclass(category, DesignWarning):
            print(f"dracon: warning: {message}", file=sys.stderr)
        else:
            self.previous(message, category, filename, lineno, file, line)


def _main(argv, ctrl_c):
    as_json = "--json" in argv
    command = next((a for a in argv if a in _COMMANDS), None)  # until argparse says
    parser = None
    try:
        parser = _parser()
        args = parser.parse_args(argv)
        command = args.command
        return _RUN[command](args)
    except UsageError as exc:
        return _usage(exc, as_json)
    except KeyboardInterrupt:
        return _interrupted(command, ctrl_c)
    except Exception as exc:  # noqa: BLE001 - every kind becomes one report, never a traceback
        flags = {} if parser is None else parser.commands[command].flags if command else parser.flags
        failure = _classify(exc, flags)
        failure.report(command, as_json)
        return failure.status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
