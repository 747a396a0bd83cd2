"""``dracon`` command line: parses, calls :mod:`dracon.api`, prints.

Exit status: 0 success, 2 bad input (with every problem listed on stderr,
no traceback), 1 when a check fails or is undecided (``verify``,
``codegen --check``) or no passing design is found (``propose``).
"""

from __future__ import annotations

import argparse
import json
import sys

from dracon import __version__, api
from dracon.errors import DraconError

__all__ = ["main"]


def _add_source(p):
    p.add_argument("file", nargs="?", help="TOML design file")
    p.add_argument("--case", help=f"built-in design (default {api.DEFAULT_CASE}); see `dracon cases`")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _parser():
    ap = argparse.ArgumentParser(
        prog="dracon",
        description="Decentralized robust adaptive control (Yuan & Book, ACC 1988): "
        "design, verification and C code generation.",
    )
    ap.add_argument("--version", action="version", version=f"dracon {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("cases", help="list the built-in designs")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p = sub.add_parser("design", help="derive the model, split, gains; check stated numbers")
    _add_source(p)
    p.add_argument("--latex", action="store_true", help="print M, C, g as LaTeX (sympy face)")
    p = sub.add_parser("verify", help="bound verification: workspace optimization and certificates")
    _add_source(p)
    p.add_argument("--gap", type=float, default=0.01, help="target relative gap (default 0.01)")
    p.add_argument("--budget", type=float, default=5.0, help="seconds for all certification (default 5)")
    p.add_argument("--check", action="append", help="keep only this check (repeatable)")
    p.add_argument("--engine", choices=("vec", "arb"), default="vec",
                   help="certified evaluator: vectorized outward-rounded floats (default) or arb balls")
    p = sub.add_parser("propose", help="propose a per-joint beta and rho that pass the pointwise form")
    _add_source(p)
    p.add_argument("--margin", type=float, default=0.05, help="relative margin on rho (default 0.05)")
    p = sub.add_parser("simulate", help="closed-loop simulation, the paper's Figures 2-7, baselines")
    _add_source(p)
    p.add_argument("--out", help="write figures (SVG and PNG) into this directory")
    p.add_argument("--t-end", type=float, dest="t_end", help="final time, s")
    p.add_argument("--period", type=float, help="sampling period of the sampled-data run, s")
    p.add_argument("--no-sampled", action="store_true", help="skip the sampled-data run")
    p.add_argument("--payload", type=float, help="extra tip mass in the simulated plant, kg")
    p.add_argument("--mass-scale", type=float, dest="mass_scale", help="factor on the plant's masses")
    p.add_argument("--no-baselines", action="store_true", help="skip PD and computed torque")
    _add_codegen(sub)
    return ap


def _add_codegen(sub):
    p = sub.add_parser("codegen", help="generate the per-joint C controller (CasADi); --check proves it")
    _add_source(p)
    p.add_argument("--out", required=True, help="output directory (new, empty, or from a previous codegen)")
    p.add_argument("--precision", default="double", help="double (default) or float")
    p.add_argument("--period", type=float, help="sample period, s (default: the design's, else 0.001)")
    p.add_argument("--check", action="store_true",
                   help="compile (gcc, clang, sanitizers) and compare with CasADi and the Python sampled run")
    p.add_argument("--target", default="host", help="host (default) or cortex-m4 (cross build, sizes, qemu-arm)")




def _progress(msg):
    print(msg, file=sys.stderr, flush=True)


def _simulate(args):
    opts = {}
    for k in ("t_end", "period", "payload", "mass_scale"):
        if getattr(args, k) is not None:
            opts[k] = getattr(args, k)
    if args.no_sampled:
        opts["period"] = None
    if args.no_baselines:
        opts["baselines"] = False
    res = api.simulate(args.file, args.case, **opts)
    paths = []
    if args.out:
        from dracon.verify.figures import write_figures

        paths = write_figures(res, args.out)
    if args.json:
        _print_json({**res.to_dict(), "figures": [str(p) for p in paths]})
    else:
        print(res.summary())
        for p in paths:
            print(f"wrote {p}")
    return 0


def _print_json(obj):
    print(json.dumps(obj, indent=2, allow_nan=False))


def main(argv=None):
    """Entry point of the ``dracon`` console script.

    Parameters
    ----------
    argv : list of str, optional

    Returns
    -------
    int
        Exit status.
    """
    args = _parser().parse_args(argv)
    try:
        if args.command == "cases":
            rows = api.cases()
            if args.json:
                _print_json({"cases": [{"name": n, "description": d} for n, d in rows]})
            else:
                width = max(len(n) for n, _ in rows)
                for n, d in rows:
                    print(f"{n:<{width}}  {d}")
            return 0
        if args.command == "design" and args.latex:
            tex = api.latex(args.file, args.case)
            if args.json:
                _print_json(tex)
            else:
                for k in ("M", "C", "g"):
                    print(f"{k} = {tex[k]}\n")
            return 0
        if args.command == "design":
            result = api.design(args.file, args.case)
            if args.json:
                _print_json(result.to_dict())
            else:
                print(result.summary())
            return 0
        if args.command == "verify":
            progress = None if args.json else _progress
            res = api.verify(args.file, args.case, gap=args.gap, budget=args.budget,
                             checks=args.check, progress=progress, engine=args.engine)
            if args.json:
                _print_json(res.to_dict())
            else:
                print(res.summary())
            return 0 if res.passed else 1
        if args.command == "propose":
            prop = api.propose(args.file, args.case, margin=args.margin,
                               progress=None if args.json else _progress)
            out = {
                "feasible": prop.feasible,
                "beta": prop.beta.tolist(),
                "rho": None if prop.rho is None else prop.rho.tolist(),
                "rho_least": None if prop.rho_least is None else prop.rho_least.tolist(),
                "k": prop.k.tolist(),
                "torque_bound": None if prop.torque_bound is None else prop.torque_bound.tolist(),
                "margin": prop.margin,
                "points": prop.points,
                "message": prop.message,
            }
            if args.json:
                _print_json(out)
            else:
                for key, val in out.items():
                    print(f"{key}: {val}")
            return 0 if prop.feasible else 1
        if args.command == "simulate":
            return _simulate(args)
        if args.command == "codegen":
            res = api.codegen(args.file, args.case, out=args.out, precision=args.precision, period=args.period,
                              check=args.check, target=args.target)
            if args.json:
                _print_json(res.to_dict())
            else:
                print(res.summary())
            return 0 if res.passed else 1
    except DraconError as exc:
        print(f"dracon {args.command}: {exc}", file=sys.stderr)
        return 2
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
