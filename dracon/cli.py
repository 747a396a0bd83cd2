"""``dracon`` command line: parses, calls :mod:`dracon.api`, prints.

Exit status: 0 success, 2 bad input (with every problem listed on stderr,
no traceback), 1 reserved for checks that fail (``verify``).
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
    return ap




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
        if args.command == "design":
            result = api.design(args.file, args.case)
            if args.json:
                _print_json(result.to_dict())
            else:
                print(result.summary())
            return 0
    except DraconError as exc:
        print(f"dracon {args.command}: {exc}", file=sys.stderr)
        return 2
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
